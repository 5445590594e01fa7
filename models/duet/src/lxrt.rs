//! `GraphLXRTXLayer` (fine-tune form, visual stream only) and `CrossmodalEncoder` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>, built from the
//! shared BERT blocks.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::{
    BertAttention, BertAttentionConfig, BertIntermediate, BertIntermediateConfig, BertOutput,
    BertSelfOutputConfig, BertXAttention, BertXAttentionConfig, KeyValue,
};

use crate::DuetConfig;

/// `GraphLXRTXLayer.forward`: cross-attn → self-attn (mask + sprels) → FFN.
#[derive(Module, Debug)]
pub struct GraphLXRTXLayer {
    pub visn_self_att: BertAttention,
    pub visn_inter: BertIntermediate,
    pub visn_output: BertOutput,
    pub visual_attention: BertXAttention,
}

impl GraphLXRTXLayer {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        let bert = &c.bert;
        Self {
            visn_self_att: BertAttentionConfig::new(bert.clone()).init(device),
            visn_inter: BertIntermediateConfig::new(bert.clone()).init(device),
            visn_output: BertSelfOutputConfig::bert_output(bert.clone()).init(device),
            visual_attention: BertXAttentionConfig::new(bert.clone()).init(device),
        }
    }

    /// `visn_mask` already includes the graph sprels where used; `lang` = the text's keys/values
    /// for this layer.
    pub fn forward(
        &self,
        lang: KeyValue,
        lang_mask: Tensor<4>,
        visn: Tensor<3>,
        visn_mask: Tensor<4>,
    ) -> Tensor<3> {
        let v1 = self.visual_attention.attend(visn, lang, Some(lang_mask));
        let v2 = self.visn_self_att.forward(v1, Some(visn_mask));
        self.visn_output
            .forward(self.visn_inter.forward(v2.clone()), v2)
    }
}

/// `CrossmodalEncoder`.
#[derive(Module, Debug)]
pub struct CrossmodalEncoder {
    pub x_layers: Vec<GraphLXRTXLayer>,
}

impl CrossmodalEncoder {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            x_layers: (0..c.num_x_layers)
                .map(|_| GraphLXRTXLayer::new(c, device))
                .collect(),
        }
    }

    /// The text's keys/values for every layer. The text stream is not updated by these layers
    /// (fine-tune form), so they depend on `txt_embeds` only: a rollout computes them once per
    /// episode instead of once per step; values and gradients are the same as recomputing.
    pub fn text_context(&self, txt_embeds: Tensor<3>) -> Vec<KeyValue> {
        self.x_layers
            .iter()
            .map(|l| l.visual_attention.att.context(txt_embeds.clone()))
            .collect()
    }

    /// Masks are the extended additive masks; `graph_sprels` `[B, 1, L, L]` is added to the visual
    /// mask; `text` = [`Self::text_context`] of the text embeddings.
    pub fn forward(
        &self,
        text: &[KeyValue],
        ext_txt_masks: Tensor<4>,
        mut img_embeds: Tensor<3>,
        ext_img_masks: Tensor<4>,
        graph_sprels: Option<Tensor<4>>,
    ) -> Tensor<3> {
        let visn_mask = match graph_sprels {
            Some(s) => ext_img_masks + s,
            None => ext_img_masks,
        };
        for (l, kv) in self.x_layers.iter().zip(text) {
            img_embeds = l.forward(
                kv.clone(),
                ext_txt_masks.clone(),
                img_embeds,
                visn_mask.clone(),
            );
        }
        img_embeds
    }
}
