//! Shared helpers: a hand-made scan and in-memory feature stores.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use obvln_data::features::{FeatureError, FeatureStore, InpaintStore, NUM_VIEWS, ViewFeatures};

pub const DEG: f64 = std::f64::consts::PI / 180.0;

/// The angle feature `[sin h, cos h, sin e, cos e]`, computed here from the angles.
pub fn af(h: f64, e: f64) -> [f32; 4] {
    [
        h.sin() as f32,
        h.cos() as f32,
        e.sin() as f32,
        e.cos() as f32,
    ]
}

pub fn close4(a: [f32; 4], b: [f32; 4]) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 2e-6)
}

/// Feature of view `ix` at a panorama tagged `tag`: `[tag, ix]` (dim 2).
pub fn tagged(tag: f32) -> ViewFeatures {
    (0..NUM_VIEWS)
        .flat_map(|ix| [tag, ix as f32])
        .collect::<Vec<f32>>()
        .into()
}

#[derive(Default)]
pub struct MemStore {
    pub map: HashMap<String, ViewFeatures>,
}

impl FeatureStore for MemStore {
    fn dim(&self) -> usize {
        2
    }
    fn views(&self, scan: &str, viewpoint: &str) -> Result<ViewFeatures, FeatureError> {
        let key = obvln_data::features::view_key(scan, viewpoint);
        self.map.get(&key).cloned().ok_or(FeatureError::MissingKey {
            file: "mem".into(),
            key,
        })
    }
}

#[derive(Default)]
pub struct MemInpaint {
    pub map: HashMap<String, ViewFeatures>,
}

impl InpaintStore for MemInpaint {
    fn dim(&self) -> usize {
        2
    }
    fn inpainted(
        &self,
        scan: &str,
        path_id: &str,
        here: &str,
        other: &str,
    ) -> Result<Option<ViewFeatures>, FeatureError> {
        Ok(self
            .map
            .get(&obvln_data::features::inpaint_key(
                scan, path_id, here, other,
            ))
            .cloned())
    }
}

/// Toy scan "toy":
/// ```text
///   index id   position            edges
///   0     A    (0, 0, 0)           B C D E G (X excluded)
///   1     B    (0, 2, 0)           A F
///   2     C    (2, 0, 0)           A F
///   3     D    (0, -2, -1.5)       A        (heading 180°, elevation −36.87°)
///   4     E    (1, √3, 0)          A        (heading 30°)
///   5     F    (2, 2, 0)           B C
///   6     G    3·(sin95°, cos95°, 0)  A   (heading 95°)
///   7     X    (-1, 0, 0)          A, excluded
/// ```
pub const IDS: [&str; 8] = ["A", "B", "C", "D", "E", "F", "G", "X"];

pub fn positions() -> [[f64; 3]; 8] {
    let g = 95f64.to_radians();
    [
        [0.0, 0.0, 0.0],
        [0.0, 2.0, 0.0],
        [2.0, 0.0, 0.0],
        [0.0, -2.0, -1.5],
        [1.0, 3f64.sqrt(), 0.0],
        [2.0, 2.0, 0.0],
        [3.0 * g.sin(), 3.0 * g.cos(), 0.0],
        [-1.0, 0.0, 0.0],
    ]
}

pub fn write_toy(dir: &Path) {
    let edges = [
        (0, 1),
        (0, 2),
        (0, 3),
        (0, 4),
        (0, 6),
        (1, 5),
        (2, 5),
        (0, 7),
    ];
    let n = IDS.len();
    let pos = positions();
    let items: Vec<serde_json::Value> = (0..n)
        .map(|i| {
            let p = pos[i];
            let pose = vec![
                1.0, 0.0, 0.0, p[0], 0.0, 1.0, 0.0, p[1], 0.0, 0.0, 1.0, p[2], 0.0, 0.0, 0.0, 1.0,
            ];
            let un: Vec<bool> = (0..n)
                .map(|j| {
                    edges
                        .iter()
                        .any(|&(a, b)| (a, b) == (i, j) || (b, a) == (i, j))
                })
                .collect();
            serde_json::json!({
                "image_id": IDS[i], "pose": pose, "included": i != 7, "visible": un.clone(),
                "unobstructed": un, "height": 1.5,
            })
        })
        .collect();
    std::fs::write(
        dir.join("toy_connectivity.json"),
        serde_json::to_string(&items).unwrap(),
    )
    .unwrap();
}

pub fn toy_world() -> (tempfile::TempDir, Arc<obvln_env::World>) {
    let dir = tempfile::tempdir().unwrap();
    write_toy(dir.path());
    let world = obvln_env::World::load_scans(dir.path(), &["toy"]).unwrap();
    (dir, Arc::new(world))
}

/// Normal features tagged by node index (A = 0, B = 1, ...).
pub fn toy_features() -> Arc<MemStore> {
    let mut s = MemStore::default();
    for (i, id) in IDS.iter().enumerate() {
        s.map.insert(format!("toy_{id}"), tagged(i as f32));
    }
    Arc::new(s)
}

pub fn episode(
    start: &str,
    heading: f64,
    endpoint: &str,
    blocked: &[[&str; 2]],
) -> obvln_env::Episode {
    obvln_env::Episode {
        instr_id: "7_0".into(),
        scan: "toy".into(),
        path_id: "7".into(),
        heading,
        instr_encoding: vec![101, 102],
        path: vec![start.into(), endpoint.into()],
        gt_path: vec![start.into(), endpoint.into()],
        r2r_path: vec![start.into(), endpoint.into()],
        endpoint: endpoint.into(),
        blocked: blocked
            .iter()
            .map(|[a, b]| [a.to_string(), b.to_string()])
            .collect(),
    }
}
