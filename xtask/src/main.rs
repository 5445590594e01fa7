//! `cargo xtask <command>`: data preparation, evaluation, export, parity and benchmarks.
//!
//! Each command lives in its own module; register it in [`Command`] and [`main`].

use clap::{Parser, Subcommand};

mod bench;
#[cfg(feature = "model")]
mod bench_duet;
#[cfg(feature = "model")]
mod bench_hamt;
mod candidates;
#[cfg(feature = "model")]
mod data_check;
#[cfg(feature = "model")]
mod demo;
mod encode;
#[cfg(feature = "model")]
mod eval;
#[cfg(feature = "model")]
mod export;
mod features;
#[cfg(feature = "model")]
mod parity;
#[cfg(feature = "model")]
mod plot;
#[cfg(feature = "model")]
mod soak;
mod synth;
mod uno;
#[cfg(feature = "model")]
mod uno_visual;

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "obvln-rs tasks: data preparation, evaluation, export, benchmarks"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the data root the tasks would use.
    DataDir,
    /// What the data root holds and lacks for each config (`data check`).
    #[cfg(feature = "model")]
    Data(data_check::DataArgs),
    /// Add instr_encodings (bert-base-uncased ids) to an R2R or PREVALENT file: its `_enc.json`.
    Encode(encode::EncodeArgs),
    /// Write DUET's scanvp_candview_relangles.json (candidate views) from connectivity alone.
    Candidates(candidates::CandidatesArgs),
    /// Generate R2R-UNO block_edge_list.json and block_{1,2,3}_edge_list.json; print Table 1.
    Uno(uno::UnoArgs),
    /// Benchmarks on the real data (`bench uno`).
    Bench(bench::BenchArgs),
    /// Run a model on a parity fixture dir and compare with reference outputs.
    #[cfg(feature = "model")]
    Parity(parity::ParityArgs),
    /// Evaluate checkpoints on R2R and R2R-UNO Block-1/2/3 (Table 2 layout, JSON, PNG plots).
    #[cfg(feature = "model")]
    Eval(eval::EvalArgs),
    /// Write a trained model in the official key layout (safetensors).
    #[cfg(feature = "model")]
    Export(export::ExportArgs),
    /// The demo: synthetic world, train Basic and +ObVLN (tiny DUET and tiny HAMT), evaluate, print the table.
    #[cfg(feature = "model")]
    Demo(demo::DemoArgs),
    /// One setting of the demo (started by `demo`): train, then evaluate into `<run>/eval.json`.
    #[cfg(feature = "model")]
    #[command(hide = true)]
    DemoRun(demo::DemoRunArgs),
    /// A long run of the demo's tiny model: memory after warm-up must stay flat, the loss finite.
    #[cfg(feature = "model")]
    Soak(soak::SoakArgs),
    /// Import the official HDF5 view/inpaint features into safetensors (`features import`, `info`).
    Features(features::FeaturesArgs),
    /// Generate the synthetic world (data root for the demo and tests).
    Synth(synth::Args),
    /// R2R-UNO's visual pipeline: steps 01–06 and the ViT features of every blocked edge.
    #[cfg(feature = "model")]
    UnoVisual(uno_visual::UnoVisualArgs),
}

fn main() -> anyhow::Result<()> {
    obvln_io::retain_freed_memory();
    obvln_io::init_logging();
    match Cli::parse().command {
        Command::DataDir => {
            match obvln_io::data_dir() {
                Some(d) => println!("{}", d.display()),
                None => println!("{} is not set", obvln_io::DATA_DIR_ENV),
            }
            Ok(())
        }
        #[cfg(feature = "model")]
        Command::Data(args) => data_check::run(args),
        Command::Encode(args) => encode::run(args),
        Command::Candidates(args) => candidates::run(args),
        Command::Uno(args) => uno::run(args),
        Command::Bench(args) => bench::run(args),
        #[cfg(feature = "model")]
        Command::Parity(args) => parity::run(args),
        #[cfg(feature = "model")]
        Command::Eval(args) => eval::run(args),
        #[cfg(feature = "model")]
        Command::Export(args) => export::run(args),
        #[cfg(feature = "model")]
        Command::Demo(args) => demo::run_demo(args),
        #[cfg(feature = "model")]
        Command::DemoRun(args) => demo::run_demo_one(args),
        #[cfg(feature = "model")]
        Command::Soak(args) => soak::run(args),
        Command::Synth(args) => synth::run(args),
        #[cfg(feature = "model")]
        Command::UnoVisual(args) => uno_visual::run_cmd(args),
        Command::Features(args) => features::run(args),
    }
}
