//! DETR-style pre-norm `TransformerEncoder` of the panorama
//! (<https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/transformer.py>), with
//! `torch.nn.MultiheadAttention` parameters kept packed (`in_proj_weight`, `in_proj_bias`).

use burn::module::{Module, Param};
use burn::nn::{Dropout, Linear};
use burn::tensor::{Bool, Device, Tensor};
use obvln_vlnbert::LayerNorm;
use obvln_vlnbert::fused;
use obvln_vlnbert::precision;

use crate::DuetConfig;
use obvln_vlnbert::{gelu, init};

/// Epsilon of `norm1`/`norm2` (`nn.LayerNorm` default).
pub const PANO_LAYER_EPS: f64 = 1e-5;

/// `torch.nn.MultiheadAttention` (batch-first here; PyTorch layout `in_proj_weight` `[3D, D]`).
#[derive(Module, Debug)]
pub struct MultiheadAttention {
    /// Rows 0..D = Wq, D..2D = Wk, 2D..3D = Wv (PyTorch layout, `[out, in]`).
    pub in_proj_weight: Param<Tensor<2>>,
    pub in_proj_bias: Param<Tensor<1>>,
    pub out_proj: Linear,
    pub dropout: Dropout,
    pub num_heads: usize,
}

impl MultiheadAttention {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        let d = c.bert.hidden_size;
        Self {
            in_proj_weight: Param::from_tensor(init::xavier_uniform(3 * d, d, device)),
            in_proj_bias: Param::from_tensor(Tensor::zeros([3 * d], device)),
            out_proj: init::linear(d, d, c.bert.initializer_range, device),
            dropout: init::dropout(c.bert.attention_probs_dropout_prob),
            num_heads: c.bert.num_attention_heads,
        }
    }

    /// Self-attention; `key_padding_mask` true = padded key (score −inf), as
    /// `F.multi_head_attention_forward` (q scaled by 1/√head_dim before QKᵀ).
    pub fn forward(&self, x: Tensor<3>, key_padding_mask: Option<Tensor<2, Bool>>) -> Tensor<3> {
        let [b, l, d] = x.dims();
        let h = self.num_heads;
        let hd = d / h;
        let w = self.in_proj_weight.val();
        let bias = self.in_proj_bias.val();
        let proj = precision::linear_tensor(x, w.transpose(), Some(bias));
        let split = |i: usize| {
            proj.clone()
                .narrow(2, i * d, d)
                .reshape([b, l, h, hd])
                .swap_dims(1, 2)
        };
        let q = split(0).mul_scalar(1.0 / (hd as f64).sqrt());
        let k = split(1);
        let v = split(2);
        let mut scores = precision::matmul(q, k.swap_dims(2, 3));
        if let Some(m) = key_padding_mask {
            let m4 = m.unsqueeze_dims::<4>(&[1, 2]).expand([b, h, l, l]);
            scores = scores.mask_fill(m4, f32::NEG_INFINITY);
        }
        let probs = fused::dropout(&self.dropout, fused::softmax(scores, 3));
        let ctx = precision::matmul(probs, v)
            .swap_dims(1, 2)
            .reshape([b, l, d]);
        precision::linear(&self.out_proj, ctx)
    }
}

/// `TransformerEncoderLayer` with `normalize_before = true`.
#[derive(Module, Debug)]
pub struct TransformerEncoderLayer {
    pub self_attn: MultiheadAttention,
    pub linear1: Linear,
    pub linear2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub dropout: Dropout,
    pub dropout1: Dropout,
    pub dropout2: Dropout,
}

impl TransformerEncoderLayer {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        let (d, std) = (c.bert.hidden_size, c.bert.initializer_range);
        Self {
            self_attn: MultiheadAttention::new(c, device),
            linear1: init::linear(d, c.bert.intermediate_size, std, device),
            linear2: init::linear(c.bert.intermediate_size, d, std, device),
            norm1: init::layer_norm(d, PANO_LAYER_EPS, device),
            norm2: init::layer_norm(d, PANO_LAYER_EPS, device),
            dropout: init::dropout(c.bert.hidden_dropout_prob),
            dropout1: init::dropout(c.bert.hidden_dropout_prob),
            dropout2: init::dropout(c.bert.hidden_dropout_prob),
        }
    }

    /// `forward_pre`.
    pub fn forward(&self, x: Tensor<3>, key_padding_mask: Option<Tensor<2, Bool>>) -> Tensor<3> {
        let a = self
            .self_attn
            .forward(self.norm1.forward(x.clone()), key_padding_mask);
        let x = x + fused::dropout(&self.dropout1, a);
        let f = precision::linear(&self.linear1, self.norm2.forward(x.clone()));
        let f = precision::linear(&self.linear2, fused::dropout(&self.dropout, gelu(f)));
        x + fused::dropout(&self.dropout2, f)
    }
}

/// `TransformerEncoder(layers, norm = LN(eps 1e-12), batch_first)`.
#[derive(Module, Debug)]
pub struct TransformerEncoder {
    pub layers: Vec<TransformerEncoderLayer>,
    pub norm: LayerNorm,
}

impl TransformerEncoder {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            layers: (0..c.num_pano_layers)
                .map(|_| TransformerEncoderLayer::new(c, device))
                .collect(),
            norm: init::layer_norm(c.bert.hidden_size, 1e-12, device),
        }
    }

    pub fn forward(
        &self,
        mut x: Tensor<3>,
        key_padding_mask: Option<Tensor<2, Bool>>,
    ) -> Tensor<3> {
        for l in &self.layers {
            x = l.forward(x, key_padding_mask.clone());
        }
        self.norm.forward(x)
    }
}
