//! DUET's `scanvp_candview_relangles.json` (read by `ReverieTextPathData` in
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/pretrain_src/data/dataset.py>):
//! `"<scan>_<vp>"` → `{next_vp: [viewidx, rel_angle_dist, rel_heading, rel_elevation]}`, next
//! viewpoints in candidate order, one key per included viewpoint (isolated ones map to `{}`).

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

/// Counts of a written file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RelanglesStats {
    pub scans: usize,
    /// Keys written (one per included viewpoint).
    pub keys: usize,
    /// Candidate entries in all.
    pub candidates: usize,
}

/// Builds the whole `scanvp_candview_relangles.json` object for `world` (scans in name order,
/// viewpoints in connectivity order), calling `tick` once per scan.
pub fn relangles_json(world: &crate::World, tick: impl Fn() + Sync) -> (Value, RelanglesStats) {
    use rayon::prelude::*;
    let per_scan: Vec<Vec<(String, Value)>> = world
        .scenes()
        .par_iter()
        .map(|(scan, scene)| {
            let v = scan_relangles(scan, scene);
            tick();
            v
        })
        .collect();
    let mut stats = RelanglesStats {
        scans: per_scan.len(),
        ..Default::default()
    };
    let mut root = Map::new();
    for (k, v) in per_scan.into_iter().flatten() {
        stats.keys += 1;
        stats.candidates += v.as_object().map_or(0, Map::len);
        root.insert(k, v);
    }
    (Value::Object(root), stats)
}

/// Writes `scanvp_candview_relangles.json` for every scan of `connectivity_dir` to `out`
/// atomically (compact JSON, as `json.dump`).
pub fn write_relangles(
    connectivity_dir: &std::path::Path,
    out: &std::path::Path,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<RelanglesStats, crate::EnvError> {
    let world = crate::World::load(connectivity_dir)?;
    if let Some(pb) = progress {
        pb.set_length(world.scenes().len() as u64);
    }
    let (json, stats) = relangles_json(&world, || {
        if let Some(pb) = progress {
            pb.inc(1);
        }
    });
    obvln_io::atomic_write_json(out, &json, None)?;
    Ok(stats)
}
