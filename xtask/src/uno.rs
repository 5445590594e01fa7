//! `cargo xtask uno`: generate R2R-UNO (`block_edge_list.json`, `block_{x}_edge_list.json`) and
//! print the paper's Table 1 for the run.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use obvln_uno::{Fidelity, UnoInput};

#[derive(Args, Debug)]
pub struct UnoArgs {
    /// Data root with connectivity/ and R2R/ (default: $VLN_DATA_DIR).
    #[arg(long)]
    pub data_dir: Option<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Block counts to generate.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3")]
    pub blocks: Vec<usize>,
    /// `reference` (the released code, entry for entry) or `paper` (metric detours, walkable path,
    /// length limit on the real path).
    #[arg(long, default_value = "reference")]
    pub fidelity: Fidelity,
}

pub fn data_dir(arg: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    arg.or_else(obvln_io::data_dir).with_context(|| {
        format!(
            "no data dir: pass --data-dir or set {}",
            obvln_io::DATA_DIR_ENV
        )
    })
}

pub fn run(args: UnoArgs) -> anyhow::Result<()> {
    let dir = data_dir(args.data_dir)?;
    let t0 = Instant::now();
    let input = UnoInput::load(&dir)
        .with_context(|| format!("loading R2R-UNO inputs from {}", dir.display()))?;
    tracing::info!(
        "loaded {} paths over {} scans in {:.3}s",
        input.paths.len(),
        input.graphs.len(),
        t0.elapsed().as_secs_f64()
    );
    // Everything is computed before anything is written: an error leaves no new files.
    let t = Instant::now();
    let lists = obvln_uno::block_edge_list(&input);
    let mut outputs = vec![(
        "block_edge_list.json".to_string(),
        obvln_uno::edge_list_json_bytes(&input, &lists),
    )];
    let mut stats = Vec::new();
    for &n in &args.blocks {
        let pb = obvln_io::progress_bar(input.paths.len() as u64, &format!("Block-{n}"));
        let set = obvln_uno::generate_with_progress(&input, n, args.fidelity, &pb)?;
        pb.finish_and_clear();
        stats.push(obvln_uno::block_stats(&input, &set));
        outputs.push((
            format!("block_{n}_edge_list.json"),
            obvln_uno::block_json_bytes(&input, &set),
        ));
    }
    let gen_s = t.elapsed().as_secs_f64();
    let edges: usize = lists.iter().map(Vec::len).sum();
    let edge_paths = lists.iter().filter(|l| !l.is_empty()).count();
    let stats_json = serde_json::to_vec_pretty(&serde_json::json!({
        "fidelity": format!("{:?}", args.fidelity).to_lowercase(),
        "block_edge_list": {"paths": edge_paths, "edges": edges},
        "blocks": stats,
    }))?;
    outputs.push(("uno_stats.json".to_string(), stats_json));
    for (name, bytes) in &outputs {
        let p = args.out.join(name);
        obvln_io::atomic_write_bytes(&p, bytes)?;
        tracing::info!("wrote {} ({} bytes)", p.display(), bytes.len());
    }
    println!(
        "R2R-UNO ({:?} fidelity) from {}",
        args.fidelity,
        dir.display()
    );
    println!("block_edge_list.json: {edge_paths} paths, {edges} edges");
    print!("{}", obvln_uno::table1(&stats));
    println!(
        "paper Table 1: Block-1 22,982 (mean 8.15), Block-2 37,900 (9.67), Block-3 33,599 (11.13); 98.8% of paths obstructable"
    );
    println!(
        "generation + serialization {gen_s:.3}s, total {:.3}s",
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
