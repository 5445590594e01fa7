//! The errors of the train library. Each names what it is about: the file and key, the data
//! file, the checkpoint, the iteration.

use std::path::PathBuf;

use crate::config::ConfigError;

/// Everything the train library can fail with.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration (names the file and key).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A data input is missing or unusable.
    #[error("{file}: {problem}")]
    Data { file: PathBuf, problem: String },
    /// Reading the R2R / R2R-UNO annotations (names the file).
    #[error(transparent)]
    Annotations(#[from] obvln_data::annotations::AnnotationError),
    /// Loading the tokenizer (names the file).
    #[error(transparent)]
    Tokenizer(#[from] obvln_data::tokenizer::TokenizerError),
    /// Opening a feature store (names the file).
    #[error(transparent)]
    Features(#[from] obvln_data::features::FeatureError),
    /// The navigation environment (scans, viewpoints, episodes).
    #[error(transparent)]
    Env(#[from] obvln_env::EnvError),
    /// The metrics of an episode (`what`: "episode <instr_id>") or a set.
    #[error("{what}: {source}")]
    Metrics {
        what: String,
        #[source]
        source: obvln_metrics::MetricsError,
    },
    /// The official checkpoint of `model.checkpoint` could not be loaded.
    #[error("model.checkpoint {path}: {source}")]
    Pretrained {
        path: PathBuf,
        #[source]
        source: obvln_duet::DuetError,
    },
    /// Writing or reading a checkpoint (directory or weights file).
    #[error("checkpoint {path}: {source}")]
    Checkpoint {
        path: PathBuf,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file of the run directory.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The model (sizes, forward pass, weights).
    #[error(transparent)]
    Model(#[from] obvln_duet::DuetError),
    #[error(transparent)]
    Hamt(#[from] obvln_hamt::HamtError),
    /// SIGINT/SIGTERM: the iteration finished and a resumable checkpoint was written.
    #[error(
        "interrupted after iteration {step}; checkpoint written to {latest}; continue with the same command and --resume"
    )]
    Interrupted { step: u64, latest: PathBuf },
    /// Another process holds the run directory.
    #[error(
        "{dir}: run directory in use by process {holder} (one writer per run; stop it or pick another name)"
    )]
    Locked { dir: PathBuf, holder: String },
    /// A rollout.
    #[error(transparent)]
    Agent(#[from] obvln_agent::AgentError),
    /// The configured device is not available.
    #[error("device {device:?}: {problem}")]
    Device { device: String, problem: String },
    /// Neither rollout of an iteration produced a loss.
    #[error("iteration {iteration}: no loss (every label ignored?)")]
    NoLoss { iteration: u64 },
    /// The NaN guard: a non-finite loss or gradient norm stopped training before the weights
    /// changed.
    #[error(
        "non-finite {what} ({value}) at iteration {iteration}; training stopped, the last good checkpoint is kept"
    )]
    NonFinite {
        what: &'static str,
        value: f64,
        iteration: u64,
    },
}

impl From<obvln_io::IoError> for TrainError {
    fn from(e: obvln_io::IoError) -> Self {
        match e {
            obvln_io::IoError::Io { path, source } => TrainError::Io { path, source },
            obvln_io::IoError::Json { path, source } => TrainError::Data {
                file: path,
                problem: format!("invalid JSON: {source}"),
            },
        }
    }
}

impl TrainError {
    /// A checkpoint error from anything printable.
    pub fn checkpoint(
        path: impl Into<PathBuf>,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        TrainError::Checkpoint {
            path: path.into(),
            source: source.into(),
        }
    }
}

/// `Result` with [`TrainError`].
pub type Result<T, E = TrainError> = std::result::Result<T, E>;
