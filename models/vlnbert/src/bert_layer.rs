//! `BertSelfAttention`/`BertOutAttention`, `BertSelfOutput`, `BertAttention`, `BertIntermediate`,
//! `BertOutput`, `BertLayer`, `BertEncoder`/`LanguageEncoder`:
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>, the same
//! classes in <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>.
//!
//! Each `*Config::init` draws its parameters from the device RNG in the order the fields are listed
//! (as the official `__init__`), so a seeded device gives the same weights every time.
#![allow(non_snake_case)] // official module name `LayerNorm`

use crate::LayerNorm;
use crate::fused;
use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, Linear};
use burn::tensor::{Device, Tensor};

use crate::config::BertConfig;
use crate::init;
use crate::precision;

/// Exact (erf) GELU, the official `gelu` / `F.gelu` (`hidden_act = "gelu"`), not the tanh
/// approximation.
pub fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    burn::tensor::activation::gelu(x)
}

/// Keys and values of one attention layer, split into heads (`[B, H, L, D/H]`).
#[derive(Clone, Debug)]
pub struct KeyValue {
    pub key: Tensor<4>,
    pub value: Tensor<4>,
}

/// Configuration of [`BertSelfAttention`].
#[derive(Config, Debug)]
pub struct BertSelfAttentionConfig {
    pub bert: BertConfig,
    /// Width of the key/value input (`BertOutAttention`'s `ctx_dim`); `None` = hidden size.
    pub ctx_dim: Option<usize>,
}

impl BertSelfAttentionConfig {
    pub fn init(&self, device: &Device) -> BertSelfAttention {
        let c = &self.bert;
        let (d, std) = (c.hidden_size, c.initializer_range);
        let ctx = self.ctx_dim.unwrap_or(d);
        BertSelfAttention {
            query: init::linear(d, d, std, device),
            key: init::linear(ctx, d, std, device),
            value: init::linear(ctx, d, std, device),
            dropout: init::dropout(c.attention_probs_dropout_prob),
            num_heads: c.num_attention_heads,
        }
    }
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
            key: self.heads(precision::linear(&self.key, ctx.clone())),
            value: self.heads(precision::linear(&self.value, ctx)),
        }
    }

    /// Attention of queries from `x` over precomputed keys/values.
    pub fn attend(&self, x: Tensor<3>, kv: KeyValue, mask: Option<Tensor<4>>) -> Tensor<3> {
        self.attend_queries(self.queries(x), kv, mask)
    }

    /// The queries of `x`, split into heads: `[B, H, Lq, D/H]`.
    pub fn queries(&self, x: Tensor<3>) -> Tensor<4> {
        self.heads(precision::linear(&self.query, x))
    }

    /// Attention of precomputed queries ([`Self::queries`]) over precomputed keys/values.
    pub fn attend_queries(&self, q: Tensor<4>, kv: KeyValue, mask: Option<Tensor<4>>) -> Tensor<3> {
        let [b, h, lq, hd] = q.dims();
        let d = h * hd;
        let (k, v) = (kv.key, kv.value);
        let mut scores = precision::matmul(q, k.swap_dims(2, 3)).div_scalar((hd as f64).sqrt());
        if let Some(m) = mask {
            scores = scores + m;
        }
        let probs = fused::dropout(&self.dropout, fused::softmax(scores, 3));
        precision::matmul(probs, v)
            .swap_dims(1, 2)
            .reshape([b, lq, d])
    }
}

/// Configuration of [`BertSelfOutput`] (and of [`BertOutput`], whose input is the FFN width).
#[derive(Config, Debug)]
pub struct BertSelfOutputConfig {
    pub bert: BertConfig,
    /// Input width of `dense`; `None` = hidden size (`BertSelfOutput`).
    pub input_size: Option<usize>,
}

impl BertSelfOutputConfig {
    /// `BertOutput`: dense from `intermediate_size` back to the hidden size.
    pub fn bert_output(bert: BertConfig) -> Self {
        let d_in = bert.intermediate_size;
        Self::new(bert).with_input_size(Some(d_in))
    }

    pub fn init(&self, device: &Device) -> BertSelfOutput {
        let c = &self.bert;
        let d_in = self.input_size.unwrap_or(c.hidden_size);
        BertSelfOutput {
            dense: init::linear(d_in, c.hidden_size, c.initializer_range, device),
            LayerNorm: init::layer_norm(c.hidden_size, c.layer_norm_eps, device),
            dropout: init::dropout(c.hidden_dropout_prob),
        }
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
    pub fn forward(&self, h: Tensor<3>, residual: Tensor<3>) -> Tensor<3> {
        let h = fused::dropout(&self.dropout, precision::linear(&self.dense, h));
        self.LayerNorm.forward(h + residual)
    }
}

/// `BertOutput` (dense from the FFN width back to D; [`BertSelfOutputConfig::bert_output`]).
pub type BertOutput = BertSelfOutput;

/// Configuration of [`BertAttention`].
#[derive(Config, Debug)]
pub struct BertAttentionConfig {
    pub bert: BertConfig,
}

impl BertAttentionConfig {
    pub fn init(&self, device: &Device) -> BertAttention {
        BertAttention {
            self_: BertSelfAttentionConfig::new(self.bert.clone()).init(device),
            output: BertSelfOutputConfig::new(self.bert.clone()).init(device),
        }
    }
}

/// `BertAttention` = self-attention + output block. Field `self_` is the official `self`.
#[derive(Module, Debug)]
pub struct BertAttention {
    pub self_: BertSelfAttention,
    pub output: BertSelfOutput,
}

impl BertAttention {
    pub fn forward(&self, x: Tensor<3>, mask: Option<Tensor<4>>) -> Tensor<3> {
        let ctx = self.self_.forward(x.clone(), x.clone(), mask);
        self.output.forward(ctx, x)
    }

    /// The rows `start..start + len` of [`Self::forward`]`(x, mask)`: those rows' queries over the
    /// keys/values of all of `x` (a row's output depends on the other rows only through them).
    pub fn forward_rows(
        &self,
        x: Tensor<3>,
        mask: Option<Tensor<4>>,
        start: usize,
        len: usize,
    ) -> Tensor<3> {
        let rows = x.clone().narrow(1, start, len);
        let ctx = self.self_.forward(rows.clone(), x, mask);
        self.output.forward(ctx, rows)
    }
}

/// Configuration of [`BertIntermediate`].
#[derive(Config, Debug)]
pub struct BertIntermediateConfig {
    pub bert: BertConfig,
}

impl BertIntermediateConfig {
    pub fn init(&self, device: &Device) -> BertIntermediate {
        let c = &self.bert;
        BertIntermediate {
            dense: init::linear(
                c.hidden_size,
                c.intermediate_size,
                c.initializer_range,
                device,
            ),
        }
    }
}

/// `BertIntermediate`: GELU(W x + b) (exact erf [`gelu`]).
#[derive(Module, Debug)]
pub struct BertIntermediate {
    pub dense: Linear,
}

impl BertIntermediate {
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        gelu(precision::linear(&self.dense, x))
    }
}

/// Configuration of [`BertLayer`].
#[derive(Config, Debug)]
pub struct BertLayerConfig {
    pub bert: BertConfig,
}

impl BertLayerConfig {
    pub fn init(&self, device: &Device) -> BertLayer {
        BertLayer {
            attention: BertAttentionConfig::new(self.bert.clone()).init(device),
            intermediate: BertIntermediateConfig::new(self.bert.clone()).init(device),
            output: BertSelfOutputConfig::bert_output(self.bert.clone()).init(device),
        }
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
    pub fn forward(&self, x: Tensor<3>, mask: Option<Tensor<4>>) -> Tensor<3> {
        let a = self.attention.forward(x, mask);
        self.output.forward(self.intermediate.forward(a.clone()), a)
    }
}

/// Configuration of [`BertEncoder`].
#[derive(Config, Debug)]
pub struct BertEncoderConfig {
    pub bert: BertConfig,
    /// Number of [`BertLayer`]s (`num_l_layers`, HAMT's `num_h_pano_layers`, …).
    pub num_layers: usize,
}

impl BertEncoderConfig {
    pub fn init(&self, device: &Device) -> BertEncoder {
        BertEncoder {
            layer: (0..self.num_layers)
                .map(|_| BertLayerConfig::new(self.bert.clone()).init(device))
                .collect(),
        }
    }
}

/// A stack of [`BertLayer`]s under `layer.N` (`BertEncoder`; DUET's `LanguageEncoder`, HAMT's
/// history pano encoder and the language layers of its `LxmertEncoder` have this form).
#[derive(Module, Debug)]
pub struct BertEncoder {
    pub layer: Vec<BertLayer>,
}

impl BertEncoder {
    /// `ext_mask` is the additive mask ([`crate::init::extend_neg_masks`]); `None` attends to all.
    pub fn forward(&self, mut x: Tensor<3>, ext_mask: Option<Tensor<4>>) -> Tensor<3> {
        for l in &self.layer {
            x = l.forward(x, ext_mask.clone());
        }
        x
    }
}

/// DUET's `LanguageEncoder` (`num_l_layers` BertLayers with the −10000 text mask).
pub type LanguageEncoder = BertEncoder;
