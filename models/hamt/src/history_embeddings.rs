//! `HistoryEmbeddings` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>: the global
//! history token and one token per step, with the panoramic branch (`hist_enc_pano`).

use burn::module::{Module, Param};
use burn::nn::{Dropout, Embedding, Linear};
use burn::tensor::{Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::fused;
use obvln_vlnbert::precision;
use obvln_vlnbert::{BertEncoder, BertEncoderConfig, init};

use crate::HamtConfig;

/// Field names are the official module names; the `pano_*` modules exist only with
/// `hist_enc_pano` (no keys otherwise). All LayerNorms eps 1e-12 (hard-coded), the pano encoder's
/// BERT layers use the config's eps.
#[derive(Module, Debug)]
pub struct HistoryEmbeddings {
    /// `[1, 1, D]`, initialised to zeros.
    pub cls_token: Param<Tensor<3>>,
    pub img_linear: Linear,
    pub img_layer_norm: LayerNorm,
    pub ang_linear: Linear,
    pub ang_layer_norm: LayerNorm,
    /// Step position table (`max_action_steps` rows).
    pub position_embeddings: Embedding,
    /// One row: the history token type.
    pub type_embedding: Embedding,
    pub layer_norm: LayerNorm,
    pub dropout: Dropout,
    pub pano_img_linear: Option<Linear>,
    pub pano_img_layer_norm: Option<LayerNorm>,
    pub pano_ang_linear: Option<Linear>,
    pub pano_ang_layer_norm: Option<LayerNorm>,
    pub pano_encoder: Option<BertEncoder>,
}

impl HistoryEmbeddings {
    pub fn new(c: &HamtConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        let pano = c.hist_enc_pano;
        Self {
            cls_token: Param::from_tensor(Tensor::zeros([1, 1, d], device)),
            img_linear: init::linear(c.image_feat_size, d, std, device),
            img_layer_norm: init::layer_norm(d, 1e-12, device),
            ang_linear: init::linear(c.angle_feat_size, d, std, device),
            ang_layer_norm: init::layer_norm(d, 1e-12, device),
            position_embeddings: init::embedding(c.max_action_steps, d, std, None, device),
            type_embedding: init::embedding(1, d, std, None, device),
            layer_norm: init::layer_norm(d, 1e-12, device),
            dropout: init::dropout(c.bert.hidden_dropout_prob),
            pano_img_linear: pano.then(|| init::linear(c.image_feat_size, d, std, device)),
            pano_img_layer_norm: pano.then(|| init::layer_norm(d, 1e-12, device)),
            pano_ang_linear: pano.then(|| init::linear(c.angle_feat_size, d, std, device)),
            pano_ang_layer_norm: pano.then(|| init::layer_norm(d, 1e-12, device)),
            pano_encoder: pano
                .then(|| BertEncoderConfig::new(c.bert.clone(), c.num_h_pano_layers).init(device)),
        }
    }

    fn type_row(&self) -> Tensor<2> {
        self.type_embedding.weight.val()
    }

    /// The global token `dropout(LN(cls_token + type_embedding[0]))`, `[1, D]` (no position).
    pub fn global(&self) -> Tensor<2> {
        let [_, _, d] = self.cls_token.dims();
        let cls = self.cls_token.val().reshape([1, d]);
        self.dropout
            .forward(self.layer_norm.forward(cls + self.type_row()))
    }

    /// The token of step `step` (`< max_action_steps`): image `[B, F]` and angle `[B, A]` of the
    /// step, its panorama `[B, V, F]` / `[B, V, A]` (used with `hist_enc_pano`, all V views attended,
    /// mean-pooled). Feature dropout is the caller's (`drop_env`). `[B, D]`.
    pub fn step(
        &self,
        img_feats: Tensor<2>,
        ang_feats: Tensor<2>,
        step: usize,
        pano: Option<(Tensor<3>, Tensor<3>)>,
    ) -> Tensor<2> {
        let pos = self.position_embeddings.weight.val().narrow(0, step, 1);
        let mut e = self
            .img_layer_norm
            .forward(precision::linear(&self.img_linear, img_feats))
            + self
                .ang_layer_norm
                .forward(precision::linear(&self.ang_linear, ang_feats))
            + pos
            + self.type_row();
        if let (Some(il), Some(iln), Some(al), Some(aln), Some(enc), Some((pano_img, pano_ang))) = (
            &self.pano_img_linear,
            &self.pano_img_layer_norm,
            &self.pano_ang_linear,
            &self.pano_ang_layer_norm,
            &self.pano_encoder,
            pano,
        ) {
            let p = iln.forward(precision::linear(il, pano_img))
                + aln.forward(precision::linear(al, pano_ang));
            let p = enc.forward(fused::dropout(&self.dropout, p), None);
            let [b, _, d] = p.dims();
            e = e + p.mean_dim(1).reshape([b, d]);
        }
        fused::dropout(&self.dropout, self.layer_norm.forward(e))
    }

    /// True if the panoramic branch exists (`hist_enc_pano`).
    pub fn encodes_pano(&self) -> bool {
        self.pano_encoder.is_some()
    }
}
