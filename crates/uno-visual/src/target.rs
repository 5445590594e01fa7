//! Step 01: the view of vpA's panorama that looks towards vpB and the target pixel in it, from
//! connectivity alone
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/R2R-UNO/step01_find_view.py>,
//! `calculate_views` + `calculate_cor`). The view sweep is the environment's port of MatterSim's
//! `populateNavigable` ([`obvln_env::sweep_candidates`]): each neighbour keeps the first view
//! with the strictly smallest `√(rel_heading² + rel_elevation²)`.

use obvln_env::{ScanLayout, sweep_candidates};
use serde::{Deserialize, Serialize};

use crate::{HEIGHT, WIDTH};

/// `HEIGHT / (2 · tan(30°))`, in float64 as numpy computes it.
pub fn focal_length() -> f64 {
    HEIGHT as f64 / (2.0 * 30f64.to_radians().tan())
}

/// `calculate_cor`: `u = int(tan(rel_heading)·f + 320)`, `v = int(tan(rel_elevation)·f + 240)`,
/// Python's `int` truncating toward zero. (The reference adds the elevation term: a target above
/// the optical axis gets v > 240, mirrored about the centre row — kept, it shapes the masks.)
pub fn target_pixel(rel_heading: f64, rel_elevation: f64) -> [i64; 2] {
    let f = focal_length();
    let u = rel_heading.tan() * f + WIDTH as f64 / 2.0;
    let v = rel_elevation.tan() * f + HEIGHT as f64 / 2.0;
    [u.trunc() as i64, v.trunc() as i64]
}

/// One record of `edge_info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TargetView {
    #[serde(rename = "viewpointId")]
    pub viewpoint_id: String,
    /// The view of vpA's panorama that looks towards vpB (0..35).
    #[serde(rename = "pointId")]
    pub point_id: usize,
    /// `√(rel_heading² + rel_elevation²)` in that view, radians.
    pub distance: f64,
    /// Index of vpB in that view's `navigableLocations[1:]`.
    pub idx: usize,
    /// Target pixel `(u, v)`.
    pub pos: [i64; 2],
}

/// The target view of the edge `at → to` (viewpoint indices of `layout`), or `None` when `to` is
/// not a navigable neighbour of `at`.
pub fn target_view(layout: &ScanLayout, at: usize, to: usize) -> Option<TargetView> {
    let c = sweep_candidates(layout, at)
        .into_iter()
        .find(|c| c.viewpoint == to)?;
    Some(TargetView {
        viewpoint_id: layout.ids[to].clone(),
        point_id: c.point_id,
        distance: c.angle_distance,
        idx: c.idx - 1,
        pos: target_pixel(c.rel_heading, c.rel_elevation),
    })
}
