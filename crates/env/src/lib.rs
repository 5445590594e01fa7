//! Simulator-free discrete VLN environment: candidates, observations, obstructed episodes.
//!
//! * [`candidates`]: MatterSim's discretised navigable locations and DUET's `make_candidate`
//!   from connectivity poses alone (a 36-view sweep port and the closed form), a per-scan cache.
//! * [`angles`]: view snapping and the DUET / HAMT angle features.
//! * [`obs`]: observations as plain data (view features, candidates, seen nodes).
//! * [`env`]: the batched environment with obstructed (R2R-UNO) episodes.
//! * [`episode`]: episodes from annotations (R2R and the R2R-UNO copies).
//! * [`relangles`]: DUET's `scanvp_candview_relangles.json`.

pub mod angles;
pub mod candidates;
pub mod env;
pub mod episode;
pub mod obs;
pub mod relangles;

pub use angles::{angle_feature, snap_view_index, start_view_index, view_elevation, view_heading};
pub use candidates::{
    Candidate, ScanCandidates, ScanLayout, closed_form_candidates, sweep_candidates,
};
pub use env::{
    EnvConfig, Episode, Fidelity, NavEnv, Scene, SeenFormula, World, seen_node_position,
};
pub use episode::{block_episode, loop_erase, r2r_episode};
pub use obs::{CandidateObs, Observation, SeenNode};

use obvln_data::features::FeatureError;
use obvln_graph::GraphError;

#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("unknown scan {0:?} (not loaded into the world)")]
    UnknownScan(String),
    #[error("scan {scan}: unknown viewpoint {viewpoint:?}")]
    UnknownViewpoint { scan: String, viewpoint: String },
    #[error("episode {0}: empty path")]
    EmptyPath(String),
    #[error("batch item {index} out of range (batch of {len})")]
    BadSlot { index: usize, len: usize },
    #[error("view index {0} out of range 0..36")]
    BadView(usize),
    #[error("scan {scan}: {to} is not a candidate of {from}")]
    NotACandidate {
        scan: String,
        from: String,
        to: String,
    },
    #[error(
        "scan {scan}, viewpoint {viewpoint}: feature store returned {len} floats, expected 36 × {dim}"
    )]
    FeatureShape {
        scan: String,
        viewpoint: String,
        len: usize,
        dim: usize,
    },
    #[error(transparent)]
    Features(#[from] FeatureError),
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error(transparent)]
    Io(#[from] obvln_io::IoError),
}
