//! Evaluation: greedy rollouts on every split and set, DUET metrics on the (obstructed) graph
//! against `detailed_path` (duet.md §6, §7.8).

use std::collections::BTreeMap;

use anyhow::Result;
use burn::tensor::Device;
use obvln_agent::Feedback;
use obvln_duet::GlocalTextPathNavCMT;
use obvln_env::NavEnv;
use obvln_metrics::{Aggregate, EpisodeMetrics, episode_metrics_segments};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::Config;
use crate::data::Data;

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

/// Per-episode metrics of a list of episodes (greedy, no dropout), in batches of `batch`.
pub fn run_episodes(
    model: &GlocalTextPathNavCMT,
    data: &Data,
    cfg: &Config,
    device: &Device,
    episodes: &[obvln_env::Episode],
    progress: bool,
) -> Result<Vec<(String, EpisodeMetrics)>> {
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
    for chunk in episodes.chunks(cfg.train.batch_size.max(1)) {
        let r = crate::rollout(
            model,
            &agent,
            &mut env,
            chunk.to_vec(),
            Feedback::Argmax,
            false,
            &mut rng,
            device,
        )?;
        for (i, segs) in r.paths.iter().enumerate() {
            let ep = &chunk[i];
            let d = |a: &String, b: &String| env.distance(i, a, b).unwrap_or(f64::INFINITY);
            let m = episode_metrics_segments(segs, &ep.gt_path, &d)
                .map_err(|e| anyhow::anyhow!("episode {}: {e}", ep.instr_id))?;
            out.push((ep.instr_id.clone(), m));
        }
        pb.inc(chunk.len() as u64);
    }
    pb.finish_and_clear();
    Ok(out)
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
        let m = obvln_metrics::episode_metrics(&traj, &ep.gt_path, &d)
            .map_err(|e| anyhow::anyhow!("episode {}: {e}", ep.instr_id))?;
        out.push((ep.instr_id.clone(), traj, m));
    }
    Ok(out)
}

/// Aggregates per `"<split>/<set>"` of every non-empty evaluation set, with `per_set` giving
/// the per-episode metrics of one set.
fn per_set_metrics(
    data: &Data,
    mut per_set: impl FnMut(&[obvln_env::Episode]) -> Result<Vec<EpisodeMetrics>>,
) -> Result<BTreeMap<String, SetMetrics>> {
    let mut res = BTreeMap::new();
    for (split, sets) in &data.eval {
        for (set, eps) in sets {
            if eps.is_empty() {
                continue;
            }
            let per = per_set(eps)?;
            let agg = Aggregate::from_episodes(per.iter())?;
            res.insert(format!("{split}/{set}"), SetMetrics::from(agg));
        }
    }
    Ok(res)
}

/// The random-walk baseline per `"<split>/<set>"`, on the same episodes as [`evaluate`].
pub fn evaluate_random_walk(
    data: &Data,
    cfg: &Config,
    seed: u64,
) -> Result<BTreeMap<String, SetMetrics>> {
    per_set_metrics(data, |eps| {
        Ok(random_walk_episodes(data, cfg, eps, seed)?
            .into_iter()
            .map(|(_, _, m)| m)
            .collect())
    })
}

/// Metrics per `"<split>/<set>"` (sets `r2r`, `block1`, …).
pub fn evaluate(
    model: &GlocalTextPathNavCMT,
    data: &Data,
    cfg: &Config,
    device: &Device,
    progress: bool,
) -> Result<BTreeMap<String, SetMetrics>> {
    per_set_metrics(data, |eps| {
        Ok(run_episodes(model, data, cfg, device, eps, progress)?
            .into_iter()
            .map(|(_, m)| m)
            .collect())
    })
}

/// The paper's Table 2 layout: one row per split, TL NE SR SPL for Block-1..3 then R2R.
pub fn format_table(rows: &[(String, BTreeMap<String, SetMetrics>)]) -> String {
    let sets = ["block1", "block2", "block3", "r2r"];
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
        let mut splits: Vec<&str> = res.keys().filter_map(|k| k.split('/').next()).collect();
        splits.dedup();
        for split in splits {
            s.push_str(&format!("{:<22}{:<12}", setting, split));
            for set in sets {
                match res.get(&format!("{split}/{set}")) {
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
