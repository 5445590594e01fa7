//! Predictions for submissions on a small synthetic world, with a ground-truth-free split made
//! from val_unseen the way R2R's test split looks (every path holds only its start).

mod common;

use common::*;

use std::collections::BTreeSet;
use std::path::Path;

use train::eval::{EvalSet, Prediction, TrajectoryStep};
use train::{Config, ResultKey};

/// Writes `R2R_test.json`: val_unseen with every path cut to its start, no `distance`, and path
/// ids moved out of the R2R-UNO files' range. Returns the instr_ids it holds, built by hand.
fn write_test_split(root: &Path) -> (BTreeSet<String>, Vec<serde_json::Value>) {
    let r2r = root.join("R2R");
    let src = ["R2R_val_unseen_enc.json", "R2R_val_unseen.json"]
        .iter()
        .map(|n| r2r.join(n))
        .find(|p| p.is_file())
        .expect("val_unseen split");
    let mut items: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(src).unwrap()).unwrap();
    let mut ids = BTreeSet::new();
    for it in &mut items {
        let o = it.as_object_mut().unwrap();
        let pid = o["path_id"].as_u64().unwrap() + 100_000;
        o.insert("path_id".into(), pid.into());
        let start = o["path"][0].clone();
        o.insert("path".into(), serde_json::json!([start]));
        o.remove("distance");
        for k in 0..o["instructions"].as_array().unwrap().len() {
            ids.insert(format!("{pid}_{k}"));
        }
    }
    std::fs::write(
        r2r.join("R2R_test.json"),
        serde_json::to_string(&items).unwrap(),
    )
    .unwrap();
    (ids, items)
}

fn config(root: &Path) -> Config {
    let text = format!(
        r#"name = "sub"
seed = 3
[data]
root = "{root}"
train_blocks = [1]
eval_blocks = [1]
eval_splits = ["val_unseen", "test"]
max_instr_len = 40
[model]
preset = "tiny"
[model.duet]
hidden_size = 32
intermediate_size = 64
[agent]
max_action_len = 6
[train]
batch_size = 3
"#,
        root = root.display()
    );
    Config::from_toml(&text, Path::new("test.toml")).expect("config")
}

const RAD30: f64 = std::f64::consts::PI / 6.0;

/// The smallest difference of two headings (radians).
fn heading_gap(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

#[test]
fn ground_truth_free_split_gets_predictions_and_no_metrics() {
    let _g = serial();
    let tmp = tempfile::tempdir().unwrap();
    let root = world(tmp.path());
    let (test_ids, test_items) = write_test_split(&root);
    let cfg = config(&root);
    let data = train::data::load(&cfg, false).unwrap();
    assert_eq!(
        data.without_ground_truth,
        BTreeSet::from(["test".to_string()])
    );
    assert_eq!(data.eval["test"][&EvalSet::R2r].len(), test_ids.len());

    let device = cfg.device.device().unwrap();
    let mcfg = train::model_config(&cfg, data.vocab_size, data.features.dim());
    let model = train::build_model(&cfg, &mcfg, &device, train::Weights::Config).unwrap();
    let ev = train::eval::evaluate_with_predictions(&model, &data, &cfg, &device, false).unwrap();

    // metrics only for the split with ground truth
    let scored: Vec<String> = ev.results.keys().map(|k| k.to_string()).collect();
    assert_eq!(scored, ["val_unseen/block1", "val_unseen/r2r"]);
    for (k, m) in &ev.results {
        assert_eq!(m.episodes, ev.predictions[k].len(), "{k}");
    }

    // the test split: one prediction per instruction, R2R ids, from the start
    let test = &ev.predictions[&ResultKey::new("test", EvalSet::R2r)];
    let got: BTreeSet<String> = test.iter().map(|p| p.instr_id.clone()).collect();
    assert_eq!(got.len(), test.len(), "an instr_id twice");
    assert_eq!(got, test_ids);
    let by_pid: std::collections::BTreeMap<u64, &serde_json::Value> = test_items
        .iter()
        .map(|it| (it["path_id"].as_u64().unwrap(), it))
        .collect();
    for p in test {
        let pid: u64 = p.instr_id.split('_').next().unwrap().parse().unwrap();
        let item = by_pid[&pid];
        let scan = item["scan"].as_str().unwrap();
        let start = &p.trajectory[0];
        assert_eq!(start.0, item["path"][0].as_str().unwrap());
        // the start faces the annotation heading snapped to the 30° grid, level
        let h = item["heading"].as_f64().unwrap();
        let snapped =
            ((h.rem_euclid(std::f64::consts::TAU) / RAD30).round() as i64 % 12) as f64 * RAD30;
        assert!(
            (start.1 - snapped).abs() < 1e-12,
            "{}: {} vs {snapped}",
            p.instr_id,
            start.1
        );
        assert_eq!(start.2, 0.0);
        // every later node: a neighbour of the previous one, faced within half a view (15°)
        // of the direction it lies in, at elevation −30°, 0 or 30°
        let scene = data.world.scene(scan).unwrap();
        for w in p.trajectory.windows(2) {
            let (a, b) = (&w[0].0, &w[1].0);
            let (ia, ib) = (scene.graph.index(a).unwrap(), scene.graph.index(b).unwrap());
            assert!(scene.graph.has_edge(ia, ib), "{}: {a} -> {b}", p.instr_id);
            let (pa, pb) = (scene.layout.positions[ia], scene.layout.positions[ib]);
            let dir = ((pb[0] - pa[0]) as f64).atan2((pb[1] - pa[1]) as f64);
            assert!(
                heading_gap(w[1].1, dir) <= RAD30 / 2.0 + 1e-5,
                "{}: heading {} towards {dir}",
                p.instr_id,
                w[1].1
            );
            assert!(
                [-RAD30, 0.0, RAD30]
                    .iter()
                    .any(|e| (w[1].2 - e).abs() < 1e-12),
                "{}: elevation {}",
                p.instr_id,
                w[1].2
            );
        }
    }

    // val_unseen: R2R ids without the copy suffix, R2R-UNO copies keep `_{x}_{j}`
    let r2r = &ev.predictions[&ResultKey::new("val_unseen", EvalSet::R2r)];
    let block = &ev.predictions[&ResultKey::new("val_unseen", EvalSet::Block(1))];
    assert!(!r2r.is_empty() && !block.is_empty());
    for p in r2r {
        let parts: Vec<&str> = p.instr_id.split('_').collect();
        assert_eq!(parts.len(), 2, "{}", p.instr_id);
    }
    for p in block {
        let parts: Vec<&str> = p.instr_id.split('_').collect();
        assert_eq!(parts.len(), 4, "{}", p.instr_id);
        assert_eq!(parts[2], "1", "{}", p.instr_id);
    }

    // the JSON of an entry is the leaderboard's
    let p = Prediction {
        instr_id: "7_0".into(),
        trajectory: vec![TrajectoryStep("a".into(), 0.5, 0.0)],
    };
    assert_eq!(
        serde_json::to_value(&p).unwrap(),
        serde_json::json!({"instr_id": "7_0", "trajectory": [["a", 0.5, 0.0]]})
    );
}
