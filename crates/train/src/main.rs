//! `train --config duet_obvln.toml [--resume]`: fine-tune DUET with ObVLN. A bare config name is
//! looked up in `configs/` (`--help` lists the shipped ones).

use std::path::PathBuf;

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser};

#[derive(Parser)]
#[command(
    name = "train",
    about = "Fine-tune DUET or HAMT on R2R + R2R-UNO (Basic, +OE, +ObVLN)"
)]
struct Cli {
    /// TOML configuration: a path, or the name of a shipped config (`duet_obvln.toml`, `.toml`
    /// optional), looked up in ./configs and the workspace's configs/.
    #[arg(long)]
    config: PathBuf,
    /// Continue from <runs_dir>/<name>/checkpoints/latest.
    #[arg(long)]
    resume: bool,
    /// Override `device` (cpu, tch-cpu, tch-cuda:N).
    #[arg(long)]
    device: Option<train::DeviceSpec>,
    /// Override `train.devices`: data-parallel training over these devices, comma-separated
    /// (`tch-cuda:0,tch-cuda:1`); the first holds the model, the optimizer and the evaluation.
    #[arg(long, value_delimiter = ',')]
    devices: Vec<train::DeviceSpec>,
    /// Override `train.iterations`.
    #[arg(long)]
    iterations: Option<u64>,
    /// Override `name` (the run directory).
    #[arg(long)]
    name: Option<String>,
    /// Override `seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Stop after this many iterations in this process (resume later with --resume).
    #[arg(long)]
    stop_after: Option<u64>,
    /// Hide the progress bar.
    #[arg(long)]
    no_progress: bool,
}

/// `--help`'s epilogue: the shipped configs with their first comment line.
fn shipped_configs_help() -> String {
    let shipped = train::config::shipped_configs(&train::config::config_dirs());
    if shipped.is_empty() {
        return "No shipped configs found (./configs or the workspace's configs/).".into();
    }
    let width = shipped.iter().map(|c| c.name.len()).max().unwrap_or(0);
    let mut s = String::from("Shipped configs (--config NAME):\n");
    for c in shipped {
        s.push_str(&format!("  {:<width$}  {}\n", c.name, c.summary));
    }
    s
}

fn main() -> Result<()> {
    obvln_io::retain_freed_memory();
    obvln_io::init_logging();
    let matches = Cli::command()
        .after_help(shipped_configs_help())
        .get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let config = train::config::resolve_config(&cli.config, &train::config::config_dirs())?;
    let mut cfg = train::Config::load(&config)?;
    if let Some(d) = cli.device {
        cfg.device = d;
    }
    if !cli.devices.is_empty() {
        cfg.train.devices = cli.devices;
    }
    if let Some(n) = cli.iterations {
        cfg.train.iterations = n;
    }
    if let Some(n) = cli.name {
        cfg.name = n;
    }
    if let Some(s) = cli.seed {
        cfg.seed = s;
    }
    cfg.validate(&config)?;
    let opts = train::RunOptions {
        resume: cli.resume,
        stop_after: cli.stop_after,
        inject_nan_at: None,
        inject_write_failure_at: None,
        progress: !cli.no_progress,
    };
    train::interrupt::install();
    let state = train::run(&cfg, &opts)?;
    tracing::info!(step = state.step, run = %cfg.run_dir().display(), "done");
    for (k, (spl, step)) in &state.best {
        println!("best {k}: SPL {spl:.2} at iteration {step}");
    }
    Ok(())
}
