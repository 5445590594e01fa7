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
