//! `cargo xtask demo`: the synthetic world, training Basic and +ObVLN for a tiny DUET and a tiny
//! HAMT side by side (one `xtask demo-run` child process each), evaluation, the Table 2 layout.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use train::{Config, DeviceSpec, Results};

use crate::eval::EvalArgs;

/// `cargo xtask demo`: synthetic world → train Basic and +ObVLN (tiny DUET, tiny HAMT) → evaluate
/// → table.
#[derive(Args)]
pub struct DemoArgs {
    /// Synthetic data root (generated if absent).
    #[arg(long, default_value = "data/synthetic")]
    pub data: PathBuf,
    /// Training configs, one per setting (row of the table).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "configs/demo.toml,configs/demo_obvln.toml,configs/demo_hamt.toml,configs/demo_hamt_obvln.toml"
    )]
    pub configs: Vec<PathBuf>,
    /// Override the device of every config (cpu, tch-cpu, tch-cuda:N).
    #[arg(long)]
    pub device: Option<DeviceSpec>,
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
        let cfg = demo_config(c, &args.data, args.device, args.iterations)?;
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
            cmd.arg("--device").arg(d.to_string());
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
        let res: Results = obvln_io::read_json(&dir.join("eval.json"))?;
        println!("   {} done", cfg.name);
        rows.push((cfg.name.clone(), res));
        runs.push((cfg.name.clone(), dir));
    }
    if !failed.is_empty() {
        bail!("demo runs failed: {}", failed.join(", "));
    }
    if let Some(c) = args.configs.first() {
        let mut cfg = demo_config(c, &args.data, args.device, args.iterations)?;
        cfg.data.eval_splits = vec!["val_seen".into(), "val_unseen".into()];
        let data = train::data::load(&cfg, false)?;
        let res = train::eval::evaluate_random_walk(&data, &cfg, cfg.seed)?;
        rows.insert(0, ("random walk".to_string(), res));
    }
    println!("== results (best average val_unseen SPL checkpoint of each run)");
    crate::eval::report(&rows, Some(&args.json), args.json.parent(), &runs)?;
    println!("demo finished in {:.0} s", t0.elapsed().as_secs_f64());
    Ok(())
}

/// A demo config with the demo's overrides (data root, device, iterations), validated.
fn demo_config(
    c: &Path,
    data: &Path,
    device: Option<DeviceSpec>,
    iterations: Option<u64>,
) -> Result<Config> {
    let mut cfg = Config::load(c)?;
    cfg.data.root = data.display().to_string();
    if let Some(d) = device {
        cfg.device = d;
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
    pub device: Option<DeviceSpec>,
    #[arg(long)]
    pub iterations: Option<u64>,
}

pub fn run_demo_one(a: DemoRunArgs) -> Result<()> {
    let cfg = demo_config(&a.config, &a.data, a.device, a.iterations)?;
    let t = std::time::Instant::now();
    train::run(&cfg, &train::RunOptions::default())?;
    println!("{} trained in {:.0} s", cfg.name, t.elapsed().as_secs_f64());
    let dir = cfg.run_dir();
    crate::eval::run(EvalArgs {
        run: vec![dir.clone()],
        checkpoint: Vec::new(),
        config: None,
        splits: vec!["val_seen".into(), "val_unseen".into()],
        json: Some(dir.join("eval.json")),
        plots: Some(dir.clone()),
        submit: None,
        device: a.device,
        max_episodes: 0,
        batch: None,
        random_walk: false,
    })?;
    println!("{} done in {:.0} s", cfg.name, t.elapsed().as_secs_f64());
    Ok(())
}

/// The highest `iter` of a training line in `metrics.jsonl` (0 while there is none).
fn last_logged_iteration(metrics: &Path) -> u64 {
    std::fs::read_to_string(metrics)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("loss").is_some())
        .filter_map(|v| v["iter"].as_u64())
        .max()
        .unwrap_or(0)
}
