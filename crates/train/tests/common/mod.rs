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

/// The training lines of a run's `metrics.jsonl`, without their timings.
pub fn train_lines(run_dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(run_dir.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v.get("loss").is_some())
        .map(|mut v| {
            let o = v.as_object_mut().unwrap();
            o.remove("seconds");
            o.remove("iter_seconds");
            v
        })
        .collect()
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
