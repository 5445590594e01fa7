//! `cargo xtask <command>`: data preparation, evaluation, export, parity and benchmarks.
//!
//! Each command lives in its own module; register it in [`Command`] and [`main`].

use clap::{Parser, Subcommand};

mod candidates;
#[derive(Parser)]
#[command(name = "cargo xtask", about = "obvln-rs tasks: data preparation, evaluation, export, benchmarks")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the data root the tasks would use.
    DataDir,
    /// Write DUET's scanvp_candview_relangles.json (candidate views) from connectivity alone.
    Candidates(candidates::CandidatesArgs),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::DataDir => {
            match obvln_io::data_dir() {
                Some(d) => println!("{}", d.display()),
                None => println!("{} is not set", obvln_io::DATA_DIR_ENV),
            }
            Ok(())
        }
        Command::Candidates(args) => candidates::run(args),
    }
}
