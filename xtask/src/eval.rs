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
    /// `[LABEL=]PATH[@CONFIG]`, repeatable: each labelled entry is one row of the table and one
    /// line of the SR-vs-blocked-edges plot. PATH is a run directory, a checkpoint directory or
    /// an official `.pt`/`.safetensors` file (DUET or HAMT); its config is CONFIG, else
    /// --config, else the one the run or checkpoint directory holds. Unlabelled with --run:
    /// the checkpoint name inside the runs (default: best_avg_val_unseen, else latest).
    #[arg(long, value_name = "[LABEL=]PATH[@CONFIG]")]
    pub checkpoint: Vec<CheckpointArg>,
    /// Config for --checkpoint entries without their own (path, or a name in configs/).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Splits to evaluate (default: the config's data.eval_splits).
    #[arg(long, value_delimiter = ',')]
    pub splits: Vec<String>,
    /// Write the metrics as JSON: `{"<split>/<set>": {TL, NE, SR, SPL, OSR, nDTW, episodes}}`
    /// (with several runs: `{"<run>": {...}}`).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Directory for PNG plots (SR vs blocked edges; training curves). Default: the first
    /// run's directory, else the current directory.
    #[arg(long)]
    pub plots: Option<PathBuf>,
    /// Write leaderboard submissions to this directory: per split `submit_<split>.json` (R2R,
    /// `instr_id` `{path_id}_{k}`) and `submit_<split>_block<x>.json` (R2R-UNO copies,
    /// `{path_id}_{k}_{x}_{j}`), each
    /// `[{"instr_id", "trajectory": [[vp, heading, elevation], ...]}]`
    /// (with several rows: one subdirectory per label). Splits without ground truth (R2R test)
    /// are rolled out and written without metrics. Evaluates every episode unless
    /// --max-episodes is given.
    #[arg(long)]
    pub submit: Option<PathBuf>,
    /// Override the device (cpu, tch-cpu, tch-cuda:N).
    #[arg(long)]
    pub device: Option<DeviceSpec>,
    /// Evaluate at most this many episodes per split/set (0 = config value).
    #[arg(long, default_value_t = 0)]
    pub max_episodes: usize,
    /// Episodes per evaluation batch (default: the config's `train.eval_batch_size`, else
    /// 4 × `train.batch_size`).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Add a first row: the random-walk baseline (as many random moves as the instruction's
    /// path has hops) on the same episodes.
    #[arg(long)]
    pub random_walk: bool,
}

/// One `--checkpoint [LABEL=]PATH[@CONFIG]`.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointArg {
    pub label: Option<String>,
    pub path: PathBuf,
    pub config: Option<PathBuf>,
}

impl std::str::FromStr for CheckpointArg {
    type Err = String;
    /// `LABEL=` only when LABEL has no path separator (so `dir/a=b.pt` stays a path);
    /// `@CONFIG` after the last `@`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (label, rest) = match s.split_once('=') {
            Some((l, r)) if !l.contains(['/', '\\']) => {
                if l.is_empty() {
                    return Err(format!("{s:?}: empty label before '='"));
                }
                (Some(l.to_string()), r)
            }
            _ => (None, s),
        };
        let (path, config) = match rest.rsplit_once('@') {
            Some((p, c)) if !c.is_empty() => (p, Some(PathBuf::from(c))),
            Some(_) => return Err(format!("{s:?}: empty config after '@'")),
            None => (rest, None),
        };
        if path.is_empty() {
            return Err(format!("{s:?}: empty path"));
        }
        Ok(CheckpointArg {
            label,
            path: PathBuf::from(path),
            config,
        })
    }
}

/// One thing to evaluate: a label, its config and the weights.
struct Target {
    label: String,
    cfg: Config,
    weights: PathBuf,
    run_dir: Option<PathBuf>,
}

fn load_config(arg: &Path) -> Result<Config> {
    let file = train::config::resolve_config(arg, &train::config::config_dirs())?;
    Ok(Config::load(&file)?)
}

fn run_target(run: &Path, checkpoint: Option<&Path>, label: Option<&str>) -> Result<Target> {
    let cfg_file = run.join("config.toml");
    let cfg = Config::load(&cfg_file).with_context(|| format!("run {}", run.display()))?;
    let ck = train::checkpoint::run_checkpoint(run, checkpoint)?;
    Ok(Target {
        label: label.map(str::to_string).unwrap_or_else(|| {
            run.file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default()
        }),
        cfg,
        weights: ck.join(train::checkpoint::MODEL_FILE),
        run_dir: Some(run.to_path_buf()),
    })
}

/// A labelled entry (or the one unlabelled entry without --run): a run directory, a
/// checkpoint directory or a weights file.
fn checkpoint_target(c: &CheckpointArg, default_config: Option<&Path>) -> Result<Target> {
    let config = c.config.as_deref().or(default_config);
    let is_run = c.path.join(train::checkpoint::CONFIG_FILE).is_file()
        && c.path.join("checkpoints").is_dir();
    if is_run && config.is_none() {
        return run_target(&c.path, None, c.label.as_deref());
    }
    let weights = if c.path.is_dir() {
        let w = c.path.join(train::checkpoint::MODEL_FILE);
        if w.is_file() {
            w
        } else {
            train::checkpoint::run_checkpoint(&c.path, None)?.join(train::checkpoint::MODEL_FILE)
        }
    } else if c.path.is_file() {
        c.path.clone()
    } else {
        bail!(
            "--checkpoint {}: no such file or directory",
            c.path.display()
        );
    };
    let cfg = match config {
        Some(f) => load_config(f).with_context(|| format!("--checkpoint {}", c.path.display()))?,
        None => {
            // a checkpoint directory holds the config of its run
            let own = weights.with_file_name(train::checkpoint::CONFIG_FILE);
            if !own.is_file() {
                bail!(
                    "--checkpoint {}: give its config (`{}@CONFIG` or --config F)",
                    c.path.display(),
                    c.path.display()
                );
            }
            Config::load(&own)?
        }
    };
    Ok(Target {
        label: c.label.clone().unwrap_or_else(|| cfg.name.clone()),
        cfg,
        weights,
        run_dir: is_run.then(|| c.path.clone()),
    })
}

fn resolve(args: &EvalArgs) -> Result<Vec<Target>> {
    let (labelled, unlabelled): (Vec<&CheckpointArg>, Vec<&CheckpointArg>) =
        args.checkpoint.iter().partition(|c| c.label.is_some());
    let mut out = Vec::new();
    if !args.run.is_empty() {
        // the former usage: --run R [--checkpoint NAME] picks a checkpoint inside each run
        if unlabelled.len() > 1 {
            bail!("with --run, give at most one unlabelled --checkpoint (the checkpoint name)");
        }
        let name = unlabelled.first().map(|c| c.path.as_path());
        for run in &args.run {
            out.push(
                run_target(run, name, None).with_context(|| format!("--run {}", run.display()))?,
            );
        }
    } else {
        for c in &unlabelled {
            out.push(checkpoint_target(c, args.config.as_deref())?);
        }
    }
    for c in labelled {
        out.push(checkpoint_target(c, args.config.as_deref())?);
    }
    if out.is_empty() {
        bail!(
            "give --run DIR, or --checkpoint [LABEL=]PATH[@CONFIG] (with --config F for a weights file)"
        );
    }
    let mut labels = std::collections::BTreeSet::new();
    for t in &out {
        if !labels.insert(t.label.as_str()) {
            bail!(
                "two rows are labelled {:?}: give each --checkpoint its own LABEL=",
                t.label
            );
        }
    }
    Ok(out)
}

/// Evaluates one target; the model is built as in training ([`train::build_model`]).
fn eval_target(t: &mut Target, args: &EvalArgs) -> Result<train::eval::Evaluation> {
    if !args.splits.is_empty() {
        t.cfg.data.eval_splits = args.splits.clone();
    }
    if let Some(d) = &args.device {
        t.cfg.device = *d;
    }
    if let Some(b) = args.batch {
        anyhow::ensure!(b > 0, "--batch: must be ≥ 1");
        t.cfg.train.eval_batch_size = Some(b);
    }
    // the weights come from `t.weights`: the pretrained start of training is not needed
    t.cfg.model.checkpoint.clear();
    t.cfg.model.require_checkpoint = false;
    if args.max_episodes > 0 {
        t.cfg.data.max_eval_episodes = args.max_episodes;
    } else if args.submit.is_some() {
        // a submission holds every instruction
        t.cfg.data.max_eval_episodes = 0;
    }
    let data = train::data::load(&t.cfg, false)
        .with_context(|| format!("{}: loading the data", t.label))?;
    let device = t.cfg.device.device()?;
    let mcfg = train::model_config(&t.cfg, data.vocab_size, data.features.dim());
    let weights = train::Weights::File {
        path: &t.weights,
        strict: false,
    };
    let model = train::build_model(&t.cfg, &mcfg, &device, weights)
        .with_context(|| format!("{}: {}", t.label, t.weights.display()))?;
    let started = std::time::Instant::now();
    let ev = train::eval::evaluate_with_predictions(&model, &data, &t.cfg, &device, true)?;
    let seconds = started.elapsed().as_secs_f64();
    let episodes: usize = ev.predictions.values().map(Vec::len).sum();
    println!(
        "{}: {episodes} episodes in {seconds:.1} s ({:.1} episodes/s, batch {}, {})",
        t.label,
        episodes as f64 / seconds.max(f64::MIN_POSITIVE),
        t.cfg.train.eval_batch(),
        t.cfg.device
    );
    Ok(ev)
}

/// Writes one file per split and set into `dir` (atomically; see [`EvalArgs::submit`]).
fn write_submission(dir: &Path, predictions: &train::eval::Predictions) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
    for (key, preds) in predictions {
        let f = dir.join(train::eval::submission_file_name(key));
        obvln_io::atomic_write_json(&f, preds, Some(4))?;
        println!(
            "submission {key}: {} entries -> {}",
            preds.len(),
            f.display()
        );
    }
    Ok(())
}

pub fn run(args: EvalArgs) -> Result<()> {
    run_table(&args).map(|_| ())
}

/// [`run`], returning the printed table.
pub fn run_table(args: &EvalArgs) -> Result<String> {
    let mut targets = resolve(args)?;
    let mut rows = Vec::new();
    let several = targets.len() > 1;
    for t in &mut targets {
        let ev = eval_target(t, args)?;
        let unscored: Vec<String> = ev
            .predictions
            .iter()
            .filter(|(k, _)| !ev.results.contains_key(*k))
            .map(|(k, p)| format!("{k} ({} episodes)", p.len()))
            .collect();
        if !unscored.is_empty() {
            println!(
                "{}: no ground truth, not scored: {}",
                t.label,
                unscored.join(", ")
            );
        }
        if let Some(dir) = &args.submit {
            let dir = if several {
                dir.join(&t.label)
            } else {
                dir.clone()
            };
            write_submission(&dir, &ev.predictions)?;
        }
        rows.push((t.label.clone(), ev.results));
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
        .or_else(|| runs.first().map(|r| r.1.clone()))
        .unwrap_or_else(|| PathBuf::from("."));
    report(&rows, args.json.as_deref(), Some(&plot_dir), &runs)
}

/// Prints the table, writes the JSON (one row: its metrics; several: keyed by row label) and
/// the plots (SR vs blocked edges; training curves of every run with a metrics.jsonl).
pub fn report(
    rows: &[(String, Results)],
    json: Option<&Path>,
    plot_dir: Option<&Path>,
    runs: &[(String, PathBuf)],
) -> Result<String> {
    let table = train::eval::format_table(rows);
    println!("{table}");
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
        std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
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
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoint_args_parse() {
        let p = |s: &str| s.parse::<CheckpointArg>();
        let c = |l: Option<&str>, path: &str, cfg: Option<&str>| CheckpointArg {
            label: l.map(str::to_string),
            path: PathBuf::from(path),
            config: cfg.map(PathBuf::from),
        };
        assert_eq!(p("best_x").unwrap(), c(None, "best_x", None));
        assert_eq!(
            p("DUET=ck/duet.pt@configs/duet_basic.toml").unwrap(),
            c(Some("DUET"), "ck/duet.pt", Some("configs/duet_basic.toml"))
        );
        assert_eq!(p("ours=runs/a").unwrap(), c(Some("ours"), "runs/a", None));
        // '=' inside a path is not a label
        assert_eq!(p("dir/a=b.pt").unwrap(), c(None, "dir/a=b.pt", None));
        for bad in ["=x.pt", "a=", "a=x.pt@", ""] {
            assert!(p(bad).is_err(), "{bad}");
        }
    }

    /// `R2R_test.json` as R2R ships it: val_unseen with every path cut to its start, no
    /// `distance`, new path ids. Returns the number of instructions.
    fn write_test_split(root: &Path) -> usize {
        let r2r = root.join("R2R");
        let src = ["R2R_val_unseen_enc.json", "R2R_val_unseen.json"]
            .iter()
            .map(|n| r2r.join(n))
            .find(|p| p.is_file())
            .unwrap();
        let mut items: Vec<serde_json::Value> =
            serde_json::from_str(&std::fs::read_to_string(src).unwrap()).unwrap();
        let mut n = 0;
        for it in &mut items {
            let o = it.as_object_mut().unwrap();
            let pid = o["path_id"].as_u64().unwrap() + 100_000;
            o.insert("path_id".into(), pid.into());
            let start = o["path"][0].clone();
            o.insert("path".into(), serde_json::json!([start]));
            o.remove("distance");
            n += o["instructions"].as_array().unwrap().len();
        }
        std::fs::write(
            r2r.join("R2R_test.json"),
            serde_json::to_string(&items).unwrap(),
        )
        .unwrap();
        n
    }

    fn config_text(name: &str, root: &Path, runs: &Path, seed: u64) -> String {
        format!(
            "name = \"{name}\"\nruns_dir = \"{}\"\nseed = {seed}\n[data]\nroot = \"{}\"\n\
             train_blocks = [1]\neval_blocks = [1, 2]\neval_splits = [\"val_unseen\"]\n\
             max_instr_len = 40\n[model]\npreset = \"tiny\"\n[model.duet]\nhidden_size = 32\n\
             intermediate_size = 64\n[agent]\nmax_action_len = 5\n[train]\niterations = 2\n\
             batch_size = 2\neval_interval = 2\nlog_every = 1\n[optim]\nlr = 1e-3\n",
            runs.display(),
            root.display()
        )
    }

    fn args() -> EvalArgs {
        EvalArgs {
            run: Vec::new(),
            checkpoint: Vec::new(),
            config: None,
            splits: vec!["val_unseen".into(), "test".into()],
            json: None,
            plots: None,
            submit: None,
            device: None,
            max_episodes: 0,
            batch: None,
            random_walk: false,
        }
    }

    /// Two models (a trained run, and a seeded init exported in the official layout with its
    /// config) in one table, one plot and one submission directory each; a split without ground
    /// truth is written and not scored.
    #[test]
    fn several_checkpoints_one_table_plot_and_submissions() {
        let tmp = tempfile::tempdir().unwrap();
        let root = tmp.path().join("synthetic");
        obvln_synth::generate(&obvln_synth::SynthConfig::small(3), &root).unwrap();
        let n_test = write_test_split(&root);
        let runs = tmp.path().join("runs");

        let trained = Config::from_toml(
            &config_text("trained", &root, &runs, 1),
            Path::new("a.toml"),
        )
        .unwrap();
        train::run(&trained, &train::RunOptions::default()).unwrap();

        let init_toml = tmp.path().join("init.toml");
        std::fs::write(&init_toml, config_text("init", &root, &runs, 2)).unwrap();
        let init_cfg = Config::load(&init_toml).unwrap();
        let data = train::data::load(&init_cfg, false).unwrap();
        let device = init_cfg.device.device().unwrap();
        let mcfg = train::model_config(&init_cfg, data.vocab_size, data.features.dim());
        let model = train::build_model(&init_cfg, &mcfg, &device, train::Weights::Config).unwrap();
        let weights = tmp.path().join("init.safetensors");
        model.export_official(&weights).unwrap();
        // a config made for training from a pretrained file that is not here: evaluating other
        // weights does not need it
        let text = std::fs::read_to_string(&init_toml).unwrap().replace(
            "[model]\n",
            "[model]\ncheckpoint = \"missing/model_step_82500.pt\"\nrequire_checkpoint = true\n",
        );
        std::fs::write(&init_toml, text).unwrap();

        let out = tmp.path().join("out");
        let mut a = args();
        a.checkpoint = vec![
            format!("trained={}", trained.run_dir().display())
                .parse()
                .unwrap(),
            format!("init={}@{}", weights.display(), init_toml.display())
                .parse()
                .unwrap(),
        ];
        a.json = Some(out.join("metrics.json"));
        a.plots = Some(out.join("plots"));
        a.submit = Some(out.join("submit"));
        let table = run_table(&a).unwrap();

        // one table: a row per model for val_unseen (the test split has no ground truth)
        let rows: Vec<&str> = table.lines().skip(2).collect();
        assert_eq!(rows.len(), 2, "{table}");
        assert!(
            rows[0].starts_with("trained") && rows[0].contains("val_unseen"),
            "{table}"
        );
        assert!(
            rows[1].starts_with("init") && rows[1].contains("val_unseen"),
            "{table}"
        );
        assert!(!table.contains("test"), "{table}");
        let json: BTreeMap<String, Results> =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap())
                .unwrap();
        assert_eq!(json.keys().collect::<Vec<_>>(), ["init", "trained"]);
        for r in json.values() {
            let keys: Vec<String> = r.keys().map(|k| k.to_string()).collect();
            assert_eq!(
                keys,
                ["val_unseen/block1", "val_unseen/block2", "val_unseen/r2r"]
            );
        }
        // one plot over both, and the trained run's curves
        for png in ["sr_vs_blocked_edges.png", "curves_trained.png"] {
            let bytes = std::fs::read(out.join("plots").join(png)).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{png}");
        }
        // submissions: per label, per split and set; as many entries as episodes
        for label in ["trained", "init"] {
            let dir = out.join("submit").join(label);
            let read = |f: &str| -> Vec<serde_json::Value> {
                serde_json::from_str(&std::fs::read_to_string(dir.join(f)).unwrap()).unwrap()
            };
            let test = read("submit_test.json");
            assert_eq!(test.len(), n_test);
            for e in &test {
                let id = e["instr_id"].as_str().unwrap();
                assert_eq!(id.split('_').count(), 2, "{id}");
                let traj = e["trajectory"].as_array().unwrap();
                assert!(!traj.is_empty());
                for step in traj {
                    let s = step.as_array().unwrap();
                    assert!(s.len() == 3 && s[0].is_string() && s[1].is_f64() && s[2].is_f64());
                }
            }
            for (f, key) in [
                ("submit_val_unseen.json", "val_unseen/r2r"),
                ("submit_val_unseen_block1.json", "val_unseen/block1"),
                ("submit_val_unseen_block2.json", "val_unseen/block2"),
            ] {
                let entries = read(f);
                let key: train::ResultKey = key.parse().unwrap();
                assert_eq!(entries.len(), json[label][&key].episodes, "{label} {f}");
            }
        }

        // the former single usage still works: --run with its checkpoint name
        let mut single = args();
        single.splits = vec!["val_unseen".into()];
        single.run = vec![trained.run_dir()];
        single.checkpoint = vec!["latest".parse().unwrap()];
        single.plots = Some(out.join("single"));
        let table = run_table(&single).unwrap();
        assert_eq!(table.lines().skip(2).count(), 1, "{table}");
        assert!(out.join("single").join("sr_vs_blocked_edges.png").is_file());
    }
}
