//! `cargo xtask candidates`: DUET's `scanvp_candview_relangles.json` from connectivity alone, so the
//! official PyTorch code can run without MatterSim.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

#[derive(Args, Debug)]
pub struct CandidatesArgs {
    /// Data root with connectivity/ (default: $VLN_DATA_DIR).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Output file (e.g. datasets/R2R/annotations/scanvp_candview_relangles.json).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: CandidatesArgs) -> anyhow::Result<()> {
    let dir = args.data_dir.or_else(obvln_io::data_dir).with_context(|| {
        format!(
            "no data dir: pass --data-dir or set {}",
            obvln_io::DATA_DIR_ENV
        )
    })?;
    let t0 = std::time::Instant::now();
    let pb = obvln_io::progress_bar(0, "candidates");
    let stats =
        obvln_env::relangles::write_relangles(&dir.join("connectivity"), &args.out, Some(&pb))
            .with_context(|| format!("writing {}", args.out.display()))?;
    pb.finish_and_clear();
    tracing::info!(
        "{}: {} scans, {} viewpoints, {} candidates in {:.2}s",
        args.out.display(),
        stats.scans,
        stats.keys,
        stats.candidates,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
