//! `cargo xtask parity <model> --dir D [--device cpu|tch-cpu|tch-cuda[:N]]`: run the
//! official-weights chain of `model` on a fixture directory, write `D/outputs.safetensors` (or
//! `--out`), and compare with a reference outputs file when present.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use obvln_vlnbert::DeviceSpec;
use obvln_vlnbert::parity::{NamedOutputs, compare_outputs, is_our_output, safetensors_bytes};

/// Models with parity fixtures.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParityModel {
    /// DUET (`GlocalTextPathNavCMT`): language → panorama → navigation.
    Duet,
    /// HAMT (`NavCMT`): language → history (global + S steps) → visual.
    Hamt,
}

impl ParityModel {
    /// Runs the fixture in `dir`; returns the outputs and the names to compare.
    fn run(
        self,
        dir: &Path,
        device: &burn::tensor::Device,
    ) -> anyhow::Result<(NamedOutputs, &'static [&'static str])> {
        match self {
            Self::Duet => {
                let (_, outs) = obvln_duet::parity::run_fixture(dir, device)?;
                Ok((outs, &obvln_duet::parity::OUTPUT_NAMES))
            }
            Self::Hamt => {
                let (_, outs) = obvln_hamt::parity::run_fixture(dir, device)?;
                Ok((outs, &obvln_hamt::parity::OUTPUT_NAMES))
            }
        }
    }
}

#[derive(Args, Debug)]
pub struct ParityArgs {
    /// Model family.
    #[arg(value_enum)]
    pub model: ParityModel,
    /// Fixture directory with config.json, weights.safetensors, inputs.safetensors.
    #[arg(long)]
    pub dir: PathBuf,
    /// Device: cpu (= flex), tch-cpu, tch-cuda[:N].
    #[arg(long, default_value = "flex")]
    pub device: DeviceSpec,
    /// Where to write our outputs (default D/outputs.safetensors; if D/outputs.safetensors is a
    /// reference (not written by us), ours goes to D/outputs.ours.safetensors).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Tolerance of max |ours − ref| / max(|ref|, 1).
    #[arg(long, default_value_t = 1e-4)]
    pub tol: f64,
}

pub fn run(args: ParityArgs) -> anyhow::Result<()> {
    let device = args.device.device()?;
    let (outs, names) = args
        .model
        .run(&args.dir, &device)
        .with_context(|| format!("running {}", args.dir.display()))?;
    let reference = args.dir.join("outputs.safetensors");
    let has_reference = reference.is_file() && !is_our_output(&reference);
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
        let errs = compare_outputs(&outs, &reference, names)?;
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
