//! Evaluation: greedy rollouts on every split and set, DUET metrics on the (obstructed) graph
//! against `detailed_path` (https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/env.py
//! `_eval_item`), results keyed by [`ResultKey`].

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use crate::navigator::Navigator;
use burn::tensor::Device;
use obvln_agent::Feedback;
use obvln_env::NavEnv;
use obvln_metrics::{Aggregate, EpisodeMetrics, episode_metrics_segments};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::data::Data;
use crate::error::{Result, TrainError};

/// Serde as the `Display` string, parsed back with `FromStr` (also as JSON map keys).
macro_rules! serde_as_string {
    ($t:ty) => {
        impl serde::Serialize for $t {
            fn serialize<S: serde::Serializer>(
                &self,
                s: S,
            ) -> std::result::Result<S::Ok, S::Error> {
                s.collect_str(self)
            }
        }
        impl<'de> serde::Deserialize<'de> for $t {
            fn deserialize<D: serde::Deserializer<'de>>(
                d: D,
            ) -> std::result::Result<Self, D::Error> {
                let s = String::deserialize(d)?;
                s.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}
pub(crate) use serde_as_string;

/// An evaluation set of a split: the unobstructed R2R episodes or R2R-UNO Block-x (episodes
/// with x blocked edges). Written `r2r`, `block1`, …; ordered as those strings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EvalSet {
    R2r,
    Block(usize),
}

impl fmt::Display for EvalSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EvalSet::R2r => f.write_str("r2r"),
            EvalSet::Block(x) => write!(f, "block{x}"),
        }
    }
}

impl FromStr for EvalSet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "r2r" {
            return Ok(EvalSet::R2r);
        }
        match s.strip_prefix("block").map(str::parse::<usize>) {
            Some(Ok(x)) if x >= 1 && s == format!("block{x}") => Ok(EvalSet::Block(x)),
            _ => Err(format!(
                "{s:?}: expected an evaluation set \"r2r\" or \"block<x>\" (x ≥ 1)"
            )),
        }
    }
}

impl Ord for EvalSet {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.to_string().cmp(&other.to_string())
    }
}

impl PartialOrd for EvalSet {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// The key of one evaluation result: a split (`val_unseen`) and a set. Written
/// `"<split>/<set>"` (`val_unseen/block1`) in logs, `metrics.jsonl` and the JSON results, and
/// ordered as that string, so maps of results serialise as they always have.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ResultKey {
    pub split: String,
    pub set: EvalSet,
}

impl ResultKey {
    pub fn new(split: impl Into<String>, set: EvalSet) -> Self {
        Self {
            split: split.into(),
            set,
        }
    }
}

impl fmt::Display for ResultKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.split, self.set)
    }
}

impl FromStr for ResultKey {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (split, set) = s
            .rsplit_once('/')
            .ok_or_else(|| format!("{s:?}: expected \"<split>/<set>\""))?;
        Ok(ResultKey::new(split, set.parse()?))
    }
}

impl Ord for ResultKey {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.to_string().cmp(&other.to_string())
    }
}

impl PartialOrd for ResultKey {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

serde_as_string!(ResultKey);

/// The metrics of every evaluated split and set.
pub type Results = BTreeMap<ResultKey, SetMetrics>;

/// The split plots show: `val_unseen` if present, else the first.
pub fn main_split(res: &Results) -> Option<&str> {
    let mut splits = res.keys().map(|k| k.split.as_str());
    let first = splits.clone().next();
    splits.find(|s| *s == "val_unseen").or(first)
}

/// The reported numbers of one split/set (SR, SPL, OSR, nDTW in percent).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SetMetrics {
    #[serde(rename = "TL")]
    pub tl: f64,
    #[serde(rename = "NE")]
    pub ne: f64,
    #[serde(rename = "SR")]
    pub sr: f64,
    #[serde(rename = "SPL")]
    pub spl: f64,
    #[serde(rename = "OSR")]
    pub osr: f64,
    #[serde(rename = "nDTW")]
    pub ndtw: f64,
    pub episodes: usize,
}

impl From<Aggregate> for SetMetrics {
    fn from(a: Aggregate) -> Self {
        Self {
            tl: a.lengths,
            ne: a.nav_error,
            sr: a.sr,
            spl: a.spl,
            osr: a.oracle_sr,
            ndtw: a.ndtw,
            episodes: a.episodes,
        }
    }
}

/// One step of a trajectory as the R2R leaderboard takes it: `[viewpoint, heading, elevation]`
/// (radians), serialised as that JSON array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryStep(pub String, pub f64, pub f64);

/// One entry of a submission file:
/// `{"instr_id": …, "trajectory": [[vp, heading, elevation], …]}` (`get_results` of
/// https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_base.py, whose
/// trajectory records `(viewpointId, heading, elevation)` per step in `agent_cmt.py`; DUET's
/// `agent_base.py` at 93e8b23 writes the same key with the walked segments of viewpoints only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prediction {
    pub instr_id: String,
    pub trajectory: Vec<TrajectoryStep>,
}

/// The predictions of every evaluated split and set, in episode order.
pub type Predictions = BTreeMap<ResultKey, Vec<Prediction>>;

/// Metrics (splits with ground truth only) and the predicted trajectories (every split).
#[derive(Debug, Clone, Default)]
pub struct Evaluation {
    pub results: Results,
    pub predictions: Predictions,
}

/// One evaluated episode: its id, the trajectory with the agent's angles, and its metrics
/// (`None` without ground truth).
#[derive(Debug, Clone)]
pub struct EpisodeOutcome {
    pub instr_id: String,
    pub trajectory: Vec<TrajectoryStep>,
    pub metrics: Option<EpisodeMetrics>,
}

/// The trajectory of item `i` of `env` with the heading and elevation the agent faces at each
/// node: the start faces the snapped annotation heading at elevation 0 (as `reset` places it);
/// every later node the view in which its predecessor sees it, which is where DUET's
/// `make_equiv_action` re-places the agent after a move
/// (https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py:
/// `heading = (viewidx % 12) * 30°`, `elevation = (viewidx // 12 - 1) * 30°`) and what HAMT's
/// simulator state holds after turning towards a candidate and stepping to it. Nodes passed
/// through on a multi-hop move get the same rule; a repeated node keeps the previous angles.
pub fn trajectory_steps(env: &NavEnv, i: usize) -> Result<Vec<TrajectoryStep>> {
    let ep = env.episode(i)?;
    let nodes = env.trajectory(i)?;
    let mut view = obvln_env::start_view_index(ep.heading);
    let mut out = Vec::with_capacity(nodes.len());
    for (j, vp) in nodes.iter().enumerate() {
        if j > 0
            && let Some(v) = env.candidate_view(&ep.scan, &nodes[j - 1], vp)?
        {
            view = v;
        }
        out.push(TrajectoryStep(
            vp.clone(),
            obvln_env::view_heading(view),
            obvln_env::view_elevation(view),
        ));
    }
    Ok(out)
}

/// Greedy rollouts (no dropout) of a list of episodes in batches of `train.eval_batch()`: the
/// trajectories, and the metrics when `with_metrics` (episodes with ground truth).
pub fn run_outcomes(
    model: &Navigator,
    data: &Data,
    cfg: &Config,
    device: &Device,
    episodes: &[obvln_env::Episode],
    with_metrics: bool,
    progress: bool,
) -> Result<Vec<EpisodeOutcome>> {
    let mut env = NavEnv::new(
        data.world.clone(),
        data.features.clone(),
        data.inpaint.clone(),
        crate::env_config(cfg, false),
    );
    let agent = crate::agent_config(cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut out = Vec::with_capacity(episodes.len());
    let pb = if progress {
        obvln_io::progress_bar(episodes.len() as u64, "eval")
    } else {
        indicatif::ProgressBar::hidden()
    };
    for chunk in episodes.chunks(cfg.train.eval_batch()) {
        let r = obvln_vlnbert::autocast(cfg.train.precision, || {
            model.rollout(
                &agent,
                &mut env,
                chunk.to_vec(),
                Feedback::Argmax,
                false,
                false,
                &mut rng,
                device,
            )
        })?;
        for (i, segs) in r.paths.iter().enumerate() {
            let ep = &chunk[i];
            let metrics = if with_metrics {
                let d = |a: &String, b: &String| env.distance(i, a, b).unwrap_or(f64::INFINITY);
                Some(
                    episode_metrics_segments(segs, &ep.gt_path, &d).map_err(|source| {
                        TrainError::Metrics {
                            what: format!("episode {}", ep.instr_id),
                            source,
                        }
                    })?,
                )
            } else {
                None
            };
            out.push(EpisodeOutcome {
                instr_id: ep.instr_id.clone(),
                trajectory: trajectory_steps(&env, i)?,
                metrics,
            });
        }
        pb.inc(chunk.len() as u64);
    }
    pb.finish_and_clear();
    Ok(out)
}

/// Per-episode metrics of a list of episodes (greedy, no dropout), in batches of `batch`.
pub fn run_episodes(
    model: &Navigator,
    data: &Data,
    cfg: &Config,
    device: &Device,
    episodes: &[obvln_env::Episode],
    progress: bool,
) -> Result<Vec<(String, EpisodeMetrics)>> {
    Ok(
        run_outcomes(model, data, cfg, device, episodes, true, progress)?
            .into_iter()
            .filter_map(|o| o.metrics.map(|m| (o.instr_id, m)))
            .collect(),
    )
}

/// The random-walk baseline of one list of episodes: from the start, as many uniformly random
/// moves to a visible (not blocked) candidate as the instruction's path has hops, then stop.
/// Seeded per episode, so the numbers do not depend on the batch layout. Returns, per episode,
/// its id, the trajectory and its metrics.
pub fn random_walk_episodes(
    data: &Data,
    cfg: &Config,
    episodes: &[obvln_env::Episode],
    seed: u64,
) -> Result<Vec<(String, Vec<String>, EpisodeMetrics)>> {
    use rand::Rng;
    let mut env = NavEnv::new(
        data.world.clone(),
        data.features.clone(),
        data.inpaint.clone(),
        crate::env_config(cfg, false),
    );
    let mut out = Vec::with_capacity(episodes.len());
    for (k, ep) in episodes.iter().enumerate() {
        env.reset(vec![ep.clone()])?;
        let mut rng = ChaCha8Rng::seed_from_u64(crate::mix(seed, k as u64, 3));
        for _ in 1..ep.r2r_path.len().max(1) {
            let obs = env.observation(0)?;
            if obs.candidates.is_empty() {
                break;
            }
            let c = &obs.candidates[rng.random_range(0..obs.candidates.len())];
            env.move_along(0, std::slice::from_ref(&c.viewpoint))?;
        }
        let traj = env.trajectory(0)?;
        let d = |a: &String, b: &String| env.distance(0, a, b).unwrap_or(f64::INFINITY);
        let m = obvln_metrics::episode_metrics(&traj, &ep.gt_path, &d).map_err(|source| {
            TrainError::Metrics {
                what: format!("episode {}", ep.instr_id),
                source,
            }
        })?;
        out.push((ep.instr_id.clone(), traj, m));
    }
    Ok(out)
}

/// Aggregates per split and set of every non-empty evaluation set, with `per_set` giving the
/// per-episode metrics of one set.
fn per_set_metrics(
    data: &Data,
    mut per_set: impl FnMut(&[obvln_env::Episode]) -> Result<Vec<EpisodeMetrics>>,
) -> Result<Results> {
    let mut res = BTreeMap::new();
    for (split, sets) in &data.eval {
        if data.without_ground_truth.contains(split) {
            continue;
        }
        for (set, eps) in sets {
            if eps.is_empty() {
                continue;
            }
            let key = ResultKey::new(split.clone(), *set);
            let per = per_set(eps)?;
            let agg =
                Aggregate::from_episodes(per.iter()).map_err(|source| TrainError::Metrics {
                    what: key.to_string(),
                    source,
                })?;
            res.insert(key, SetMetrics::from(agg));
        }
    }
    Ok(res)
}

/// The random-walk baseline per split and set, on the same episodes as [`evaluate`].
pub fn evaluate_random_walk(data: &Data, cfg: &Config, seed: u64) -> Result<Results> {
    per_set_metrics(data, |eps| {
        Ok(random_walk_episodes(data, cfg, eps, seed)?
            .into_iter()
            .map(|(_, _, m)| m)
            .collect())
    })
}

/// Metrics per split and set (`val_unseen/r2r`, `val_unseen/block1`, …) of the splits with
/// ground truth.
pub fn evaluate(
    model: &Navigator,
    data: &Data,
    cfg: &Config,
    device: &Device,
    progress: bool,
) -> Result<Results> {
    per_set_metrics(data, |eps| {
        Ok(run_episodes(model, data, cfg, device, eps, progress)?
            .into_iter()
            .map(|(_, m)| m)
            .collect())
    })
}

/// [`evaluate`] plus the predicted trajectory of every episode of every split, those without
/// ground truth (R2R test) included: their sets get predictions and no metrics. Each episode
/// is rolled out once.
pub fn evaluate_with_predictions(
    model: &Navigator,
    data: &Data,
    cfg: &Config,
    device: &Device,
    progress: bool,
) -> Result<Evaluation> {
    let mut out = Evaluation::default();
    for (split, sets) in &data.eval {
        let labelled = !data.without_ground_truth.contains(split);
        for (set, eps) in sets {
            if eps.is_empty() {
                continue;
            }
            let key = ResultKey::new(split.clone(), *set);
            let outcomes = run_outcomes(model, data, cfg, device, eps, labelled, progress)?;
            if labelled {
                let agg =
                    Aggregate::from_episodes(outcomes.iter().filter_map(|o| o.metrics.as_ref()))
                        .map_err(|source| TrainError::Metrics {
                            what: key.to_string(),
                            source,
                        })?;
                out.results.insert(key.clone(), SetMetrics::from(agg));
            }
            let preds = outcomes
                .into_iter()
                .map(|o| Prediction {
                    instr_id: submission_id(*set, &o.instr_id),
                    trajectory: o.trajectory,
                })
                .collect();
            out.predictions.insert(key, preds);
        }
    }
    Ok(out)
}

/// The `instr_id` a submission uses: R2R's `"{path_id}_{k}"` for the unobstructed set (our
/// episodes carry the `_0_0` copy suffix there, [`crate::data::R2R_COPY_SUFFIX`]); R2R-UNO
/// copies keep their `"{path_id}_{k}_{x}_{j}"`.
pub fn submission_id(set: EvalSet, episode_id: &str) -> String {
    match set {
        EvalSet::R2r => episode_id
            .strip_suffix(crate::data::R2R_COPY_SUFFIX)
            .unwrap_or(episode_id)
            .to_string(),
        EvalSet::Block(_) => episode_id.to_string(),
    }
}

/// The file name of the submission of one split and set: `submit_<split>.json` for R2R (the
/// name DUET's `main_nav.py --submit` writes), `submit_<split>_block<x>.json` for Block-x.
pub fn submission_file_name(key: &ResultKey) -> String {
    match key.set {
        EvalSet::R2r => format!("submit_{}.json", key.split),
        EvalSet::Block(x) => format!("submit_{}_block{x}.json", key.split),
    }
}

/// The paper's Table 2 layout: one row per split, TL NE SR SPL for Block-1..3 then R2R.
pub fn format_table(rows: &[(String, Results)]) -> String {
    let sets = [
        EvalSet::Block(1),
        EvalSet::Block(2),
        EvalSet::Block(3),
        EvalSet::R2r,
    ];
    let mut s = String::new();
    s.push_str(&format!("{:<22}{:<12}", "setting", "split"));
    for name in ["Block-1", "Block-2", "Block-3", "R2R"] {
        s.push_str(&format!("| {:^27} ", name));
    }
    s.push('\n');
    s.push_str(&format!("{:<34}", ""));
    for _ in sets {
        s.push_str(&format!("| {:>6}{:>7}{:>7}{:>7} ", "TL", "NE", "SR", "SPL"));
    }
    s.push('\n');
    for (setting, res) in rows {
        let mut splits: Vec<&str> = res.keys().map(|k| k.split.as_str()).collect();
        splits.dedup();
        for split in splits {
            s.push_str(&format!("{:<22}{:<12}", setting, split));
            for set in sets {
                match res.get(&ResultKey::new(split, set)) {
                    Some(m) => s.push_str(&format!(
                        "| {:>6.2}{:>7.2}{:>7.1}{:>7.1} ",
                        m.tl, m.ne, m.sr, m.spl
                    )),
                    None => s.push_str(&format!("| {:^27} ", "-")),
                }
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn result_keys_are_their_strings() {
        let keys = [
            "val_seen/block1",
            "val_seen/r2r",
            "val_unseen/block1",
            "val_unseen/block10",
            "val_unseen/block2",
            "val_unseen/r2r",
        ];
        let parsed: Vec<ResultKey> = keys.iter().map(|k| k.parse().unwrap()).collect();
        assert_eq!(parsed[0], ResultKey::new("val_seen", EvalSet::Block(1)));
        assert_eq!(parsed[5], ResultKey::new("val_unseen", EvalSet::R2r));
        for (k, p) in keys.iter().zip(&parsed) {
            assert_eq!(&p.to_string(), k);
        }
        // ordered as the strings, so maps keep the order of the former string keys
        let mut sorted = parsed.clone();
        sorted.reverse();
        sorted.sort();
        assert_eq!(sorted, parsed);
        for bad in [
            "r2r",
            "val_unseen/",
            "val_unseen/block0",
            "val_unseen/block01",
            "x/b1",
        ] {
            assert!(bad.parse::<ResultKey>().is_err(), "{bad}");
        }
        // serde: the string, also as a JSON map key
        let m = SetMetrics {
            tl: 1.0,
            ne: 2.0,
            sr: 3.0,
            spl: 4.0,
            osr: 5.0,
            ndtw: 6.0,
            episodes: 7,
        };
        let res: Results = parsed.iter().map(|k| (k.clone(), m)).collect();
        let text = serde_json::to_string(&res).unwrap();
        let strings: BTreeMap<String, SetMetrics> =
            keys.iter().map(|k| (k.to_string(), m)).collect();
        assert_eq!(text, serde_json::to_string(&strings).unwrap());
        assert_eq!(serde_json::from_str::<Results>(&text).unwrap(), res);
        assert_eq!(main_split(&res), Some("val_unseen"));
    }
}
