//! `cargo xtask data check`: what the data root holds and lacks for each config
//! (`train::check`); exits non-zero when a config cannot run.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Subcommand};
use train::Config;
use train::check::Checker;
use train::config::{config_dirs, resolve_config, shipped_configs};

#[derive(Args)]
pub struct DataArgs {
    #[command(subcommand)]
    command: DataCommand,
}

#[derive(Subcommand)]
enum DataCommand {
    /// Report what the data root holds and lacks for each config in configs/, with where each
    /// missing piece comes from; exit status 1 when a config cannot run.
    Check(CheckArgs),
}

#[derive(Args)]
struct CheckArgs {
    /// Data root (default: $VLN_DATA_DIR); every config is checked against it.
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Check only these configs (a file, or a name in configs/; repeatable). Default: every
    /// configs/*.toml.
    #[arg(long = "config", value_name = "CONFIG")]
    configs: Vec<PathBuf>,
}

pub fn run(args: DataArgs) -> anyhow::Result<()> {
    match args.command {
        DataCommand::Check(a) => check(a),
    }
}

fn check(args: CheckArgs) -> anyhow::Result<()> {
    let root = crate::uno::data_dir(args.data_dir)?;
    let dirs = config_dirs();
    let files: Vec<PathBuf> = if args.configs.is_empty() {
        shipped_configs(&dirs).into_iter().map(|c| c.path).collect()
    } else {
        args.configs
            .iter()
            .map(|c| resolve_config(c, &dirs))
            .collect::<Result<_, _>>()?
    };
    if files.is_empty() {
        bail!("no configs found in {}", dirs[0].display());
    }
    let mut checker = Checker::new(&root);
    println!("data root {}:", root.display());
    for line in checker.inventory() {
        println!("  {line}");
    }
    println!();
    let mut summary = Vec::new();
    for file in &files {
        let (runs, verdict) = match Config::load(file) {
            Err(e) => {
                println!("{}: cannot parse: {e}\n", file.display());
                (false, "config does not parse")
            }
            Ok(cfg) => {
                let report = checker.check(&cfg, file);
                println!("{report}");
                (report.can_run(), report.verdict())
            }
        };
        summary.push((file, runs, verdict));
    }
    let failed = summary.iter().filter(|(_, runs, _)| !runs).count();
    println!("summary ({}):", root.display());
    for (file, _, verdict) in &summary {
        let name = file.file_name().unwrap_or_default().to_string_lossy();
        println!("  {name:<24} {verdict}");
    }
    if failed > 0 {
        bail!(
            "{failed} of {} configs cannot run on {}",
            summary.len(),
            root.display()
        );
    }
    Ok(())
}
