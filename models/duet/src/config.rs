//! Model configuration (`get_vlnbert_models` in
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vlnbert_init.py>).

use burn::config::Config;
use obvln_vlnbert::{BertConfig, ConfigJson};

use crate::DuetError;

/// Configuration of [`crate::GlocalTextPathNavCMT`]; every size is configurable.
#[derive(Config, Debug, PartialEq)]
pub struct DuetConfig {
    /// Sizes of the BERT blocks (hidden width, heads, FFN width, tables, LayerNorm eps of the
    /// BERT-style norms, dropouts, init std); the pano-layer norms use 1e-5.
    #[config(default = "BertConfig::new()")]
    pub bert: BertConfig,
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
    /// Dropout on raw view features at the panorama input (`VLNBert` wrapper, `--feat_dropout`).
    #[config(default = 0.4)]
    pub feat_dropout: f64,
}

impl DuetConfig {
    /// Official R2R fine-tuning configuration (`map_nav_src/r2r/parser.py` and `vlnbert_init.py`
    /// at <https://github.com/cshizhe/VLN-DUET/tree/93e8b23/map_nav_src>).
    pub fn base() -> Self {
        Self::new()
    }

    /// Small configuration for CPU tests and demos.
    pub fn tiny() -> Self {
        Self::new()
            .with_bert(BertConfig::tiny())
            .with_image_feat_size(32)
            .with_num_l_layers(1)
            .with_num_pano_layers(1)
            .with_num_x_layers(1)
            .with_max_action_steps(20)
    }

    /// Head width D / heads.
    pub fn head_dim(&self) -> usize {
        self.bert.head_dim()
    }

    /// Checks sizes that the forward pass relies on.
    pub fn validate(&self) -> Result<(), DuetError> {
        self.bert.validate().map_err(config_err)?;
        if self.bert.type_vocab_size < 2 {
            return Err(DuetError::Config {
                key: "type_vocab_size".into(),
                problem: format!(
                    "{} < 2 (panorama tokens use row 1)",
                    self.bert.type_vocab_size
                ),
            });
        }
        Ok(())
    }

    /// Reads a parity `config.json` (keys named as the official config, flat; missing keys keep
    /// the `base` values, unknown keys are ignored). The serialised form of this struct (the
    /// checkpoints' `model_config.json`, with the BERT sizes under `bert`) reads the same.
    pub fn from_json_file(path: &std::path::Path) -> Result<Self, DuetError> {
        let text =
            std::fs::read_to_string(path).map_err(|e| obvln_vlnbert::VlnBertError::io(path, e))?;
        Self::from_json_str(&text).map_err(|e| match e {
            DuetError::Config { key, problem } => DuetError::Config {
                key,
                problem: format!("{}: {problem}", path.display()),
            },
            other => other,
        })
    }

    /// See [`DuetConfig::from_json_file`].
    pub fn from_json_str(text: &str) -> Result<Self, DuetError> {
        let read = |c: &mut Self| -> Result<(), obvln_vlnbert::VlnBertError> {
            let j = ConfigJson::parse(text)?;
            c.bert = j.bert(c.bert.clone())?;
            j.set("image_feat_size", &mut c.image_feat_size)?;
            j.set("angle_feat_size", &mut c.angle_feat_size)?;
            j.set("num_l_layers", &mut c.num_l_layers)?;
            j.set("num_pano_layers", &mut c.num_pano_layers)?;
            j.set("num_x_layers", &mut c.num_x_layers)?;
            j.set("graph_sprels", &mut c.graph_sprels)?;
            j.set("glocal_fuse", &mut c.glocal_fuse)?;
            j.set("max_action_steps", &mut c.max_action_steps)?;
            j.set("feat_dropout", &mut c.feat_dropout)
        };
        let mut c = Self::base();
        read(&mut c).map_err(config_err)?;
        c.validate()?;
        Ok(c)
    }
}

/// Config errors of the shared reader keep their key as [`DuetError::Config`].
fn config_err(e: obvln_vlnbert::VlnBertError) -> DuetError {
    match e {
        obvln_vlnbert::VlnBertError::Config { key, problem } => DuetError::Config { key, problem },
        other => other.into(),
    }
}
