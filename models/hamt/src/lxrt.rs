//! `LXRTXLayer` and `LxmertEncoder` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>, built from
//! the shared BERT blocks.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::{
    BertAttention, BertAttentionConfig, BertEncoder, BertEncoderConfig, BertIntermediate,
    BertIntermediateConfig, BertLayer, BertOutput, BertSelfOutputConfig, BertXAttention,
    BertXAttentionConfig, KeyValue,
};

use crate::HamtConfig;

/// One cross-modal layer: ONE `visual_attention` serves both directions (text → vision and
/// vision → text, each from the layer's inputs), then the self-attention and FFN of each stream.
#[derive(Module, Debug)]
pub struct LXRTXLayer {
    pub lang_self_att: BertAttention,
    pub lang_inter: BertIntermediate,
    pub lang_output: BertOutput,
    pub visn_self_att: BertAttention,
    pub visn_inter: BertIntermediate,
    pub visn_output: BertOutput,
    pub visual_attention: BertXAttention,
}

impl LXRTXLayer {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let bert = &c.bert;
        Self {
            lang_self_att: BertAttentionConfig::new(bert.clone()).init(device),
            lang_inter: BertIntermediateConfig::new(bert.clone()).init(device),
            lang_output: BertSelfOutputConfig::bert_output(bert.clone()).init(device),
            visn_self_att: BertAttentionConfig::new(bert.clone()).init(device),
            visn_inter: BertIntermediateConfig::new(bert.clone()).init(device),
            visn_output: BertSelfOutputConfig::bert_output(bert.clone()).init(device),
            visual_attention: BertXAttentionConfig::new(bert.clone()).init(device),
        }
    }

    /// `LXRTXLayer.forward`: masks are the extended additive masks. Returns (text, vision).
    pub fn forward(
        &self,
        lang: Tensor<3>,
        lang_mask: Tensor<4>,
        visn: Tensor<3>,
        visn_mask: Tensor<4>,
    ) -> (Tensor<3>, Tensor<3>) {
        self.forward_with(lang, None, lang_mask, visn, visn_mask, LangRows::All)
    }

    /// What the cross-attention projects from a text input, for a text that stays the same over
    /// many calls (the first layer's text: the language pass's output, fixed for a rollout).
    pub fn text_projections(&self, lang: Tensor<3>) -> TextProjections {
        TextProjections {
            queries: self.visual_attention.att.queries(lang.clone()),
            keys_values: self.visual_attention.att.context(lang),
        }
    }

    /// [`Self::forward`] with the text's projections from `context` (made from the same text
    /// by [`Self::text_projections`]) and, with [`LangRows::Cls`], the text output computed for
    /// the `[CLS]` row only (`[B, 1, D]`): the other rows' outputs would not change it.
    pub fn forward_with(
        &self,
        lang: Tensor<3>,
        context: Option<&TextProjections>,
        lang_mask: Tensor<4>,
        visn: Tensor<3>,
        visn_mask: Tensor<4>,
        rows: LangRows,
    ) -> (Tensor<3>, Tensor<3>) {
        // cross_att: both directions read the layer's inputs
        let visn_kv = self.visual_attention.att.context(visn.clone());
        let (lang_x, visn_x) = match context {
            Some(c) => (
                self.visual_attention.attend_queries(
                    lang,
                    c.queries.clone(),
                    visn_kv,
                    Some(visn_mask.clone()),
                ),
                self.visual_attention
                    .attend(visn, c.keys_values.clone(), Some(lang_mask.clone())),
            ),
            None => (
                self.visual_attention
                    .attend(lang.clone(), visn_kv, Some(visn_mask.clone())),
                self.visual_attention
                    .forward(visn, lang, Some(lang_mask.clone())),
            ),
        };
        // self_att
        let lang_s = match rows {
            LangRows::All => self.lang_self_att.forward(lang_x, Some(lang_mask)),
            LangRows::Cls => self
                .lang_self_att
                .forward_rows(lang_x, Some(lang_mask), 0, 1),
        };
        let visn_s = self.visn_self_att.forward(visn_x, Some(visn_mask));
        // output_fc
        let lang_out = self
            .lang_output
            .forward(self.lang_inter.forward(lang_s.clone()), lang_s);
        let visn_out = self
            .visn_output
            .forward(self.visn_inter.forward(visn_s.clone()), visn_s);
        (lang_out, visn_out)
    }
}

/// Which text rows a cross-modal layer outputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LangRows {
    All,
    /// Only `[CLS]` (row 0): all the action logits and the critic state read of the last layer.
    Cls,
}

/// A cross-modal layer's projections of a fixed text ([`LXRTXLayer::text_projections`]): the
/// text → vision queries and the vision → text keys/values.
#[derive(Debug, Clone)]
pub struct TextProjections {
    pub queries: Tensor<4>,
    pub keys_values: KeyValue,
}

/// A rollout's text for the cross-modal layers ([`LxmertEncoder::text_context`]): the first
/// layer's projections are computed once per rollout instead of at every step (same values;
/// the steps' gradients are summed before the one product with the weights).
#[derive(Debug, Clone)]
pub struct TextContext {
    /// `[B, Lt, D]` the language pass's output.
    pub text: Tensor<3>,
    /// `None` without cross-modal layers.
    pub first_layer: Option<TextProjections>,
}

/// `LxmertEncoder` with `num_h_layers = num_r_layers = 0` (no `h_layers` / `r_layers`): the
/// language layers under `layer.N` (so BERT weights load) and the cross-modal `x_layers.N`.
#[derive(Module, Debug)]
pub struct LxmertEncoder {
    pub layer: Vec<BertLayer>,
    pub x_layers: Vec<LXRTXLayer>,
}

impl LxmertEncoder {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let BertEncoder { layer } =
            BertEncoderConfig::new(c.bert.clone(), c.num_l_layers).init(device);
        Self {
            layer,
            x_layers: (0..c.num_x_layers)
                .map(|_| LXRTXLayer::new(c, device))
                .collect(),
        }
    }

    /// The language layers over the embedded text (`ext_txt_masks` additive).
    pub fn language(&self, mut txt: Tensor<3>, ext_txt_masks: Tensor<4>) -> Tensor<3> {
        for l in &self.layer {
            txt = l.forward(txt, Some(ext_txt_masks.clone()));
        }
        txt
    }

    /// The cross-modal layers over text and the joint history ‖ observation sequence.
    pub fn cross_modal(
        &self,
        mut txt: Tensor<3>,
        ext_txt_masks: Tensor<4>,
        mut visn: Tensor<3>,
        ext_visn_masks: Tensor<4>,
    ) -> (Tensor<3>, Tensor<3>) {
        for l in &self.x_layers {
            (txt, visn) = l.forward(txt, ext_txt_masks.clone(), visn, ext_visn_masks.clone());
        }
        (txt, visn)
    }

    /// The rollout's text with the first cross-modal layer's projections of it.
    pub fn text_context(&self, txt: Tensor<3>) -> TextContext {
        TextContext {
            first_layer: self
                .x_layers
                .first()
                .map(|l| l.text_projections(txt.clone())),
            text: txt,
        }
    }

    /// [`Self::cross_modal`] for a decision: the first layer's text projections from `context`
    /// and the last layer's text output for `[CLS]` only (`[B, 1, D]`).
    pub fn cross_modal_cls(
        &self,
        context: &TextContext,
        ext_txt_masks: Tensor<4>,
        mut visn: Tensor<3>,
        ext_visn_masks: Tensor<4>,
    ) -> (Tensor<3>, Tensor<3>) {
        let mut txt = context.text.clone();
        let last = self.x_layers.len().saturating_sub(1);
        for (i, l) in self.x_layers.iter().enumerate() {
            let rows = if i == last {
                LangRows::Cls
            } else {
                LangRows::All
            };
            let ctx = if i == 0 {
                context.first_layer.as_ref()
            } else {
                None
            };
            (txt, visn) = l.forward_with(
                txt,
                ctx,
                ext_txt_masks.clone(),
                visn,
                ext_visn_masks.clone(),
                rows,
            );
        }
        (txt, visn)
    }
}
