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

    /// The small BERT sizes of the models' `tiny` presets (CPU tests and demos): D 64, 2 heads,
    /// FFN 128, 200 words, 64 positions.
    pub fn tiny() -> Self {
        Self::new()
            .with_hidden_size(64)
            .with_num_attention_heads(2)
            .with_intermediate_size(128)
            .with_vocab_size(200)
            .with_max_position_embeddings(64)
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

/// A model's `config.json` in the official flat form (key names as the official config), or the
/// serialised form of a config that nests [`BertConfig`] under `bert` (its keys are lifted to the
/// top level; top-level keys win). Missing keys keep the caller's defaults; unknown keys are
/// ignored.
#[derive(Debug, Clone)]
pub struct ConfigJson {
    map: serde_json::Map<String, serde_json::Value>,
}

impl ConfigJson {
    pub fn parse(text: &str) -> Result<Self, VlnBertError> {
        let json_error = |e: serde_json::Error| VlnBertError::Config {
            key: "(json)".into(),
            problem: e.to_string(),
        };
        obvln_io::unique_keys(text.as_bytes()).map_err(json_error)?;
        let value: serde_json::Value = serde_json::from_str(text).map_err(json_error)?;
        let serde_json::Value::Object(mut map) = value else {
            return Err(VlnBertError::Config {
                key: "(json)".into(),
                problem: "not a JSON object".into(),
            });
        };
        if let Some(serde_json::Value::Object(bert)) = map.remove("bert") {
            for (k, v) in bert {
                map.entry(k).or_insert(v);
            }
        }
        Ok(Self { map })
    }

    fn typed<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<Option<T>, VlnBertError> {
        match self.map.get(key) {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(v) => {
                serde_json::from_value(v.clone())
                    .map(Some)
                    .map_err(|e| VlnBertError::Config {
                        key: key.into(),
                        problem: format!("{v}: {e}"),
                    })
            }
        }
    }

    /// The raw value of `key`.
    pub fn raw(&self, key: &str) -> Option<&serde_json::Value> {
        self.map.get(key)
    }

    /// Sets `*dst` from `key` if present.
    pub fn set<T: serde::de::DeserializeOwned>(
        &self,
        key: &str,
        dst: &mut T,
    ) -> Result<(), VlnBertError> {
        if let Some(v) = self.typed(key)? {
            *dst = v;
        }
        Ok(())
    }

    /// `base` with the BERT keys of the file applied, validated.
    pub fn bert(&self, base: BertConfig) -> Result<BertConfig, VlnBertError> {
        let mut c = base;
        self.set("hidden_size", &mut c.hidden_size)?;
        self.set("num_attention_heads", &mut c.num_attention_heads)?;
        self.set("intermediate_size", &mut c.intermediate_size)?;
        self.set("vocab_size", &mut c.vocab_size)?;
        self.set("max_position_embeddings", &mut c.max_position_embeddings)?;
        self.set("type_vocab_size", &mut c.type_vocab_size)?;
        self.set("layer_norm_eps", &mut c.layer_norm_eps)?;
        self.set("hidden_dropout_prob", &mut c.hidden_dropout_prob)?;
        self.set(
            "attention_probs_dropout_prob",
            &mut c.attention_probs_dropout_prob,
        )?;
        self.set("initializer_range", &mut c.initializer_range)?;
        c.validate()?;
        Ok(c)
    }
}
