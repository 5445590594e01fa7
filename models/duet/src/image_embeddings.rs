//! `ImageEmbeddings` of <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>,
//! used by `forward_panorama_per_step`.

use burn::module::Module;
use burn::nn::{Dropout, Embedding, Linear};
use burn::tensor::{Bool, Device, Int, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::fused;
use obvln_vlnbert::precision;

use crate::DuetConfig;
use crate::pano_encoder::TransformerEncoder;
use obvln_vlnbert::init;

/// Image/location/nav-type embeddings and the panorama encoder (no object branch: obj_feat_size 0).
#[derive(Module, Debug)]
pub struct ImageEmbeddings {
    pub img_linear: Linear,
    pub img_layer_norm: LayerNorm,
    pub loc_linear: Linear,
    pub loc_layer_norm: LayerNorm,
    pub nav_type_embedding: Embedding,
    pub layer_norm: LayerNorm,
    pub dropout: Dropout,
    pub pano_encoder: Option<TransformerEncoder>,
}

impl ImageEmbeddings {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        Self {
            img_linear: init::linear(c.image_feat_size, d, std, device),
            img_layer_norm: init::layer_norm(d, 1e-12, device),
            loc_linear: init::linear(c.angle_feat_size + 3, d, std, device),
            loc_layer_norm: init::layer_norm(d, 1e-12, device),
            nav_type_embedding: init::embedding(3, d, std, None, device),
            layer_norm: init::layer_norm(d, 1e-12, device),
            dropout: init::dropout(c.bert.hidden_dropout_prob),
            pano_encoder: (c.num_pano_layers > 0).then(|| TransformerEncoder::new(c, device)),
        }
    }

    /// Image + location + nav-type + token-type embedding, LayerNorm, dropout, then the panorama
    /// encoder (`forward_panorama_per_step`); `type_row` is `token_type_embeddings[1]` as `[1, 1, D]`;
    /// `pano_masks` true = valid token.
    pub fn forward(
        &self,
        view_img_fts: Tensor<3>,
        loc_fts: Tensor<3>,
        nav_types: Tensor<2, Int>,
        type_row: Tensor<3>,
        pano_masks: Tensor<2, Bool>,
    ) -> Tensor<3> {
        let img = self
            .img_layer_norm
            .forward(precision::linear(&self.img_linear, view_img_fts));
        let loc = self
            .loc_layer_norm
            .forward(precision::linear(&self.loc_linear, loc_fts));
        let nav = self.nav_type_embedding.forward(nav_types);
        let x = self.layer_norm.forward(img + loc + nav + type_row);
        let x = fused::dropout(&self.dropout, x);
        match &self.pano_encoder {
            Some(enc) => enc.forward(x, Some(pano_masks.bool_not())),
            None => x,
        }
    }
}
