//! Observations: plain data, model-agnostic, as `R2RNavBatch._get_obs` / `make_candidate` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/env.py> return them, plus the
//! seen nodes of ObVLN's `r2r/dyenv.py` and `r2r/augenv.py`
//! (<https://github.com/honghd16/ObstructedVLN/tree/93a593c/VLN-DUET/map_nav_src_obvln>).

use obvln_data::features::ViewFeatures;

use crate::angles::{
    angle_feature, duet_view_angles, hamt_view_angles, view_elevation, view_heading,
};

/// A navigable neighbour as the agent sees it from the current view.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateObs {
    /// Neighbour viewpoint id.
    pub viewpoint: String,
    /// Its index in the scan's connectivity array.
    pub viewpoint_index: usize,
    /// Best view `pointId` (0..35).
    pub point_id: usize,
    /// DUET heading / elevation relative to the agent's current view (`make_candidate`).
    pub heading: f64,
    pub elevation: f64,
    /// Absolute (`normalized_`) heading / elevation of the neighbour.
    pub normalized_heading: f64,
    pub normalized_elevation: f64,
    /// `angle_feature(heading, elevation)` (DUET: both relative).
    pub angle: [f32; 4],
    /// HAMT's variant: heading relative, elevation absolute.
    pub hamt_angle: [f32; 4],
    /// Float32 position of the neighbour (MatterSim `loc.x, loc.y, loc.z`).
    pub position: [f32; 3],
    /// MatterSim `rel_distance` (metres).
    pub distance: f64,
    /// Angular distance to the centre of view `point_id` (DUET candidate `distance`).
    pub angle_distance: f64,
    /// Index in view `point_id`'s navigable list (MatterSim `idx`).
    pub idx: usize,
}

/// A blocked neighbour, observed as a virtual ("seen") node (an `ob['seen_node']` entry of ObVLN's
/// `DynamicBatch.make_candidate` / `AugBatch.make_candidate`).
#[derive(Debug, Clone, PartialEq)]
pub struct SeenNode {
    /// `"seen_node_{current}_{idx}"`.
    pub id: String,
    /// The real (blocked) neighbour.
    pub real_viewpoint: String,
    pub real_index: usize,
    /// View with the smallest angular distance to the neighbour.
    pub point_id: usize,
    /// The VIEW CENTRE angles relative to the agent's current view.
    pub heading: f64,
    pub elevation: f64,
    /// The absolute view centre angles (`normalized_heading/elevation`).
    pub normalized_heading: f64,
    pub normalized_elevation: f64,
    /// `angle_feature(heading, elevation)`.
    pub angle: [f32; 4],
    /// Estimated position 3 m from the current node along the view centre (formula per
    /// [`crate::Fidelity`] and train/eval env).
    pub position: [f64; 3],
    /// The real neighbour's float32 position.
    pub real_position: [f32; 3],
    /// Index in view `point_id`'s navigable list.
    pub idx: usize,
}

/// What the agent observes at one step.
#[derive(Debug, Clone)]
pub struct Observation {
    pub scan: String,
    pub viewpoint: String,
    pub viewpoint_index: usize,
    /// Current discrete view (0..35).
    pub view_index: usize,
    /// Snapped state angles: `(vi % 12)·30°`, `(vi / 12 − 1)·30°`.
    pub heading: f64,
    pub elevation: f64,
    /// Float32 position of the current viewpoint.
    pub position: [f32; 3],
    /// 36 × `feature_dim` view features (the inpainted set where it applies).
    pub features: ViewFeatures,
    pub feature_dim: usize,
    /// Whether `features` is the inpainted panorama (false also when the inpainted key was missing).
    pub inpainted: bool,
    /// DUET view angle features relative to the current view.
    pub view_angles: [[f32; 4]; 36],
    /// Candidates in candidate (first-sighting) order; blocked neighbours removed.
    pub candidates: Vec<CandidateObs>,
    /// Blocked neighbours as virtual nodes (empty unless the env emits seen nodes).
    pub seen_nodes: Vec<SeenNode>,
    /// Shortest distance to the episode's R2R goal (`endpoint`) on the current graph
    /// (`f64::INFINITY` if unreachable).
    pub distance_to_goal: f64,
}

impl Observation {
    /// Feature of view `ix` (`feature_dim` floats).
    pub fn view_feature(&self, ix: usize) -> &[f32] {
        &self.features[ix * self.feature_dim..(ix + 1) * self.feature_dim]
    }

    /// HAMT's view angle features (heading relative, elevation absolute).
    pub fn hamt_view_angles(&self) -> [[f32; 4]; 36] {
        hamt_view_angles(self.view_index)
    }
}

/// DUET view angle features of a state (re-exported for agents that build their own tokens).
pub fn view_angle_table(view_index: usize) -> [[f32; 4]; 36] {
    duet_view_angles(view_index)
}

/// Angle feature of a view centre relative to `base` (seen-node angle).
pub fn view_centre_angle(ix: usize, base: usize) -> (f64, f64, [f32; 4]) {
    let h = view_heading(ix) - view_heading(base);
    let e = view_elevation(ix) - view_elevation(base);
    (h, e, angle_feature(h, e))
}
