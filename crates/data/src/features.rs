//! View-feature stores: "the 36 view features of (scan, viewpoint)" and "the inpainted 36 views of
//! (scan, path_id, viewpoint, other end of the blocked edge)".
//!
//! Views are in MatterSim discrete order (ix = heading_step + 12 * elevation_row), each `dim()`
//! floats, row-major: `views[ix * dim .. (ix + 1) * dim]`.
//!
//! Implementations: [`SafetensorsFeatureStore`] (native, memory-mapped; written by
//! [`FeatureWriter`] / [`write_features_with`]), [`MemoryFeatureStore`] (tests), and with feature
//! `hdf5` the converter `hdf5_import::import_hdf5` from the official HDF5 releases.

use std::sync::Arc;

/// Number of discrete views per panorama.
pub const NUM_VIEWS: usize = 36;

/// The 36 × dim view features of one panorama (shared, cheap to clone).
pub type ViewFeatures = Arc<[f32]>;

#[derive(Debug, thiserror::Error)]
pub enum FeatureError {
    #[error("{file}: no features for key {key:?}")]
    MissingKey { file: String, key: String },
    #[error("{file}: key {key:?} has shape {found:?}, expected {expected:?}")]
    BadShape {
        file: String,
        key: String,
        found: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error(
        "{file}: key {key:?}: view {view}, column {column} is {value} (features must be finite)"
    )]
    NonFinite {
        file: String,
        key: String,
        view: usize,
        column: usize,
        value: f32,
    },
    #[error("{file}: {problem}")]
    Invalid { file: String, problem: String },
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
}

/// Key of a panorama in the official feature files: `"{scan}_{viewpoint}"`.
pub fn view_key(scan: &str, viewpoint: &str) -> String {
    format!("{scan}_{viewpoint}")
}

/// Key of an inpainted panorama in `inpaint_features.hdf5`: `"{scan}_{path_id}_{here}_{other}"`.
pub fn inpaint_key(scan: &str, path_id: &str, here: &str, other: &str) -> String {
    format!("{scan}_{path_id}_{here}_{other}")
}

/// Source of normal (unobstructed) panorama features.
pub trait FeatureStore: Send + Sync {
    /// Feature dimension per view (768 for the official ViT-B/16 features).
    fn dim(&self) -> usize;
    /// The 36 views of `(scan, viewpoint)`; an error naming the store and key when absent.
    fn views(&self, scan: &str, viewpoint: &str) -> Result<ViewFeatures, FeatureError>;
}

/// Source of inpainted (obstructed) panorama features.
pub trait InpaintStore: Send + Sync {
    fn dim(&self) -> usize;
    /// The 36 views at `here` with the obstruction towards `other` inpainted, or `None` when the
    /// store has no such key (the environment then falls back to the normal features).
    fn inpainted(
        &self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
    ) -> Result<Option<ViewFeatures>, FeatureError>;
}

impl<T: FeatureStore + ?Sized> FeatureStore for Arc<T> {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn views(&self, scan: &str, viewpoint: &str) -> Result<ViewFeatures, FeatureError> {
        (**self).views(scan, viewpoint)
    }
}

impl<T: InpaintStore + ?Sized> InpaintStore for Arc<T> {
    fn dim(&self) -> usize {
        (**self).dim()
    }
    fn inpainted(
        &self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
    ) -> Result<Option<ViewFeatures>, FeatureError> {
        (**self).inpainted(scan, path_id, here, other)
    }
}

#[cfg(feature = "hdf5")]
pub mod hdf5_import;
mod memory;
mod safetensors_store;

pub use memory::MemoryFeatureStore;
pub use safetensors_store::{
    FORMAT, FeatureKind, FeatureWriter, SafetensorsFeatureStore, write_features,
    write_features_with,
};

#[cfg(test)]
mod tests;
