//! The visual side of R2R-UNO, part 1: everything between the blocked edges and the inpainted
//! panoramas' features except the two generative models
//! (<https://github.com/honghd16/ObstructedVLN/tree/93a593c/R2R-UNO>, steps 01–06).
//!
//! In data-flow order: [`target`] (step 01: the view towards the blocked neighbour and the target
//! pixel), [`mask`] + [`fill`] (step 02: the trapezoid mask, rasterised as `cv2.fillPoly`, and the
//! neighbouring views), [`gmm`] (step 04: the per-category Gaussian-mixture filter on CLIP scores),
//! [`project`] (steps 02 / 06: the rotation homography between views of one panorama, the warp,
//! the eroded paste), [`select`] (the `Inpainter` / `Scorer` interfaces, weight-free implementations,
//! step 05's choice), [`resize`] (the ViT input: Pillow-exact bicubic resize, crop, normalise),
//! [`render`] (synthetic 360° scenes rendered to the 36 views), [`pipeline`] (all of it end to
//! end, resumable per entry).

pub mod fill;
pub mod gmm;
pub mod image;
pub mod io;
pub mod mask;
pub mod pipeline;
pub mod project;
pub mod render;
pub mod resize;
pub mod select;
pub mod target;

use std::path::PathBuf;

/// What the pipeline can fail with; each names the file (and entry or key) it is about.
#[derive(Debug, thiserror::Error)]
pub enum VisualError {
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
    #[error("{file}: {problem}")]
    Data { file: PathBuf, problem: String },
}

/// Width of a MatterSim view (pixels).
pub const WIDTH: usize = 640;
/// Height of a MatterSim view (pixels).
pub const HEIGHT: usize = 480;

/// Which behaviour of the released scripts to reproduce, as R2R-UNO's graph side has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fidelity {
    /// The scripts' data, the quirks that shape it included (step 06's `p + 24` neighbour, the
    /// mirrored target row, unseeded choices drawn from the config seed).
    #[default]
    Reference,
    /// Bugs corrected: step 02's neighbour rule in step 06, both edge directions, seeded choices.
    Fixed,
}
