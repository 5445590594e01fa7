//! `cargo xtask synth`: writes the synthetic data root (obvln-synth) used by the demo and tests.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use obvln_synth::SynthConfig;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output data root (replaced atomically when it exists).
    #[arg(long, default_value = "data/synthetic")]
    pub out: PathBuf,
    #[arg(long, default_value_t = SynthConfig::default().seed)]
    pub seed: u64,
    /// Buildings in all; the last --val-unseen-buildings are held out for val_unseen.
    #[arg(long, default_value_t = SynthConfig::default().buildings)]
    pub buildings: usize,
    #[arg(long, default_value_t = SynthConfig::default().val_unseen_buildings)]
    pub val_unseen_buildings: usize,
    /// Train paths per seen building.
    #[arg(long, default_value_t = SynthConfig::default().paths_per_building)]
    pub paths_per_building: usize,
    #[arg(long, default_value_t = SynthConfig::default().val_seen_paths_per_building)]
    pub val_seen_paths_per_building: usize,
    #[arg(long, default_value_t = SynthConfig::default().val_unseen_paths_per_building)]
    pub val_unseen_paths_per_building: usize,
    /// Feature dimension per view.
    #[arg(long, default_value_t = SynthConfig::default().dim)]
    pub dim: usize,
    /// Norm of the Gaussian noise added to each view feature.
    #[arg(long, default_value_t = SynthConfig::default().noise)]
    pub noise: f64,
    /// Skip the R2R-UNO block sets and inpainted features.
    #[arg(long)]
    pub no_obstructions: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = SynthConfig {
        seed: args.seed,
        buildings: args.buildings,
        val_unseen_buildings: args.val_unseen_buildings,
        paths_per_building: args.paths_per_building,
        val_seen_paths_per_building: args.val_seen_paths_per_building,
        val_unseen_paths_per_building: args.val_unseen_paths_per_building,
        dim: args.dim,
        noise: args.noise,
        obstructions: !args.no_obstructions,
    };
    let t = Instant::now();
    let s = obvln_synth::generate(&cfg, &args.out)
        .with_context(|| format!("generating the synthetic world into {}", args.out.display()))?;
    let paths: Vec<String> = s.paths.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!(
        "wrote {}: {} buildings, {} viewpoints, {} edges, paths {}, {} instructions, {} inpaint keys, dim {}, {:.1} MB in {:.2} s",
        s.out_dir.display(),
        s.buildings,
        s.viewpoints,
        s.edges,
        paths.join(" / "),
        s.instructions,
        s.inpaint_keys,
        s.dim,
        s.total_bytes as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
