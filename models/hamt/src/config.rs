//! Model configuration: `bert-base-uncased` plus the overrides of `get_vlnbert_models` in
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vlnbert_init.py>, with the
//! values of `finetune_src/scripts/run_r2r.sh` as defaults.

use burn::config::Config;
use obvln_vlnbert::{BertConfig, ConfigJson, VlnBertError};

use crate::HamtError;

/// Configuration of [`crate::NavCMT`] and [`crate::Critic`]; every size is configurable.
#[derive(Config, Debug, PartialEq)]
pub struct HamtConfig {
    /// Sizes of the BERT blocks (hidden width, heads, FFN width, tables, LayerNorm eps of the
    /// BERT-style norms, dropouts, init std). The embedding and head LayerNorms use 1e-12.
    #[config(default = "BertConfig::new()")]
    pub bert: BertConfig,
    /// Raw view feature width (ViT-B/16: 768).
    #[config(default = 768)]
    pub image_feat_size: usize,
    /// Angle feature width.
    #[config(default = 4)]
    pub angle_feat_size: usize,
    /// Language BERT layers (`encoder.layer`).
    #[config(default = 9)]
    pub num_l_layers: usize,
    /// Cross-modal LXRT layers (`encoder.x_layers`).
    #[config(default = 4)]
    pub num_x_layers: usize,
    /// History tokens encode the step's panorama (`hist_enc_pano`).
    #[config(default = true)]
    pub hist_enc_pano: bool,
    /// BERT layers of the history panorama encoder (`hist_pano_num_layers`).
    #[config(default = 2)]
    pub num_h_pano_layers: usize,
    /// Rows of the history step-position table.
    #[config(default = 100)]
    pub max_action_steps: usize,
    /// Dropout inside `next_action` (`pred_head_dropout_prob`).
    #[config(default = 0.1)]
    pub pred_head_dropout_prob: f64,
    /// Dropout on raw image features (`VLNBertCMT.drop_env`, `--feat_dropout`).
    #[config(default = 0.4)]
    pub feat_dropout: f64,
    /// The language pass is detached: no gradient reaches the word/position embeddings or the
    /// language layers (`--fix_lang_embedding`; `update_lang_bert = !fix_lang_embedding`).
    #[config(default = true)]
    pub fix_lang_embedding: bool,
    /// History tokens are detached: no `hist_embeddings` parameter trains
    /// (`--fix_hist_embedding`).
    #[config(default = true)]
    pub fix_hist_embedding: bool,
    /// Observation embeddings are detached (`--fix_obs_embedding`).
    #[config(default = false)]
    pub fix_obs_embedding: bool,
    /// Hidden width of the critic (`state2value.0`; 512 in the reference).
    #[config(default = 512)]
    pub critic_hidden_size: usize,
    /// Dropout of the critic (`--dropout`).
    #[config(default = 0.5)]
    pub critic_dropout: f64,
}

/// Options of the reference that this port supports only at their `run_r2r.sh` value.
const FIXED: [(&str, &str); 4] = [
    ("num_h_layers", "0"),
    ("num_r_layers", "0"),
    ("no_lang_ca", "false"),
    ("act_pred_token", "\"ob_txt\""),
];

impl HamtConfig {
    /// `run_r2r.sh` (ViT-B/16 features, 9 language / 4 cross-modal layers, panoramic history with
    /// 2 layers): NavCMT has 170,431,489 parameters.
    pub fn base() -> Self {
        Self::new()
    }

    /// Small configuration for CPU tests and demos.
    pub fn tiny() -> Self {
        Self::new()
            .with_bert(BertConfig::tiny())
            .with_image_feat_size(32)
            .with_num_l_layers(1)
            .with_num_x_layers(1)
            .with_num_h_pano_layers(1)
            .with_max_action_steps(20)
            .with_critic_hidden_size(32)
    }

    /// Head width D / heads.
    pub fn head_dim(&self) -> usize {
        self.bert.head_dim()
    }

    /// Checks sizes that the forward pass relies on.
    pub fn validate(&self) -> Result<(), HamtError> {
        self.bert.validate().map_err(config_err)?;
        if self.bert.type_vocab_size < 2 {
            return Err(HamtError::Config {
                key: "type_vocab_size".into(),
                problem: format!(
                    "{} < 2 (observation tokens use row 1)",
                    self.bert.type_vocab_size
                ),
            });
        }
        if self.max_action_steps == 0 {
            return Err(HamtError::Config {
                key: "max_action_steps".into(),
                problem: "0 rows: no history step could be embedded".into(),
            });
        }
        Ok(())
    }

    /// Reads a parity `config.json` (keys named as the official config, flat; missing keys keep
    /// the `base` values, unknown keys are ignored). The serialised form of this struct (with the
    /// BERT sizes under `bert`) reads the same. Options the port does not implement
    /// (`num_h_layers`, `num_r_layers` ≠ 0, `no_lang_ca`, `act_pred_token` ≠ `ob_txt`) are errors.
    pub fn from_json_file(path: &std::path::Path) -> Result<Self, HamtError> {
        let text = std::fs::read_to_string(path).map_err(|e| VlnBertError::io(path, e))?;
        Self::from_json_str(&text).map_err(|e| match e {
            HamtError::Config { key, problem } => HamtError::Config {
                key,
                problem: format!("{}: {problem}", path.display()),
            },
            other => other,
        })
    }

    /// See [`HamtConfig::from_json_file`].
    pub fn from_json_str(text: &str) -> Result<Self, HamtError> {
        let mut c = Self::base();
        let read = |c: &mut Self| -> Result<ConfigJson, VlnBertError> {
            let j = ConfigJson::parse(text)?;
            c.bert = j.bert(c.bert.clone())?;
            j.set("image_feat_size", &mut c.image_feat_size)?;
            j.set("angle_feat_size", &mut c.angle_feat_size)?;
            j.set("num_l_layers", &mut c.num_l_layers)?;
            j.set("num_x_layers", &mut c.num_x_layers)?;
            j.set("hist_enc_pano", &mut c.hist_enc_pano)?;
            j.set("num_h_pano_layers", &mut c.num_h_pano_layers)?;
            j.set("max_action_steps", &mut c.max_action_steps)?;
            j.set("pred_head_dropout_prob", &mut c.pred_head_dropout_prob)?;
            j.set("feat_dropout", &mut c.feat_dropout)?;
            j.set("fix_lang_embedding", &mut c.fix_lang_embedding)?;
            j.set("fix_hist_embedding", &mut c.fix_hist_embedding)?;
            j.set("fix_obs_embedding", &mut c.fix_obs_embedding)?;
            j.set("critic_hidden_size", &mut c.critic_hidden_size)?;
            j.set("critic_dropout", &mut c.critic_dropout)?;
            Ok(j)
        };
        let j = read(&mut c).map_err(config_err)?;
        for (key, supported) in FIXED {
            if let Some(v) = j.raw(key).filter(|v| !v.is_null()).map(ToString::to_string)
                && v != supported
            {
                return Err(HamtError::Config {
                    key: key.into(),
                    problem: format!("{v} is not supported (only {supported}, as run_r2r.sh)"),
                });
            }
        }
        c.validate()?;
        Ok(c)
    }
}

/// Config errors of the shared reader keep their key as [`HamtError::Config`].
fn config_err(e: VlnBertError) -> HamtError {
    match e {
        VlnBertError::Config { key, problem } => HamtError::Config { key, problem },
        other => other.into(),
    }
}
