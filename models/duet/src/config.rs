//! Model configuration (`get_vlnbert_models` in map_nav_src/models/vlnbert_init.py).

use burn::config::Config;
use serde::Deserialize;

use crate::DuetError;

/// Configuration of [`crate::GlocalTextPathNavCMT`]; every size is configurable.
#[derive(Config, Debug, PartialEq)]
pub struct DuetConfig {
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
    /// Token-type rows (0 text, 1 panorama).
    #[config(default = 2)]
    pub type_vocab_size: usize,
    /// Epsilon of every BERT-style LayerNorm (the pano-layer norms use 1e-5).
    #[config(default = 1e-12)]
    pub layer_norm_eps: f64,
    /// Raw view feature width.
    #[config(default = 768)]
    pub image_feat_size: usize,
    /// Angle feature width (loc features are angle + 3).
    #[config(default = 4)]
    pub angle_feat_size: usize,
    /// Language BERT layers.
    #[config(default = 9)]
    pub num_l_layers: usize,
    /// Panorama transformer layers (0 = no pano encoder).
    #[config(default = 2)]
    pub num_pano_layers: usize,
    /// Cross-modal layers (each branch).
    #[config(default = 4)]
    pub num_x_layers: usize,
    /// Graph spatial-relation bias in the global branch.
    #[config(default = true)]
    pub graph_sprels: bool,
    /// Dynamic global/local fusion (`sap_fuse_linear`); otherwise weight 0.5.
    #[config(default = true)]
    pub glocal_fuse: bool,
    /// Rows of the global step-id embedding.
    #[config(default = 100)]
    pub max_action_steps: usize,
    /// Dropout of hidden states.
    #[config(default = 0.1)]
    pub hidden_dropout_prob: f64,
    /// Dropout of attention probabilities.
    #[config(default = 0.1)]
    pub attention_probs_dropout_prob: f64,
    /// Dropout on raw view features at the panorama input (`VLNBert` wrapper, `--feat_dropout`).
    #[config(default = 0.4)]
    pub feat_dropout: f64,
    /// Std of the normal init of linears/embeddings (spec §2.4).
    #[config(default = 0.02)]
    pub initializer_range: f64,
}

impl DuetConfig {
    /// Official R2R fine-tuning configuration (spec §1.1).
    pub fn base() -> Self {
        Self::new()
    }

    /// Small configuration for CPU tests and demos.
    pub fn tiny() -> Self {
        Self::new()
            .with_hidden_size(64)
            .with_num_attention_heads(2)
            .with_intermediate_size(128)
            .with_vocab_size(200)
            .with_max_position_embeddings(64)
            .with_image_feat_size(32)
            .with_num_l_layers(1)
            .with_num_pano_layers(1)
            .with_num_x_layers(1)
            .with_max_action_steps(20)
    }

    /// Head width D / heads.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// Checks sizes that the forward pass relies on.
    pub fn validate(&self) -> Result<(), DuetError> {
        if self.num_attention_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_attention_heads)
        {
            return Err(DuetError::Config(format!(
                "hidden_size {} is not a multiple of num_attention_heads {}",
                self.hidden_size, self.num_attention_heads
            )));
        }
        if self.type_vocab_size < 2 {
            return Err(DuetError::Config(format!(
                "type_vocab_size {} < 2 (panorama tokens use row 1)",
                self.type_vocab_size
            )));
        }
        Ok(())
    }

    /// Reads a parity `config.json` (keys named as the official config; missing keys keep the
    /// `base` values, unknown keys are ignored).
    pub fn from_json_file(path: &std::path::Path) -> Result<Self, DuetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DuetError::io(path, e))?;
        Self::from_json_str(&text).map_err(|e| match e {
            DuetError::Config(msg) => DuetError::Config(format!("{}: {msg}", path.display())),
            other => other,
        })
    }

    /// See [`DuetConfig::from_json_file`].
    pub fn from_json_str(text: &str) -> Result<Self, DuetError> {
        let j: OfficialConfigJson =
            serde_json::from_str(text).map_err(|e| DuetError::Config(e.to_string()))?;
        let mut c = Self::base();
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = j.$f { c.$f = v; } )* };
        }
        set!(
            hidden_size,
            num_attention_heads,
            intermediate_size,
            vocab_size,
            max_position_embeddings,
            type_vocab_size,
            layer_norm_eps,
            image_feat_size,
            angle_feat_size,
            num_l_layers,
            num_pano_layers,
            num_x_layers,
            graph_sprels,
            glocal_fuse,
            max_action_steps,
            hidden_dropout_prob,
            attention_probs_dropout_prob,
            feat_dropout,
            initializer_range
        );
        c.validate()?;
        Ok(c)
    }
}

#[derive(Deserialize)]
struct OfficialConfigJson {
    hidden_size: Option<usize>,
    num_attention_heads: Option<usize>,
    intermediate_size: Option<usize>,
    vocab_size: Option<usize>,
    max_position_embeddings: Option<usize>,
    type_vocab_size: Option<usize>,
    layer_norm_eps: Option<f64>,
    image_feat_size: Option<usize>,
    angle_feat_size: Option<usize>,
    num_l_layers: Option<usize>,
    num_pano_layers: Option<usize>,
    num_x_layers: Option<usize>,
    graph_sprels: Option<bool>,
    glocal_fuse: Option<bool>,
    max_action_steps: Option<usize>,
    hidden_dropout_prob: Option<f64>,
    attention_probs_dropout_prob: Option<f64>,
    feat_dropout: Option<f64>,
    initializer_range: Option<f64>,
}
