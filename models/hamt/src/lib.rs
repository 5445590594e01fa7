//! HAMT (`NavCMT` of
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>, fine-tuning
//! variant with fixed ViT features and the panoramic history encoder) and its critic
//! (`Critic` of <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/model_HAMT.py>)
//! in burn.
//!
//! The BERT blocks, init, key rules, devices and the parity harness are in [`obvln_vlnbert`]; this
//! crate holds the HAMT-specific modules. Module paths mirror the official state dict (see
//! [`weights`]); the three forward modes are [`NavCMT::language`], [`NavCMT::history`] and
//! [`NavCMT::visual`].

pub mod config;
pub mod heads;
pub mod history_embeddings;
pub mod image_embeddings;
pub mod lxrt;
pub mod model;
pub mod parity;
pub mod weights;

pub use config::HamtConfig;
pub use heads::{Critic, NextActionPrediction};
pub use lxrt::{TextContext, TextProjections};
pub use model::{
    Decision, DecisionInput, HistoryInput, HistoryStep, LanguageInput, NavCMT, StepTokens,
    VisualInput, VisualOutput,
};
pub use obvln_vlnbert::{LoadReport, VlnBertError};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum HamtError {
    /// Shared blocks, checkpoint I/O (file and key named), devices, parity harness.
    #[error(transparent)]
    VlnBert(#[from] VlnBertError),
    /// A configuration value (`key` as in the official config) that the model cannot use.
    #[error("config `{key}`: {problem}")]
    Config { key: String, problem: String },
    /// Merging the NavCMT and critic exports into one file.
    #[error("export: {problem}")]
    Export { problem: String },
    /// Inputs whose sizes do not fit together.
    #[error("shape of {what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
}

// Errors cross threads and go into `anyhow`.
const _: fn() = || {
    fn send_sync<T: Send + Sync + 'static>() {}
    send_sync::<HamtError>();
};
