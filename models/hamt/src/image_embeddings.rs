//! `ImageEmbeddings` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>: the current
//! observation tokens (no panorama encoder, unlike DUET's class of the same name).

use burn::module::Module;
use burn::nn::{Dropout, Embedding, Linear};
use burn::tensor::{Device, Int, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::init;
use obvln_vlnbert::precision;

use crate::HamtConfig;

/// Image/angle linears with their LayerNorms, the nav-type table (0 non-navigable view,
/// 1 candidate, 2 stop), and the output LayerNorm (all norms eps 1e-12, hard-coded).
#[derive(Module, Debug)]
pub struct ImageEmbeddings {
    pub img_linear: Linear,
    pub img_layer_norm: LayerNorm,
    pub ang_linear: Linear,
    pub ang_layer_norm: LayerNorm,
    pub nav_type_embedding: Embedding,
    pub layer_norm: LayerNorm,
    pub dropout: Dropout,
}

impl ImageEmbeddings {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        Self {
            img_linear: init::linear(c.image_feat_size, d, std, device),
            img_layer_norm: init::layer_norm(d, 1e-12, device),
            ang_linear: init::linear(c.angle_feat_size, d, std, device),
            ang_layer_norm: init::layer_norm(d, 1e-12, device),
            nav_type_embedding: init::embedding(3, d, std, None, device),
            layer_norm: init::layer_norm(d, 1e-12, device),
            dropout: init::dropout(c.bert.hidden_dropout_prob),
        }
    }

    /// `dropout(LN(LN_img(W_img img) + LN_ang(W_ang ang) + type_row + nav_type[nav]))`;
    /// `type_row` is `embeddings.token_type_embeddings[1]` as `[1, 1, D]`.
    pub fn forward(
        &self,
        img_feats: Tensor<3>,
        ang_feats: Tensor<3>,
        type_row: Tensor<3>,
        nav_types: Tensor<2, Int>,
    ) -> Tensor<3> {
        let img = self
            .img_layer_norm
            .forward(precision::linear(&self.img_linear, img_feats));
        let ang = self
            .ang_layer_norm
            .forward(precision::linear(&self.ang_linear, ang_feats));
        let nav = self.nav_type_embedding.forward(nav_types);
        self.dropout
            .forward(self.layer_norm.forward(img + ang + type_row + nav))
    }
}
