//! DUET (`GlocalTextPathNavCMT` of cshizhe/VLN-DUET, map_nav_src/models/vilmodel.py) in burn.
//!
//! Module paths mirror the official state dict (see [`weights`]); the three forward modes are
//! [`GlocalTextPathNavCMT::language`], [`GlocalTextPathNavCMT::panorama`] and
//! [`GlocalTextPathNavCMT::navigation`].

pub mod bert_layer;
pub mod config;
pub mod embeddings;
pub mod global_encoder;
pub mod heads;
pub mod image_embeddings;
pub mod init;
pub mod local_encoder;
pub mod lxrt;
pub mod model;
pub mod pano_encoder;
pub mod parity;
pub mod weights;

use std::path::{Path, PathBuf};

pub use bert_layer::KeyValue;
pub use config::DuetConfig;
pub use model::{
    FusePlan, GlocalTextPathNavCMT, LanguageInput, NavigationInput, NavigationOutput,
    PanoramaInput, PanoramaOutput, TextContext,
};
pub use weights::LoadReport;

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
pub enum DuetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("config: {0}")]
    Config(String),
    #[error("shape: {0}")]
    Shape(String),
    #[error("weights: {0}")]
    Weights(String),
    #[error("{file}: tensor `{key}`: {problem}")]
    Tensor {
        file: PathBuf,
        key: String,
        problem: String,
    },
}

impl DuetError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Devices the tests and tools run on: flex, plus libtorch CPU with feature `tch`.
#[allow(deprecated)] // burn-tch is marked deprecated upstream but works in 0.22.1
pub fn test_devices() -> Vec<(&'static str, burn::tensor::Device)> {
    #[allow(unused_mut)]
    let mut v = vec![("flex", burn::tensor::Device::flex())];
    #[cfg(feature = "tch")]
    v.push(("tch-cpu", burn::tensor::Device::libtorch()));
    v
}

/// Device by name: `flex` (default CPU), `tch-cpu`, `tch-cuda` / `tch-cuda:N` (feature `tch`).
#[allow(deprecated)]
pub fn device_by_name(name: &str) -> Result<burn::tensor::Device, DuetError> {
    match name {
        "flex" | "cpu" => Ok(burn::tensor::Device::flex()),
        #[cfg(feature = "tch")]
        "tch-cpu" => Ok(burn::tensor::Device::libtorch()),
        #[cfg(feature = "tch")]
        n if n.starts_with("tch-cuda") => {
            let idx = n
                .strip_prefix("tch-cuda")
                .and_then(|s| s.strip_prefix(':'))
                .unwrap_or("0");
            let idx: usize = idx
                .parse()
                .map_err(|_| DuetError::Config(format!("bad CUDA index in device `{n}`")))?;
            Ok(burn::tensor::Device::libtorch_cuda(idx))
        }
        other => Err(DuetError::Config(format!(
            "unknown device `{other}` (flex{})",
            if cfg!(feature = "tch") {
                ", tch-cpu, tch-cuda[:N]"
            } else {
                "; build with --features tch for libtorch"
            }
        ))),
    }
}
