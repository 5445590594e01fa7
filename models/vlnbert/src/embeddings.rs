//! `BertEmbeddings`: <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>
//! (the same class in <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>).
#![allow(non_snake_case)] // official module name `LayerNorm`

use crate::LayerNorm;
use crate::fused;
use burn::config::Config;
use burn::module::Module;
use burn::nn::{Dropout, Embedding};
use burn::tensor::{Device, Int, Tensor};

use crate::config::BertConfig;
use crate::init;

/// Configuration of [`BertEmbeddings`].
#[derive(Config, Debug)]
pub struct BertEmbeddingsConfig {
    pub bert: BertConfig,
}

impl BertEmbeddingsConfig {
    /// Word (padding row 0 zeroed), position and token-type tables, then LayerNorm and dropout, in
    /// that order of parameter draws.
    pub fn init(&self, device: &Device) -> BertEmbeddings {
        let c = &self.bert;
        let std = c.initializer_range;
        BertEmbeddings {
            word_embeddings: init::embedding(c.vocab_size, c.hidden_size, std, Some(0), device),
            position_embeddings: init::embedding(
                c.max_position_embeddings,
                c.hidden_size,
                std,
                None,
                device,
            ),
            token_type_embeddings: init::embedding(
                c.type_vocab_size,
                c.hidden_size,
                std,
                None,
                device,
            ),
            LayerNorm: init::layer_norm(c.hidden_size, c.layer_norm_eps, device),
            dropout: init::dropout(c.hidden_dropout_prob),
        }
    }
}

/// Word + position + token-type embeddings, LayerNorm, dropout.
#[derive(Module, Debug)]
#[allow(non_snake_case)]
pub struct BertEmbeddings {
    pub word_embeddings: Embedding,
    pub position_embeddings: Embedding,
    pub token_type_embeddings: Embedding,
    pub LayerNorm: LayerNorm,
    pub dropout: Dropout,
}

impl BertEmbeddings {
    /// `BertEmbeddings.forward` with token type 0 and positions 0..L.
    pub fn forward(&self, input_ids: Tensor<2, Int>) -> Tensor<3> {
        let [b, l] = input_ids.dims();
        let device = input_ids.device();
        let words = self.word_embeddings.forward(input_ids);
        let pos_ids = Tensor::<1, Int>::arange(0..l as i64, &device)
            .unsqueeze_dim::<2>(0)
            .repeat_dim(0, b);
        let pos = self.position_embeddings.forward(pos_ids);
        let types = self
            .token_type_embeddings
            .forward(Tensor::<2, Int>::zeros([b, l], &device));
        let e = self.LayerNorm.forward(words + pos + types);
        fused::dropout(&self.dropout, e)
    }

    /// Row `t` of the token-type table as `[1, 1, D]` (DUET's panorama and HAMT's observation
    /// tokens use t = 1).
    pub fn token_type_row(&self, t: usize) -> Tensor<3> {
        let w = self.token_type_embeddings.weight.val();
        let [_, d] = w.dims();
        w.narrow(0, t, 1).reshape([1, 1, d])
    }
}
