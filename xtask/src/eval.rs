//! `cargo xtask eval`: TL, NE, SR, SPL (+ OSR, nDTW) on R2R and R2R-UNO Block-1/2/3 of the
//! validation splits, printed in the layout of the paper's Table 2, saved as JSON, plotted.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use train::{Config, DeviceSpec, Results};

#[derive(Args)]
pub struct EvalArgs {
    /// Run directory (runs/<name>); repeat to compare settings in one table.
    #[arg(long)]
    pub run: Vec<PathBuf>,
    /// Checkpoint directory (or official `.pt`/`.safetensors` with --config); with --run, the
    /// checkpoint name inside the run (default: best_avg_val_unseen, else latest).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Config for --checkpoint without --run.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Splits to evaluate (default: the config's data.eval_splits).
    #[arg(long, value_delimiter = ',')]
    pub splits: Vec<String>,
    /// Write the metrics as JSON: `{"<split>/<set>": {TL, NE, SR, SPL, OSR, nDTW, episodes}}`
    /// (with several runs: `{"<run>": {...}}`).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Directory for PNG plots (SR vs blocked edges; training curves). Default: the run dir.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Override the device (cpu, tch-cpu, tch-cuda:N).
    #[arg(long)]
    pub device: Option<DeviceSpec>,
    /// Evaluate at most this many episodes per split/set (0 = config value).
    #[arg(long, default_value_t = 0)]
    pub max_episodes: usize,
    /// Add a first row: the random-walk baseline (as many random moves as the instruction's
    /// path has hops) on the same episodes.
    #[arg(long)]
    pub random_walk: bool,
}

/// One thing to evaluate: a label, its config and the weights.
struct Target {
    label: String,
    cfg: Config,
    weights: PathBuf,
    run_dir: Option<PathBuf>,
}

fn resolve(args: &EvalArgs) -> Result<Vec<Target>> {
    let mut out = Vec::new();
    for run in &args.run {
        let cfg_file = run.join("config.toml");
        let cfg = Config::load(&cfg_file).with_context(|| format!("--run {}", run.display()))?;
        let ck = train::checkpoint::run_checkpoint(run, args.checkpoint.as_deref())?;
        out.push(Target {
            label: run
                .file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default(),
            cfg,
            weights: ck.join(train::checkpoint::MODEL_FILE),
            run_dir: Some(run.clone()),
        });
    }
    if out.is_empty() {
        let (Some(ck), Some(cf)) = (&args.checkpoint, &args.config) else {
            bail!("give --run DIR, or --checkpoint C together with --config F");
        };
        let cfg = Config::load(cf)?;
        let weights = if ck.is_dir() {
            ck.join(train::checkpoint::MODEL_FILE)
        } else {
            ck.clone()
        };
        out.push(Target {
            label: cfg.name.clone(),
            cfg,
            weights,
            run_dir: None,
        });
    }
    Ok(out)
}

/// Evaluates one target; the model is built as in training ([`train::build_model`]).
fn eval_target(t: &mut Target, args: &EvalArgs) -> Result<Results> {
    if !args.splits.is_empty() {
        t.cfg.data.eval_splits = args.splits.clone();
    }
    if let Some(d) = &args.device {
        t.cfg.device = *d;
    }
    if args.max_episodes > 0 {
        t.cfg.data.max_eval_episodes = args.max_episodes;
    }
    let data = train::data::load(&t.cfg, false)?;
    let device = t.cfg.device.device()?;
    let mcfg = train::model_config(&t.cfg, data.vocab_size, data.features.dim());
    let weights = train::Weights::File {
        path: &t.weights,
        strict: false,
    };
    let model = train::build_model(&t.cfg, &mcfg, &device, weights)?;
    Ok(train::evaluate(&model, &data, &t.cfg, &device, true)?)
}

pub fn run(args: EvalArgs) -> Result<()> {
    let mut targets = resolve(&args)?;
    let mut rows = Vec::new();
    for t in &mut targets {
        let res = eval_target(t, &args)?;
        rows.push((t.label.clone(), res));
    }
    if args.random_walk
        && let Some(t) = targets.first()
    {
        let data = train::data::load(&t.cfg, false)?;
        let res = train::eval::evaluate_random_walk(&data, &t.cfg, t.cfg.seed)?;
        rows.insert(0, ("random walk".to_string(), res));
    }
    let runs: Vec<(String, PathBuf)> = targets
        .iter()
        .filter_map(|t| t.run_dir.clone().map(|d| (t.label.clone(), d)))
        .collect();
    let plot_dir = args
        .plots
        .clone()
        .or_else(|| runs.first().map(|r| r.1.clone()));
    report(&rows, args.json.as_deref(), plot_dir.as_deref(), &runs)
}

/// Prints the table, writes the JSON (one row: its metrics; several: keyed by row label) and
/// the plots (SR vs blocked edges; training curves of every run with a metrics.jsonl).
pub fn report(
    rows: &[(String, Results)],
    json: Option<&Path>,
    plot_dir: Option<&Path>,
    runs: &[(String, PathBuf)],
) -> Result<()> {
    println!("{}", train::eval::format_table(rows));
    if let Some(f) = json {
        if rows.len() == 1 {
            obvln_io::atomic_write_json(f, &rows[0].1, Some(2))?;
        } else {
            let m: BTreeMap<&str, &Results> = rows.iter().map(|(l, r)| (l.as_str(), r)).collect();
            obvln_io::atomic_write_json(f, &m, Some(2))?;
        }
        println!("metrics written to {}", f.display());
    }
    if let Some(dir) = plot_dir {
        let sr = dir.join("sr_vs_blocked_edges.png");
        crate::plot::sr_vs_blocks(&sr, rows)?;
        println!("plot: {}", sr.display());
        for (label, run) in runs {
            let m = run.join("metrics.jsonl");
            if m.is_file() {
                let png = dir.join(format!("curves_{label}.png"));
                crate::plot::training_curves(&png, &m)?;
                println!("plot: {}", png.display());
            }
        }
    }
    Ok(())
}
