//! `BertSelfAttention`/`BertOutAttention`, `BertSelfOutput`, `BertAttention`, `BertIntermediate`,
//! `BertOutput`, `BertLayer` (map_nav_src/models/vilmodel.py).
#![allow(non_snake_case)] // official module name `LayerNorm`

use burn::module::Module;
use burn::nn::{Dropout, LayerNorm, Linear};
use burn::tensor::activation::{gelu, softmax};
use burn::tensor::{Device, Tensor};

use crate::DuetConfig;
use crate::init;

/// Keys and values of one attention layer, split into heads (`[B, H, L, D/H]`).
#[derive(Clone, Debug)]
pub struct KeyValue {
    pub key: Tensor<4>,
    pub value: Tensor<4>,
}

/// Multi-head attention with separate q/k/v linears (`BertSelfAttention`, `BertOutAttention`).
#[derive(Module, Debug)]
pub struct BertSelfAttention {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub dropout: Dropout,
    pub num_heads: usize,
}

impl BertSelfAttention {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        let (d, std) = (c.hidden_size, c.initializer_range);
        Self {
            query: init::linear(d, d, std, device),
            key: init::linear(d, d, std, device),
            value: init::linear(d, d, std, device),
            dropout: init::dropout(c.attention_probs_dropout_prob),
            num_heads: c.num_attention_heads,
        }
    }

    fn heads(&self, x: Tensor<3>) -> Tensor<4> {
        let [b, l, d] = x.dims();
        x.reshape([b, l, self.num_heads, d / self.num_heads])
            .swap_dims(1, 2)
    }

    /// Queries from `x`, keys/values from `ctx`; `mask` is additive, broadcast to `[B, H, Lq, Lk]`.
    pub fn forward(&self, x: Tensor<3>, ctx: Tensor<3>, mask: Option<Tensor<4>>) -> Tensor<3> {
        self.attend(x, self.context(ctx), mask)
    }

    /// Keys and values of `ctx`, split into heads: `[B, H, Lk, D/H]` each.
    pub fn context(&self, ctx: Tensor<3>) -> KeyValue {
        KeyValue {
            key: self.heads(self.key.forward(ctx.clone())),
            value: self.heads(self.value.forward(ctx)),
        }
    }

    /// Attention of queries from `x` over precomputed keys/values.
    pub fn attend(&self, x: Tensor<3>, kv: KeyValue, mask: Option<Tensor<4>>) -> Tensor<3> {
        let [b, lq, d] = x.dims();
        let hd = d / self.num_heads;
        let q = self.heads(self.query.forward(x));
        let (k, v) = (kv.key, kv.value);
        let mut scores = q.matmul(k.swap_dims(2, 3)).div_scalar((hd as f64).sqrt());
        if let Some(m) = mask {
            scores = scores + m;
        }
        let probs = self.dropout.forward(softmax(scores, 3));
        probs.matmul(v).swap_dims(1, 2).reshape([b, lq, d])
    }
}

/// `y = LN(Dropout(W h + b) + residual)` (`BertSelfOutput`; `BertOutput` has the same form).
#[derive(Module, Debug)]
#[allow(non_snake_case)]
pub struct BertSelfOutput {
    pub dense: Linear,
    pub LayerNorm: LayerNorm,
    pub dropout: Dropout,
}

impl BertSelfOutput {
    pub fn new(d_in: usize, c: &DuetConfig, device: &Device) -> Self {
        Self {
            dense: init::linear(d_in, c.hidden_size, c.initializer_range, device),
            LayerNorm: init::layer_norm(c.hidden_size, c.layer_norm_eps, device),
            dropout: init::dropout(c.hidden_dropout_prob),
        }
    }

    pub fn forward(&self, h: Tensor<3>, residual: Tensor<3>) -> Tensor<3> {
        let h = self.dropout.forward(self.dense.forward(h));
        self.LayerNorm.forward(h + residual)
    }
}

/// `BertOutput` (dense from the FFN width back to D).
pub type BertOutput = BertSelfOutput;

/// `BertAttention` = self-attention + output block. Field `self_` is the official `self`.
#[derive(Module, Debug)]
pub struct BertAttention {
    pub self_: BertSelfAttention,
    pub output: BertSelfOutput,
}

impl BertAttention {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            self_: BertSelfAttention::new(c, device),
            output: BertSelfOutput::new(c.hidden_size, c, device),
        }
    }

    pub fn forward(&self, x: Tensor<3>, mask: Option<Tensor<4>>) -> Tensor<3> {
        let ctx = self.self_.forward(x.clone(), x.clone(), mask);
        self.output.forward(ctx, x)
    }
}

/// `BertIntermediate`: GELU(W x + b) (exact erf GELU).
#[derive(Module, Debug)]
pub struct BertIntermediate {
    pub dense: Linear,
}

impl BertIntermediate {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            dense: init::linear(
                c.hidden_size,
                c.intermediate_size,
                c.initializer_range,
                device,
            ),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        gelu(self.dense.forward(x))
    }
}

/// `BertLayer` (post-LN).
#[derive(Module, Debug)]
pub struct BertLayer {
    pub attention: BertAttention,
    pub intermediate: BertIntermediate,
    pub output: BertOutput,
}

impl BertLayer {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            attention: BertAttention::new(c, device),
            intermediate: BertIntermediate::new(c, device),
            output: BertSelfOutput::new(c.intermediate_size, c, device),
        }
    }

    pub fn forward(&self, x: Tensor<3>, mask: Option<Tensor<4>>) -> Tensor<3> {
        let a = self.attention.forward(x, mask);
        self.output.forward(self.intermediate.forward(a.clone()), a)
    }
}

/// `LanguageEncoder`: `num_l_layers` BertLayers with the −10000 text mask.
#[derive(Module, Debug)]
pub struct LanguageEncoder {
    pub layer: Vec<BertLayer>,
}

impl LanguageEncoder {
    pub fn new(c: &DuetConfig, device: &Device) -> Self {
        Self {
            layer: (0..c.num_l_layers)
                .map(|_| BertLayer::new(c, device))
                .collect(),
        }
    }

    pub fn forward(&self, mut x: Tensor<3>, ext_mask: Tensor<4>) -> Tensor<3> {
        for l in &self.layer {
            x = l.forward(x, Some(ext_mask.clone()));
        }
        x
    }
}
