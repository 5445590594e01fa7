//! [`BertConfig`]: the `BertConfig` fields that the shared blocks read (HF `transformers`
//! `BertConfig`, as built by `get_vlnbert_models` in
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vlnbert_init.py> and
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vlnbert_init.py>).

use burn::config::Config;

use crate::VlnBertError;

/// Sizes, dropouts and init of the BERT blocks; defaults are `bert-base-uncased`.
#[derive(Config, Debug, PartialEq)]
pub struct BertConfig {
    /// Hidden width D.
    #[config(default = 768)]
    pub hidden_size: usize,
    /// Attention heads (D must be divisible by it).
    #[config(default = 12)]
    pub num_attention_heads: usize,
    /// FFN width.
    #[config(default = 3072)]
    pub intermediate_size: usize,
    /// Word-embedding rows.
    #[config(default = 30522)]
    pub vocab_size: usize,
    /// Text position-embedding rows.
    #[config(default = 512)]
    pub max_position_embeddings: usize,
    /// Token-type rows.
    #[config(default = 2)]
    pub type_vocab_size: usize,
    /// Epsilon of every BERT LayerNorm.
    #[config(default = 1e-12)]
    pub layer_norm_eps: f64,
    /// Dropout of hidden states.
    #[config(default = 0.1)]
    pub hidden_dropout_prob: f64,
    /// Dropout of attention probabilities.
    #[config(default = 0.1)]
    pub attention_probs_dropout_prob: f64,
    /// Std of the normal init of linears/embeddings (`BertPreTrainedModel._init_weights`).
    #[config(default = 0.02)]
    pub initializer_range: f64,
}

impl BertConfig {
    /// `bert-base-uncased`.
    pub fn base() -> Self {
        Self::new()
    }

    /// Head width D / heads.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// Checks the sizes the attention relies on.
    pub fn validate(&self) -> Result<(), VlnBertError> {
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err(VlnBertError::Config {
                key: "num_attention_heads".into(),
                problem: format!(
                    "hidden_size {} is not a multiple of num_attention_heads {}",
                    self.hidden_size, self.num_attention_heads
                ),
            });
        }
        Ok(())
    }
}
