//! `cargo xtask export`: a trained model in the official key layout (safetensors, PyTorch
//! layouts), loadable by the reference code after `torch.load`-style conversion.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

#[derive(Args)]
pub struct ExportArgs {
    /// Run directory (runs/<name>).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Checkpoint name inside the run (default best_avg_val_unseen, else latest), or a checkpoint
    /// directory when --run is not given.
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Output file (`.safetensors`).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: ExportArgs) -> Result<()> {
    let dir = match (&args.run, &args.checkpoint) {
        (Some(run), Some(c)) => run.join("checkpoints").join(c),
        (Some(run), None) => ["best_avg_val_unseen", "latest"]
            .iter()
            .map(|n| run.join("checkpoints").join(n))
            .find(|p| p.is_dir())
            .with_context(|| format!("{}: no checkpoint", run.display()))?,
        (None, Some(c)) => c.clone(),
        (None, None) => bail!("give --run DIR or --checkpoint DIR"),
    };
    let mcfg_file = dir.join(train::checkpoint::MODEL_CONFIG_FILE);
    let mcfg = obvln_duet::DuetConfig::from_json_file(&mcfg_file)?;
    let device = burn::tensor::Device::flex();
    let mut model = mcfg.init(&device);
    let report = model.load_official(&dir.join(train::checkpoint::MODEL_FILE))?;
    if !report.missing.is_empty() {
        bail!(
            "{}: {} tensors missing (e.g. {})",
            dir.display(),
            report.missing.len(),
            report.missing[0]
        );
    }
    model.export_official(&args.out)?;
    println!(
        "exported {} tensors to {}",
        report.loaded.len(),
        args.out.display()
    );
    Ok(())
}
