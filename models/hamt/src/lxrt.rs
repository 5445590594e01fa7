//! `LXRTXLayer` and `LxmertEncoder` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>, built from
//! the shared BERT blocks.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::{
    BertAttention, BertAttentionConfig, BertEncoder, BertEncoderConfig, BertIntermediate,
    BertIntermediateConfig, BertLayer, BertOutput, BertSelfOutputConfig, BertXAttention,
    BertXAttentionConfig,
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
        // cross_att: both directions read the layer's inputs
        let lang_x =
            self.visual_attention
                .forward(lang.clone(), visn.clone(), Some(visn_mask.clone()));
        let visn_x = self
            .visual_attention
            .forward(visn, lang, Some(lang_mask.clone()));
        // self_att
        let lang_s = self.lang_self_att.forward(lang_x, Some(lang_mask));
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
}
