//! Helpers of the training tests (included with `mod common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The burn device RNG is process-global: tests that train must not run concurrently.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A small synthetic world under `dir`.
pub fn world(dir: &Path) -> PathBuf {
    let root = dir.join("synthetic");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(3), &root).expect("synthetic world");
    root
}

/// The keys of a `metrics.jsonl` line that hold wall-clock measurements.
pub const TIMING_KEYS: [&str; 7] = [
    "seconds",
    "iter_seconds",
    "time",
    "host_fraction",
    "eval_seconds",
    "episodes_per_second",
    "rss_mib",
];

/// Every line of a run's `metrics.jsonl`.
pub fn metric_lines(run_dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run_dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .collect()
}

/// The lines of a run's `metrics.jsonl` that have `key` (`loss`: training, `eval`: evaluation),
/// without their timings.
pub fn lines_with(run_dir: &Path, key: &str) -> Vec<serde_json::Value> {
    metric_lines(run_dir)
        .into_iter()
        .filter(|v| v.get(key).is_some())
        .map(|mut v| {
            let o = v.as_object_mut().unwrap();
            for k in TIMING_KEYS {
                o.remove(k);
            }
            v
        })
        .collect()
}

/// The training lines of a run's `metrics.jsonl`, without their timings.
pub fn train_lines(run_dir: &Path) -> Vec<serde_json::Value> {
    lines_with(run_dir, "loss")
}

/// `--resume`.
pub fn resume() -> train::RunOptions {
    train::RunOptions {
        resume: true,
        ..Default::default()
    }
}

/// `--stop-after n`.
pub fn stop_after(n: u64) -> train::RunOptions {
    train::RunOptions {
        stop_after: Some(n),
        ..Default::default()
    }
}

/// The config of a small tiny-DUET run on the synthetic world under `root` (evaluation on
/// val_unseen Block-1 every 2 iterations).
pub fn tiny_duet_toml(root: &Path, runs: &Path, name: &str, iterations: u64) -> String {
    format!(
        r#"name = "{name}"
runs_dir = "{runs}"
seed = 5
[data]
root = "{root}"
train_blocks = [1]
eval_blocks = [1]
eval_splits = ["val_unseen"]
max_instr_len = 40
max_eval_episodes = 2
[model]
preset = "tiny"
[model.duet]
hidden_size = 32
intermediate_size = 64
[agent]
max_action_len = 4
[train]
iterations = {iterations}
batch_size = 2
eval_interval = 2
log_every = 1
[optim]
lr = 1e-3
"#,
        runs = runs.display(),
        root = root.display()
    )
}
