//! `cargo xtask bench <what>`: wall-clock benchmarks on the real data.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use obvln_uno::Fidelity;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchWhat,
}

#[derive(Subcommand, Debug)]
pub enum BenchWhat {
    /// Time R2R-UNO step00 + Blocks 1-3 (released Python: ~208 CPU-seconds).
    Uno(BenchUnoArgs),
    /// Time one synthetic DUET training rollout (language, 6 × panorama + navigation, CE, backward, AdamW).
    #[cfg(feature = "model")]
    DuetStep(crate::bench_duet::BenchDuetArgs),
    /// Time one synthetic HAMT training iteration (teacher-forced + sampled A2C rollouts, backward, two AdamW steps).
    #[cfg(feature = "model")]
    HamtStep(crate::bench_hamt::BenchHamtArgs),
}

#[derive(Args, Debug)]
pub struct BenchUnoArgs {
    /// Data root with connectivity/ and R2R/ (default: $VLN_DATA_DIR).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Number of timed runs.
    #[arg(long, default_value_t = 7)]
    pub runs: usize,
    #[arg(long, default_value = "reference")]
    pub fidelity: Fidelity,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Uno(a) => {
            let dir = crate::uno::data_dir(a.data_dir)?;
            print!("{}", obvln_uno::bench(&dir, a.runs, a.fidelity)?);
            Ok(())
        }
        #[cfg(feature = "model")]
        BenchWhat::DuetStep(a) => crate::bench_duet::run(a),
        #[cfg(feature = "model")]
        BenchWhat::HamtStep(a) => crate::bench_hamt::run(a),
    }
}

/// Phase times of one benchmarked training iteration.
#[cfg(feature = "model")]
pub struct Phases {
    start: std::time::Instant,
    forward: f64,
    backward: f64,
}

#[cfg(feature = "model")]
impl Phases {
    pub fn start() -> Self {
        Self {
            start: std::time::Instant::now(),
            forward: 0.0,
            backward: 0.0,
        }
    }

    /// The loss is computed (and read back).
    pub fn forward_done(&mut self) {
        self.forward = self.start.elapsed().as_secs_f64();
    }

    /// Gradients are ready.
    pub fn backward_done(&mut self) {
        self.backward = self.start.elapsed().as_secs_f64();
    }

    /// Prints iteration `i`'s split and returns its total seconds (the optimizer step included).
    pub fn finish(self, i: usize, loss: f32) -> f64 {
        let dt = self.start.elapsed().as_secs_f64();
        eprintln!(
            "iteration {i}: {dt:.3} s (forward {:.3}, backward {:.3}, optimizer {:.3}), loss {loss:.4}",
            self.forward,
            self.backward - self.forward,
            dt - self.backward
        );
        dt
    }
}

/// Prints the JSON summary line of a step benchmark (median and min of the timed iterations).
#[cfg(feature = "model")]
pub fn report(
    implementation: &str,
    device: &str,
    preset: &str,
    precision: obvln_vlnbert::Precision,
    batch: usize,
    steps: usize,
    mut times: Vec<f64>,
) {
    times.sort_by(f64::total_cmp);
    let (median, min) = match (times.get(times.len() / 2), times.first()) {
        (Some(m), Some(n)) => (format!("{m:.3}"), format!("{n:.3}")),
        _ => ("null".into(), "null".into()),
    };
    println!(
        "{{\"impl\": \"{implementation}\", \"device\": \"{device}\", \"preset\": \"{preset}\", \"precision\": \"{precision}\", \"batch\": {batch}, \"steps\": {steps}, \"median_s\": {median}, \"min_s\": {min}, \"times_s\": {times:?}}}"
    );
}
