//! `cargo xtask export`: a trained model in the official key layout (safetensors, PyTorch
//! layouts), loadable by the reference code after `torch.load`-style conversion.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use train::checkpoint::{CONFIG_FILE, MODEL_CONFIG_FILE, MODEL_FILE};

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
        (Some(run), c) => train::checkpoint::run_checkpoint(run, c.as_deref())?,
        (None, Some(c)) => c.clone(),
        (None, None) => bail!("give --run DIR or --checkpoint DIR"),
    };
    // the model as training built it: the run's config and the sizes it resolved from the data
    let cfg = train::Config::load(&dir.join(CONFIG_FILE))?;
    let hamt = matches!(cfg.model.kind, train::ModelKind::Hamt(_));
    let mcfg = train::NavigatorConfig::from_json_file(&dir.join(MODEL_CONFIG_FILE), hamt)?;
    let device = burn::tensor::Device::flex();
    let weights = train::Weights::File {
        path: &dir.join(MODEL_FILE),
        strict: true,
    };
    let model = train::build_model(&cfg, &mcfg, &device, weights)?;
    model.export_official(&args.out)?;
    println!("exported {} to {}", dir.display(), args.out.display());
    Ok(())
}
