//! `cargo xtask parity duet --dir D [--device flex|tch-cpu|tch-cuda]`: run the official-weights
//! chain on a fixture directory, write `D/outputs.safetensors` (or `--out`), and compare with a
//! reference outputs file when present.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use obvln_duet::parity::{compare_all, run_fixture, safetensors_bytes};

#[derive(Args, Debug)]
pub struct ParityArgs {
    /// Model family (only `duet`).
    pub model: String,
    /// Fixture directory with config.json, weights.safetensors, inputs.safetensors.
    #[arg(long)]
    pub dir: PathBuf,
    /// Device: flex, tch-cpu, tch-cuda[:N].
    #[arg(long, default_value = "flex")]
    pub device: String,
    /// Where to write our outputs (default D/outputs.safetensors; if D/outputs.safetensors is a
    /// reference (not written by us), ours goes to D/outputs.ours.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Tolerance of max |ours − ref| / max(|ref|, 1).
    #[arg(long, default_value_t = 1e-4)]
    pub tol: f64,
}

pub fn run(args: ParityArgs) -> anyhow::Result<()> {
    if args.model != "duet" {
        bail!("unknown model `{}` (only `duet`)", args.model);
    }
    let device = obvln_duet::device_by_name(&args.device)?;
    let (_, outs) = run_fixture(&args.dir, &device)
        .with_context(|| format!("running {}", args.dir.display()))?;
    let reference = args.dir.join("outputs.safetensors");
    let has_reference = reference.is_file() && !obvln_duet::parity::is_our_output(&reference);
    let out = args.out.clone().unwrap_or_else(|| {
        if has_reference {
            args.dir.join("outputs.ours.safetensors")
        } else {
            reference.clone()
        }
    });
    let bytes = safetensors_bytes(&outs)?;
    obvln_io::atomic_write_bytes(&out, &bytes)?;
    println!("wrote {}", out.display());
    if has_reference && out != reference {
        let errs = compare_all(&outs, &reference)?;
        let mut ok = true;
        for e in &errs {
            let pass = e.passes(args.tol);
            ok &= pass;
            println!(
                "{:<14} rel_err {:.3e}  inf_mismatch {}  shape_ok {}  {}",
                e.name,
                e.rel_err,
                e.inf_mismatch,
                e.shape_ok,
                if pass { "ok" } else { "FAIL" }
            );
        }
        if !ok {
            bail!("parity failed on {} ({})", args.dir.display(), args.device);
        }
    }
    Ok(())
}
