//! DUET (`GlocalTextPathNavCMT` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>) in burn.
//!
//! The BERT blocks (`BertEmbeddings`, `BertLayer`, `BertXAttention`, …), init, the generic
//! checkpoint key rules, devices and the parity harness are in [`obvln_vlnbert`]; this crate holds
//! the DUET-specific modules. Module paths mirror the official state dict (see [`weights`]); the
//! three forward modes are [`GlocalTextPathNavCMT::language`], [`GlocalTextPathNavCMT::panorama`]
//! and [`GlocalTextPathNavCMT::navigation`].

pub mod config;
pub mod global_encoder;
pub mod heads;
pub mod image_embeddings;
pub mod local_encoder;
pub mod lxrt;
pub mod model;
pub mod pano_encoder;
pub mod parity;
pub mod weights;

pub use config::DuetConfig;
pub use model::{
    FusePlan, GlocalTextPathNavCMT, LanguageInput, NavigationInput, NavigationOutput,
    PanoramaInput, PanoramaOutput, TextContext,
};
pub use obvln_vlnbert::{KeyValue, LoadReport, VlnBertError};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum DuetError {
    /// Shared blocks, checkpoint I/O (file and key named), devices, parity harness.
    #[error(transparent)]
    VlnBert(#[from] VlnBertError),
    /// A configuration value (`key` as in the official config) that the model cannot use.
    #[error("config `{key}`: {problem}")]
    Config { key: String, problem: String },
    /// Inputs whose sizes do not fit together.
    #[error("shape of {what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
}
