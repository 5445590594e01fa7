//! obvln-metrics against values computed by the official code (`_eval_item`, `cal_dtw`, `cal_cls`
//! of VLN-DUET / ObstructedVLN) on real Matterport3D graphs from obvln-graph, including the 8
//! val_unseen paths that are not shortest paths and obstructed (R2R-UNO) cases.
//! Fixture: crates/metrics/tests/fixtures/reference_metrics.json (see its README).

use obvln_graph::ScanGraph;
use obvln_metrics::{Aggregate, EpisodeMetrics, episode_metrics, episode_metrics_segments};
use serde::Deserialize;

/// This package's directory, read at run time (cargo sets it for tests): a test binary reused
/// from a shared target dir built in another checkout must still read this checkout's fixtures.
fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

#[derive(Deserialize)]
struct Case {
    desc: String,
    scan: String,
    path_id: u64,
    blocked: Vec<[String; 2]>,
    pred_steps: Vec<Vec<String>>,
    pred: Vec<String>,
    gt: Vec<String>,
    metrics: serde_json::Map<String, serde_json::Value>,
}

fn cases() -> Vec<Case> {
    let p = manifest_dir().join("../crates/metrics/tests/fixtures/reference_metrics.json");
    obvln_io::read_json(&p).unwrap()
}

fn field(m: &EpisodeMetrics, key: &str) -> f64 {
    match key {
        "trajectory_lengths" => m.trajectory_lengths,
        "nav_error" => m.nav_error,
        "oracle_error" => m.oracle_error,
        "success" => m.success,
        "oracle_success" => m.oracle_success,
        "spl" => m.spl,
        "DTW" => m.dtw,
        "nDTW" => m.ndtw,
        "SDTW" => m.sdtw,
        "CLS" => m.cls,
        "action_steps" => m.action_steps as f64,
        "trajectory_steps" => m.trajectory_steps as f64,
        other => panic!("unknown metric {other}"),
    }
}

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn metrics_match_reference_on_real_graphs() {
    let data = obvln_io::require_real_data("metrics_match_reference_on_real_graphs");
    let conn = data.join("connectivity");
    let cases = cases();
    assert_eq!(cases.len(), 18);
    let mut non_shortest = 0;
    let mut blocked_cases = 0;
    let mut all = Vec::new();
    let mut worst = 0.0f64;
    for c in &cases {
        let g = ScanGraph::load_scan(&conn, &c.scan).unwrap();
        let pairs: Vec<(&str, &str)> = c
            .blocked
            .iter()
            .map(|[a, b]| (a.as_str(), b.as_str()))
            .collect();
        let blocked = g.blocked_from_ids(&pairs).unwrap();
        let table = g.distances(&blocked);
        let d = |a: &usize, b: &usize| table.distance(*a, *b);
        let pred_steps: Vec<Vec<usize>> = c
            .pred_steps
            .iter()
            .map(|s| g.indices_of(s).unwrap())
            .collect();
        let gt = g.indices_of(&c.gt).unwrap();
        let m = episode_metrics_segments(&pred_steps, &gt, &d).unwrap();
        // The flat form gives the same scores (action_steps aside).
        let flat = episode_metrics(&g.indices_of(&c.pred).unwrap(), &gt, &d).unwrap();
        assert_eq!(flat.trajectory_lengths, m.trajectory_lengths, "{}", c.desc);
        for (key, v) in &c.metrics {
            let want = v.as_f64().unwrap();
            let got = field(&m, key);
            worst = worst.max((got - want).abs());
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                "{} ({} {}): {key} = {got}, reference {want}",
                c.desc,
                c.scan,
                c.path_id
            );
        }
        if c.desc.contains("non-shortest") {
            non_shortest += 1;
            // pred = gt, SPL 1 because L_R is the gt path's own length (> d(start, goal)).
            let direct = table.distance(gt[0], *gt.last().unwrap());
            assert!(
                m.gt_length > direct + 1e-6,
                "{}: {} vs {direct}",
                c.path_id,
                m.gt_length
            );
            assert_eq!(m.spl, 1.0);
        }
        if !c.blocked.is_empty() {
            blocked_cases += 1;
        }
        all.push(m);
    }
    eprintln!("largest |rust - reference| over all metrics of the 18 cases: {worst:e}");
    assert_eq!(non_shortest, 8);
    assert_eq!(blocked_cases, 4);
    let agg = Aggregate::from_episodes(&all).unwrap();
    assert_eq!(agg.episodes, 18);
    let mean = |k: &str| {
        cases
            .iter()
            .map(|c| c.metrics[k].as_f64().unwrap())
            .sum::<f64>()
            / 18.0
    };
    assert!((agg.spl - 100.0 * mean("spl")).abs() < 1e-9);
    assert!((agg.sr - 100.0 * mean("success")).abs() < 1e-9);
    assert!((agg.lengths - mean("trajectory_lengths")).abs() < 1e-9);
}
