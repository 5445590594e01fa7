//! A real viewpoint's observation checked field by field against values derived here directly
//! from the connectivity JSON poses (needs VLN_DATA_DIR).

mod common;

use std::f64::consts::{PI, TAU};
use std::sync::Arc;

use common::{MemStore, tagged};
use obvln_env::{EnvConfig, Episode, NavEnv, World};

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn real_viewpoint_observation_field_by_field() {
    let root = obvln_io::require_real_data("real_viewpoint_observation_field_by_field");
    let scan = "17DRP5sb8fy";
    let conn = root.join("connectivity");
    let raw: Vec<serde_json::Value> = serde_json::from_str(
        &std::fs::read_to_string(conn.join(format!("{scan}_connectivity.json"))).unwrap(),
    )
    .unwrap();
    let id = |i: usize| raw[i]["image_id"].as_str().unwrap().to_string();
    let pos = |i: usize| {
        let p = raw[i]["pose"].as_array().unwrap();
        [
            p[3].as_f64().unwrap() as f32,
            p[7].as_f64().unwrap() as f32,
            p[11].as_f64().unwrap() as f32,
        ]
    };
    let included = |i: usize| raw[i]["included"].as_bool().unwrap();
    let nbrs = |i: usize| -> Vec<usize> {
        let u = raw[i]["unobstructed"].as_array().unwrap();
        (0..raw.len())
            .filter(|&j| u[j].as_bool().unwrap() && included(j))
            .collect()
    };
    // the included viewpoint with the most neighbours
    let at = (0..raw.len())
        .filter(|&i| included(i))
        .max_by_key(|&i| (nbrs(i).len(), usize::MAX - i))
        .unwrap();
    assert!(nbrs(at).len() >= 5);

    let mut store = MemStore::default();
    for i in 0..raw.len() {
        store
            .map
            .insert(format!("{scan}_{}", id(i)), tagged(i as f32));
    }
    let world = Arc::new(World::load_scans(&conn, &[scan]).unwrap());
    let mut env = NavEnv::new(world, Arc::new(store), None, EnvConfig::default());
    let heading = 2.5; // 143.2° → lround(4.775) = 5 → view 17 (150°, 0)
    let ep = Episode {
        instr_id: "x_0".into(),
        scan: scan.into(),
        path_id: "x".into(),
        heading,
        path: vec![id(at)],
        endpoint: id(at),
        ..Episode::default()
    };
    let o = env.reset(vec![ep]).unwrap().remove(0);
    assert_eq!((o.viewpoint.clone(), o.view_index), (id(at), 17));
    // MatterSim: heading_step * (2π/12)
    assert_eq!((o.heading, o.elevation), (5.0 * (TAU / 12.0), 0.0));
    assert_eq!(o.position, pos(at));
    assert_eq!(o.view_feature(20), &[at as f32, 20.0]);
    assert!(o.distance_to_goal.abs() < 1e-12);

    // hand derivation: θ = atan2(dx, dy) mod 2π, φ = atan2(dz, |dxy|), pointId = round(θ/30°) mod 12
    // + 12·row(φ); first sighting = smallest k with |wrap(θ − 30k)| ≤ 40°, then distance to (30k, −30°)
    let d30 = PI / 6.0;
    let wrap = |x: f64| {
        let y = x.rem_euclid(TAU);
        if y > PI { y - TAU } else { y }
    };
    let here = pos(at);
    let mut expect: Vec<(usize, f64, usize, f64, f64)> = nbrs(at)
        .into_iter()
        .map(|j| {
            let p = pos(j);
            let (dx, dy, dz) = (
                (p[0] - here[0]) as f64,
                (p[1] - here[1]) as f64,
                (p[2] - here[2]) as f64,
            );
            let th = dx.atan2(dy).rem_euclid(TAU);
            let ph = dz.atan2(dx.hypot(dy));
            let k = (0..12)
                .find(|&k| wrap(th - k as f64 * d30).abs() <= 40f64.to_radians())
                .unwrap();
            let first = (wrap(th - k as f64 * d30).powi(2) + (ph + d30).powi(2)).sqrt();
            (k, first, j, th, ph)
        })
        .collect();
    expect.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    assert_eq!(o.candidates.len(), expect.len());
    let mut used = std::collections::BTreeSet::new();
    for (c, &(_, _, j, th, ph)) in o.candidates.iter().zip(&expect) {
        assert_eq!(c.viewpoint, id(j));
        assert_eq!(c.viewpoint_index, j);
        let row = if ph < -d30 / 2.0 {
            0
        } else if ph > d30 / 2.0 {
            2
        } else {
            1
        };
        let point = ((th / d30).round() as usize) % 12 + 12 * row;
        assert_eq!(c.point_id, point, "{}", id(j));
        used.insert(point);
        let (h, e) = (th - 5.0 * d30, ph); // relative to (150°, 0)
        assert!(
            wrap(c.heading - h).abs() < 1e-6,
            "{} {} {}",
            id(j),
            c.heading,
            h
        );
        assert!((c.elevation - e).abs() < 1e-6);
        let want = [
            h.sin() as f32,
            h.cos() as f32,
            e.sin() as f32,
            e.cos() as f32,
        ];
        assert!(
            c.angle.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6),
            "{:?} {want:?}",
            c.angle
        );
        assert_eq!(c.position, pos(j));
        let p = pos(j);
        let len = (((p[0] - here[0]) as f64).powi(2)
            + ((p[1] - here[1]) as f64).powi(2)
            + ((p[2] - here[2]) as f64).powi(2))
        .sqrt();
        assert!((c.distance - len).abs() < 1e-5);
    }
}
