//! The training configuration (TOML), validated with errors that name the offending key.

use std::path::{Path, PathBuf};

use obvln_agent::{ExpertGoal, GraphMode};
use obvln_env::Fidelity;
use serde::{Deserialize, Serialize};

use crate::sampling::Strategy;

/// Configuration errors; every message names the file and key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: {source}")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: key `{key}`: {problem}")]
    Invalid {
        file: PathBuf,
        key: String,
        problem: String,
    },
}

/// Whole run configuration (`configs/*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Run name: outputs go to `<runs_dir>/<name>/`.
    pub name: String,
    #[serde(default = "default_runs_dir")]
    pub runs_dir: PathBuf,
    #[serde(default)]
    pub seed: u64,
    /// `cpu` (burn flex), `tch-cpu`, `tch-cuda:N`.
    #[serde(default = "default_device")]
    pub device: String,
    /// `reference` = released code; `paper` = walkable teacher path, one seen-node formula.
    #[serde(default)]
    pub fidelity: Fidelity,
    pub data: DataConfig,
    #[serde(default)]
    pub model: ModelConfig,
    #[serde(default)]
    pub agent: AgentSection,
    #[serde(default)]
    pub train: TrainSection,
    #[serde(default)]
    pub optim: OptimConfig,
    #[serde(default = "default_sampling")]
    pub sampling: Strategy,
}

fn default_runs_dir() -> PathBuf {
    PathBuf::from("runs")
}
fn default_device() -> String {
    "cpu".into()
}
fn default_sampling() -> Strategy {
    Strategy::None
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    /// Data root (connectivity/, R2R/, tokenizer/, features/, R2R-UNO/). `"$VLN_DATA_DIR"` or a
    /// path; relative paths are relative to the working directory.
    pub root: String,
    #[serde(default = "default_train_split")]
    pub train_split: String,
    #[serde(default = "default_eval_splits")]
    pub eval_splits: Vec<String>,
    /// Block sets loaded for training (released: `max_train_edge = 1`; paper: 1, 2, 3).
    #[serde(default = "default_train_blocks")]
    pub train_blocks: Vec<usize>,
    /// Block sets evaluated (Table 2: 1, 2, 3).
    #[serde(default = "default_eval_blocks")]
    pub eval_blocks: Vec<usize>,
    /// View features, relative to the root.
    #[serde(default = "default_features")]
    pub features: String,
    /// Inpainted features, relative to the root ("" = none).
    #[serde(default = "default_inpaint")]
    pub inpaint_features: String,
    #[serde(default = "yes")]
    pub use_inpaint: bool,
    /// PREVALENT augmentation file (alternates with R2R, one iteration each); "" = none.
    #[serde(default)]
    pub aug: String,
    #[serde(default = "default_instr_len")]
    pub max_instr_len: usize,
    /// Evaluate at most this many episodes per split and set (0 = all); a seeded subset.
    #[serde(default)]
    pub max_eval_episodes: usize,
}

fn default_train_split() -> String {
    "train".into()
}
fn default_eval_splits() -> Vec<String> {
    vec!["val_seen".into(), "val_unseen".into()]
}
fn default_train_blocks() -> Vec<usize> {
    vec![1]
}
fn default_eval_blocks() -> Vec<usize> {
    vec![1, 2, 3]
}
fn default_features() -> String {
    "features/views.safetensors".into()
}
fn default_inpaint() -> String {
    "features/inpaint.safetensors".into()
}
fn yes() -> bool {
    true
}
fn default_instr_len() -> usize {
    200
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// `tiny` or `base` (official sizes).
    #[serde(default = "default_preset")]
    pub preset: String,
    /// Official checkpoint to start from (pretrained `model.pt` or safetensors); "" = none.
    #[serde(default)]
    pub checkpoint: String,
    /// Require `checkpoint` (real-data configs: the paper fine-tunes the pretrained DUET).
    #[serde(default)]
    pub require_checkpoint: bool,
    #[serde(default)]
    pub hidden_size: Option<usize>,
    #[serde(default)]
    pub num_attention_heads: Option<usize>,
    #[serde(default)]
    pub intermediate_size: Option<usize>,
    #[serde(default)]
    pub num_l_layers: Option<usize>,
    #[serde(default)]
    pub num_pano_layers: Option<usize>,
    #[serde(default)]
    pub num_x_layers: Option<usize>,
    #[serde(default)]
    pub feat_dropout: Option<f64>,
    /// Overrides both hidden and attention dropout.
    #[serde(default)]
    pub dropout: Option<f64>,
}

fn default_preset() -> String {
    "base".into()
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            preset: default_preset(),
            checkpoint: String::new(),
            require_checkpoint: false,
            hidden_size: None,
            num_attention_heads: None,
            intermediate_size: None,
            num_l_layers: None,
            num_pano_layers: None,
            num_x_layers: None,
            feat_dropout: None,
            dropout: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSection {
    #[serde(default = "default_action_len")]
    pub max_action_len: usize,
    #[serde(default)]
    pub graph: GraphMode,
    #[serde(default = "default_theta")]
    pub theta: f64,
    #[serde(default)]
    pub expert_goal: ExpertGoal,
    /// Emit seen nodes from the env also with `graph = "vanilla"` (they are then ignored).
    #[serde(default)]
    pub seen_nodes: Option<bool>,
}

fn default_action_len() -> usize {
    15
}
fn default_theta() -> f64 {
    5.0
}

impl Default for AgentSection {
    fn default() -> Self {
        Self {
            max_action_len: default_action_len(),
            graph: GraphMode::Vanilla,
            theta: default_theta(),
            expert_goal: ExpertGoal::PathEnd,
            seen_nodes: None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSection {
    #[serde(default = "default_iters")]
    pub iterations: u64,
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Evaluate and checkpoint every this many iterations (`log_every`).
    #[serde(default = "default_interval")]
    pub eval_interval: u64,
    /// Teacher-forcing weight (`ml_weight`); the sampled rollout has weight 1.
    #[serde(default = "default_ml_weight")]
    pub ml_weight: f64,
    /// `dagger` (teacher + sample rollouts) or `imitation` (teacher only, weight 1).
    #[serde(default = "default_alg")]
    pub algorithm: String,
    #[serde(default)]
    pub eval_first: bool,
    /// Write a metrics line every this many iterations.
    #[serde(default = "default_log_every")]
    pub log_every: u64,
}

fn default_iters() -> u64 {
    200_000
}
fn default_batch() -> usize {
    8
}
fn default_interval() -> u64 {
    1000
}
fn default_ml_weight() -> f64 {
    0.2
}
fn default_alg() -> String {
    "dagger".into()
}
fn default_log_every() -> u64 {
    10
}

impl Default for TrainSection {
    fn default() -> Self {
        Self {
            iterations: default_iters(),
            batch_size: default_batch(),
            eval_interval: default_interval(),
            ml_weight: default_ml_weight(),
            algorithm: default_alg(),
            eval_first: false,
            log_every: default_log_every(),
        }
    }
}

/// AdamW as DUET builds it (`torch.optim.AdamW(params, lr)`: wd 0.01, betas, eps 1e-8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OptimConfig {
    #[serde(default = "default_lr")]
    pub lr: f64,
    #[serde(default = "default_wd")]
    pub weight_decay: f64,
    #[serde(default = "default_b1")]
    pub beta1: f64,
    #[serde(default = "default_b2")]
    pub beta2: f64,
    #[serde(default = "default_eps")]
    pub eps: f64,
    /// Global grad-norm clip (`clip_grad_norm_(…, 40.)`).
    #[serde(default = "default_clip")]
    pub clip_norm: f64,
}

fn default_lr() -> f64 {
    1e-5
}
fn default_wd() -> f64 {
    0.01
}
fn default_b1() -> f64 {
    0.9
}
fn default_b2() -> f64 {
    0.999
}
fn default_eps() -> f64 {
    1e-8
}
fn default_clip() -> f64 {
    40.0
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            lr: default_lr(),
            weight_decay: default_wd(),
            beta1: default_b1(),
            beta2: default_b2(),
            eps: default_eps(),
            clip_norm: default_clip(),
        }
    }
}

/// A parsed device name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceSpec {
    Flex,
    TchCpu,
    TchCuda(usize),
}

impl DeviceSpec {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "cpu" | "flex" => Ok(Self::Flex),
            "tch-cpu" => Ok(Self::TchCpu),
            _ => match s.strip_prefix("tch-cuda:").map(str::parse::<usize>) {
                Some(Ok(n)) => Ok(Self::TchCuda(n)),
                _ => Err(format!(
                    "unknown device {s:?}; expected cpu, tch-cpu or tch-cuda:N"
                )),
            },
        }
    }

    /// The burn device (without autodiff).
    #[allow(deprecated)]
    pub fn device(self) -> Result<burn::tensor::Device, String> {
        match self {
            Self::Flex => Ok(burn::tensor::Device::flex()),
            #[cfg(feature = "tch")]
            Self::TchCpu => Ok(burn::tensor::Device::libtorch()),
            #[cfg(feature = "tch")]
            Self::TchCuda(n) => Ok(burn::tensor::Device::libtorch_cuda(n)),
            #[cfg(not(feature = "tch"))]
            _ => Err("libtorch devices need the `tch` feature (cargo … --features tch)".into()),
        }
    }
}

impl Config {
    /// Reads and validates a TOML file.
    pub fn load(file: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(file).map_err(|source| ConfigError::Read {
            file: file.into(),
            source,
        })?;
        Self::from_toml(&text, file)
    }

    /// Parses and validates TOML text; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let c: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        c.validate(file)?;
        Ok(c)
    }

    /// Semantic checks (ranges and names); the data itself is checked when loaded.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, problem: String| {
            Err(ConfigError::Invalid {
                file: file.into(),
                key: key.into(),
                problem,
            })
        };
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return bad(
                "name",
                format!("{:?} must be a non-empty file name", self.name),
            );
        }
        if let Err(e) = DeviceSpec::parse(&self.device) {
            return bad("device", e);
        }
        if !matches!(self.model.preset.as_str(), "tiny" | "base") {
            return bad(
                "model.preset",
                format!("{:?}: expected \"tiny\" or \"base\"", self.model.preset),
            );
        }
        if self.model.require_checkpoint && self.model.checkpoint.is_empty() {
            return bad(
                "model.checkpoint",
                "required (model.require_checkpoint = true) but empty".into(),
            );
        }
        for (k, v) in [
            ("model.feat_dropout", self.model.feat_dropout),
            ("model.dropout", self.model.dropout),
        ] {
            if let Some(p) = v
                && !(0.0..1.0).contains(&p)
            {
                return bad(k, format!("{p} not in [0, 1)"));
            }
        }
        if self.agent.max_action_len == 0 {
            return bad("agent.max_action_len", "must be ≥ 1".into());
        }
        if self.agent.theta.is_nan() || self.agent.theta < 0.0 {
            return bad("agent.theta", format!("{} must be ≥ 0", self.agent.theta));
        }
        if self.train.batch_size == 0 {
            return bad("train.batch_size", "must be ≥ 1".into());
        }
        if self.train.eval_interval == 0 {
            return bad("train.eval_interval", "must be ≥ 1".into());
        }
        if self.train.log_every == 0 {
            return bad("train.log_every", "must be ≥ 1".into());
        }
        if !matches!(self.train.algorithm.as_str(), "dagger" | "imitation") {
            return bad(
                "train.algorithm",
                format!(
                    "{:?}: expected \"dagger\" or \"imitation\"",
                    self.train.algorithm
                ),
            );
        }
        if self.train.ml_weight.is_nan() || self.train.ml_weight < 0.0 {
            return bad("train.ml_weight", "must be ≥ 0".into());
        }
        if self.optim.lr.is_nan() || self.optim.lr <= 0.0 {
            return bad("optim.lr", format!("{} must be > 0", self.optim.lr));
        }
        if self.optim.weight_decay.is_nan() || self.optim.weight_decay < 0.0 {
            return bad("optim.weight_decay", "must be ≥ 0".into());
        }
        for (k, v) in [
            ("optim.beta1", self.optim.beta1),
            ("optim.beta2", self.optim.beta2),
        ] {
            if !(0.0..1.0).contains(&v) {
                return bad(k, format!("{v} not in [0, 1)"));
            }
        }
        if self.optim.clip_norm.is_nan() || self.optim.clip_norm <= 0.0 {
            return bad("optim.clip_norm", "must be > 0".into());
        }
        if self.data.max_instr_len < 2 {
            return bad("data.max_instr_len", "must be ≥ 2".into());
        }
        if self
            .data
            .eval_blocks
            .iter()
            .chain(&self.data.train_blocks)
            .any(|&x| x == 0)
        {
            return bad("data.train_blocks", "block counts start at 1".into());
        }
        match self.sampling {
            Strategy::TaskWise { alpha } if !(0.0..=1.0).contains(&alpha) => {
                return bad("sampling.alpha", format!("{alpha} not in [0, 1]"));
            }
            Strategy::Curriculum { alpha_max, c, .. } => {
                if !(0.0..=1.0).contains(&alpha_max) {
                    return bad("sampling.alpha_max", format!("{alpha_max} not in [0, 1]"));
                }
                if c.is_nan() || c <= 0.0 {
                    return bad("sampling.c", format!("{c} must be > 0"));
                }
            }
            _ => {}
        }
        if self.sampling != Strategy::None && self.data.train_blocks.is_empty() {
            return bad(
                "data.train_blocks",
                "empty, but the sampling strategy uses obstructed episodes".into(),
            );
        }
        Ok(())
    }

    /// The data root (`$VLN_DATA_DIR` expanded).
    pub fn data_root(&self) -> Result<PathBuf, String> {
        if self.data.root == "$VLN_DATA_DIR" {
            obvln_io::data_dir().ok_or_else(|| {
                format!(
                    "data.root is $VLN_DATA_DIR but {} is not set",
                    obvln_io::DATA_DIR_ENV
                )
            })
        } else {
            Ok(PathBuf::from(&self.data.root))
        }
    }

    /// `<runs_dir>/<name>`.
    pub fn run_dir(&self) -> PathBuf {
        self.runs_dir.join(&self.name)
    }
}

#[cfg(test)]
mod tests {

    /// This package's directory, read at run time (cargo sets it for tests): a test binary reused
    /// from a shared target dir built in another checkout must still read this checkout's fixtures.
    fn manifest_dir() -> std::path::PathBuf {
        std::env::var_os("CARGO_MANIFEST_DIR")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
    }
    use super::*;

    const MIN: &str = "name = \"t\"\n[data]\nroot = \"data/synthetic\"\n";

    fn parse(extra: &str) -> Result<Config, ConfigError> {
        Config::from_toml(&format!("{MIN}{extra}"), Path::new("x.toml"))
    }

    #[test]
    fn config_defaults_are_the_released_hyper_parameters() {
        let c = parse("").unwrap();
        assert_eq!(
            c.optim,
            OptimConfig {
                lr: 1e-5,
                weight_decay: 0.01,
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-8,
                clip_norm: 40.0
            }
        );
        assert_eq!(c.train.batch_size, 8);
        assert_eq!(c.train.ml_weight, 0.2);
        assert_eq!(c.sampling, Strategy::None);
    }

    #[test]
    fn config_errors_name_the_key() {
        let e = parse("[optim]\nlr = -1.0\n").unwrap_err().to_string();
        assert!(e.contains("optim.lr") && e.contains("x.toml"), "{e}");
        let e = parse("[train]\nbatch_sise = 3\n").unwrap_err().to_string();
        assert!(e.contains("batch_sise"), "{e}");
        let e = parse("[train]\nbatch_size = 0\n").unwrap_err().to_string();
        assert!(e.contains("train.batch_size"), "{e}");
        let e = Config::from_toml(&format!("device = \"gpu\"\n{MIN}"), Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("device") && e.contains("tch-cuda:N"), "{e}");
        let e = parse(
            "[sampling]\nkind = \"curriculum\"\nalpha_max = 2.0\nc = 10.0\nunit = \"resets\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sampling.alpha_max"), "{e}");
        let e = parse("[sampling]\nkind = \"sometimes\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sometimes"), "{e}");
        let e = parse("[model]\npreset = \"huge\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.preset"), "{e}");
        let e = parse("[model]\nrequire_checkpoint = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("model.checkpoint"), "{e}");
        let e = Config::from_toml("[data]\nroot = \"x\"\n", Path::new("y.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("name"), "{e}");
    }

    #[test]
    fn config_sampling_and_devices_parse() {
        let c = parse("[sampling]\nkind = \"curriculum\"\nalpha_max = 0.5\nc = 20000.0\nunit = \"iterations\"\n").unwrap();
        assert_eq!(c.sampling.alpha(0, 10000), 0.25);
        assert_eq!(DeviceSpec::parse("tch-cuda:1"), Ok(DeviceSpec::TchCuda(1)));
        assert_eq!(DeviceSpec::parse("cpu"), Ok(DeviceSpec::Flex));
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = manifest_dir().join("../../configs");
        for f in [
            "demo.toml",
            "duet_basic.toml",
            "duet_oe.toml",
            "duet_obvln.toml",
        ] {
            let p = dir.join(f);
            if p.exists() {
                Config::load(&p).unwrap_or_else(|e| panic!("{e}"));
            }
        }
    }
}
