//! `BertXAttention` (cross-attention + output block):
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>, the same class
//! in <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py> (where
//! `LXRTXLayer` uses one `visual_attention` in both directions).

use burn::config::Config;
use burn::module::Module;
use burn::tensor::{Device, Tensor};

use crate::bert_layer::{
    BertSelfAttention, BertSelfAttentionConfig, BertSelfOutput, BertSelfOutputConfig, KeyValue,
};
use crate::config::BertConfig;

/// Configuration of [`BertXAttention`].
#[derive(Config, Debug)]
pub struct BertXAttentionConfig {
    pub bert: BertConfig,
    /// Width of the context (keys/values) input; `None` = hidden size.
    pub ctx_dim: Option<usize>,
}

impl BertXAttentionConfig {
    pub fn init(&self, device: &Device) -> BertXAttention {
        BertXAttention {
            att: BertSelfAttentionConfig::new(self.bert.clone())
                .with_ctx_dim(self.ctx_dim)
                .init(device),
            output: BertSelfOutputConfig::new(self.bert.clone()).init(device),
        }
    }
}

/// Cross-attention (queries from `x`, keys/values from the context) + output block.
#[derive(Module, Debug)]
pub struct BertXAttention {
    pub att: BertSelfAttention,
    pub output: BertSelfOutput,
}

impl BertXAttention {
    /// `BertXAttention.forward(input_tensor, ctx_tensor, ctx_att_mask)`.
    pub fn forward(&self, x: Tensor<3>, ctx: Tensor<3>, ctx_mask: Option<Tensor<4>>) -> Tensor<3> {
        self.attend(x, self.att.context(ctx), ctx_mask)
    }

    /// As [`Self::forward`] over the context's precomputed keys/values
    /// ([`BertSelfAttention::context`]).
    pub fn attend(&self, x: Tensor<3>, ctx: KeyValue, ctx_mask: Option<Tensor<4>>) -> Tensor<3> {
        let o = self.att.attend(x.clone(), ctx, ctx_mask);
        self.output.forward(o, x)
    }

    /// As [`Self::attend`] with the queries of `x` precomputed ([`BertSelfAttention::queries`]);
    /// `x` is still the residual.
    pub fn attend_queries(
        &self,
        x: Tensor<3>,
        queries: Tensor<4>,
        ctx: KeyValue,
        ctx_mask: Option<Tensor<4>>,
    ) -> Tensor<3> {
        let o = self.att.attend_queries(queries, ctx, ctx_mask);
        self.output.forward(o, x)
    }
}
