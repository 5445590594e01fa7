//! `cargo xtask eval`: TL, NE, SR, SPL (+ OSR, nDTW) on R2R and R2R-UNO Block-1/2/3 of the
//! validation splits, printed in the layout of the paper's Table 2, saved as JSON, plotted.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use train::{Config, DeviceSpec, SetMetrics};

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
    pub device: Option<String>,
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
        let ckdir = run.join("checkpoints");
        let ck = match &args.checkpoint {
            Some(c) => ckdir.join(c),
            None => ["best_avg_val_unseen", "latest"]
                .iter()
                .map(|n| ckdir.join(n))
                .find(|p| p.is_dir())
                .with_context(|| {
                    format!(
                        "{}: no checkpoint (best_avg_val_unseen or latest)",
                        ckdir.display()
                    )
                })?,
        };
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

/// Evaluates one target.
fn eval_target(t: &mut Target, args: &EvalArgs) -> Result<BTreeMap<String, SetMetrics>> {
    if !args.splits.is_empty() {
        t.cfg.data.eval_splits = args.splits.clone();
    }
    if let Some(d) = &args.device {
        t.cfg.device = d.clone();
    }
    if args.max_episodes > 0 {
        t.cfg.data.max_eval_episodes = args.max_episodes;
    }
    let data = train::data::load(&t.cfg, false)?;
    let device = DeviceSpec::parse(&t.cfg.device)
        .map_err(anyhow::Error::msg)?
        .device()
        .map_err(anyhow::Error::msg)?;
    let mcfg = train::model_config(&t.cfg, data.vocab_size, data.features.dim());
    let mut model = mcfg.init(&device);
    let report = model
        .load_official(&t.weights)
        .with_context(|| format!("loading {}", t.weights.display()))?;
    if !report.missing.is_empty() {
        tracing::warn!(
            missing = report.missing.len(),
            "weights missing in {}",
            t.weights.display()
        );
    }
    train::evaluate(&model, &data, &t.cfg, &device, true)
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
fn report(
    rows: &[(String, BTreeMap<String, SetMetrics>)],
    json: Option<&std::path::Path>,
    plot_dir: Option<&std::path::Path>,
    runs: &[(String, PathBuf)],
) -> Result<()> {
    println!("{}", train::eval::format_table(rows));
    if let Some(f) = json {
        if rows.len() == 1 {
            obvln_io::atomic_write_json(f, &rows[0].1, Some(2))?;
        } else {
            let m: BTreeMap<&str, &BTreeMap<String, SetMetrics>> =
                rows.iter().map(|(l, r)| (l.as_str(), r)).collect();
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

/// Used by plots: which split to show (val_unseen if present).
pub fn main_split(res: &BTreeMap<String, SetMetrics>) -> Option<String> {
    let splits: Vec<String> = res
        .keys()
        .filter_map(|k| k.split('/').next().map(String::from))
        .collect();
    splits
        .iter()
        .find(|s| s.as_str() == "val_unseen")
        .or(splits.first())
        .cloned()
}

/// `cargo xtask demo`: synthetic world → train Basic and +ObVLN (tiny DUET) → evaluate → table.
#[derive(Args)]
pub struct DemoArgs {
    /// Synthetic data root (generated if absent).
    #[arg(long, default_value = "data/synthetic")]
    pub data: PathBuf,
    /// Training configs, one per setting (row of the table).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "configs/demo.toml,configs/demo_obvln.toml"
    )]
    pub configs: Vec<PathBuf>,
    /// Override the device of every config (cpu, tch-cpu, tch-cuda:N).
    #[arg(long)]
    pub device: Option<String>,
    /// Override `train.iterations` of every config.
    #[arg(long)]
    pub iterations: Option<u64>,
    /// Where to write the metrics JSON (`{"<run>": {"<split>/<set>": …}}`).
    #[arg(long, default_value = "runs/demo.json")]
    pub json: PathBuf,
}

pub fn run_demo(args: DemoArgs) -> Result<()> {
    let t0 = std::time::Instant::now();
    let synth = obvln_synth::SynthConfig::demo(0);
    let manifest = args.data.join("manifest.json");
    let current = manifest
        .is_file()
        .then(|| obvln_io::read_json::<serde_json::Value>(&manifest).ok())
        .flatten()
        .and_then(|m| serde_json::from_value::<obvln_synth::SynthConfig>(m["config"].clone()).ok());
    if current.as_ref() != Some(&synth) {
        println!(
            "== generating the synthetic world in {}",
            args.data.display()
        );
        if manifest.is_file() {
            // an older synthetic world (other generator settings): replace it
            std::fs::remove_dir_all(&args.data)
                .with_context(|| format!("removing the old world in {}", args.data.display()))?;
        }
        obvln_synth::generate(&synth, &args.data)?;
    }
    // one child process per setting, side by side: flex keeps one core busy per run, and the
    // runs share nothing (each seeds its own device RNG, which is process-global)
    let exe = std::env::current_exe().context("locating the xtask executable")?;
    let mut children = Vec::new();
    for c in &args.configs {
        let cfg = demo_config(c, &args.data, args.device.as_deref(), args.iterations)?;
        let dir = cfg.run_dir();
        if dir.exists() {
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("removing old {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir).with_context(|| format!("{}", dir.display()))?;
        let log = dir.join("demo.log");
        let out = std::fs::File::create(&log).with_context(|| format!("{}", log.display()))?;
        let mut cmd = std::process::Command::new(&exe);
        cmd.arg("demo-run")
            .arg("--config")
            .arg(c)
            .arg("--data")
            .arg(&args.data);
        if let Some(d) = &args.device {
            cmd.arg("--device").arg(d);
        }
        if let Some(n) = args.iterations {
            cmd.arg("--iterations").arg(n.to_string());
        }
        cmd.stdout(out.try_clone()?).stderr(out);
        println!(
            "== training and evaluating {} ({}, {} iterations, {}; log: {})",
            cfg.name,
            c.display(),
            cfg.train.iterations,
            cfg.device,
            log.display()
        );
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", exe.display()))?;
        children.push((cfg, dir, log, child));
    }
    // one progress bar per run, fed from the iterations its metrics.jsonl has logged
    let bars = indicatif::MultiProgress::new();
    let mut waiting: Vec<_> = children
        .iter()
        .map(|(cfg, ..)| {
            let pb = bars.add(obvln_io::progress_bar(cfg.train.iterations, &cfg.name));
            pb.enable_steady_tick(std::time::Duration::from_secs(1));
            Some(pb)
        })
        .collect();
    let mut statuses: Vec<Option<std::process::ExitStatus>> = vec![None; children.len()];
    while statuses.iter().any(Option::is_none) {
        for (k, (cfg, dir, _, child)) in children.iter_mut().enumerate() {
            if statuses[k].is_some() {
                continue;
            }
            if let Some(pb) = &waiting[k] {
                let done = last_logged_iteration(&dir.join("metrics.jsonl"));
                pb.set_position(done);
                if done >= cfg.train.iterations {
                    pb.set_message(format!("{} eval", cfg.name));
                }
            }
            if let Some(st) = child.try_wait().context("waiting for a demo run")? {
                statuses[k] = Some(st);
                if let Some(pb) = waiting[k].take() {
                    pb.finish();
                }
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    let mut failed = Vec::new();
    for ((cfg, dir, log, _), status) in children.into_iter().zip(statuses) {
        let status = status.context("a demo run was not waited for")?;
        if !status.success() {
            failed.push(format!("{} ({status}; see {})", cfg.name, log.display()));
            continue;
        }
        let res: BTreeMap<String, SetMetrics> = obvln_io::read_json(&dir.join("eval.json"))?;
        println!("   {} done", cfg.name);
        rows.push((cfg.name.clone(), res));
        runs.push((cfg.name.clone(), dir));
    }
    if !failed.is_empty() {
        bail!("demo runs failed: {}", failed.join(", "));
    }
    if let Some(c) = args.configs.first() {
        let mut cfg = demo_config(c, &args.data, args.device.as_deref(), args.iterations)?;
        cfg.data.eval_splits = vec!["val_seen".into(), "val_unseen".into()];
        let data = train::data::load(&cfg, false)?;
        let res = train::eval::evaluate_random_walk(&data, &cfg, cfg.seed)?;
        rows.insert(0, ("random walk".to_string(), res));
    }
    println!("== results (best average val_unseen SPL checkpoint of each run)");
    report(&rows, Some(&args.json), args.json.parent(), &runs)?;
    println!("demo finished in {:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// A demo config with the demo's overrides (data root, device, iterations), validated.
fn demo_config(
    c: &std::path::Path,
    data: &std::path::Path,
    device: Option<&str>,
    iterations: Option<u64>,
) -> Result<Config> {
    let mut cfg = Config::load(c)?;
    cfg.data.root = data.display().to_string();
    if let Some(d) = device {
        cfg.device = d.to_string();
    }
    if let Some(n) = iterations {
        cfg.train.iterations = n;
        cfg.train.eval_interval = cfg.train.eval_interval.min(n.max(1));
    }
    cfg.validate(c)?;
    Ok(cfg)
}

/// `xtask demo-run` (started by `demo`, one per setting): trains one config, then evaluates
/// its best checkpoint on val_seen and val_unseen into `<run>/eval.json`.
#[derive(Args)]
pub struct DemoRunArgs {
    #[arg(long)]
    pub config: PathBuf,
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub device: Option<String>,
    #[arg(long)]
    pub iterations: Option<u64>,
}

pub fn run_demo_one(a: DemoRunArgs) -> Result<()> {
    let cfg = demo_config(&a.config, &a.data, a.device.as_deref(), a.iterations)?;
    let t = std::time::Instant::now();
    train::run(&cfg, &train::RunOptions::default())?;
    println!("{} trained in {:.0} s", cfg.name, t.elapsed().as_secs_f64());
    let dir = cfg.run_dir();
    run(EvalArgs {
        run: vec![dir.clone()],
        checkpoint: None,
        config: None,
        splits: vec!["val_seen".into(), "val_unseen".into()],
        json: Some(dir.join("eval.json")),
        plots: Some(dir.clone()),
        device: a.device,
        max_episodes: 0,
        random_walk: false,
    })?;
    println!("{} done in {:.0} s", cfg.name, t.elapsed().as_secs_f64());
    Ok(())
}

/// The highest `iter` of a training line in `metrics.jsonl` (0 while there is none).
fn last_logged_iteration(metrics: &std::path::Path) -> u64 {
    std::fs::read_to_string(metrics)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("loss").is_some())
        .filter_map(|v| v["iter"].as_u64())
        .max()
        .unwrap_or(0)
}
