//! DUET's `scanvp_candview_relangles.json` (data.md §2): `"<scan>_<vp>"` →
//! `{next_vp: [viewidx, rel_angle_dist, rel_heading, rel_elevation]}`, next viewpoints in candidate
//! order, one key per included viewpoint (isolated ones map to `{}`).

use serde_json::{Map, Value};

use crate::env::Scene;

/// The entries of one scan, connectivity-array order.
pub fn scan_relangles(scan: &str, scene: &Scene) -> Vec<(String, Value)> {
    let l = &scene.layout;
    (0..l.len())
        .filter(|&i| l.included[i])
        .map(|i| {
            let mut m = Map::new();
            for c in scene.candidates.of(i) {
                m.insert(
                    l.ids[c.viewpoint].clone(),
                    Value::Array(vec![
                        Value::from(c.point_id as u64),
                        Value::from(c.angle_distance),
                        Value::from(c.rel_heading),
                        Value::from(c.rel_elevation),
                    ]),
                );
            }
            (format!("{scan}_{}", l.ids[i]), Value::Object(m))
        })
        .collect()
}
