//! VLN evaluation metrics: TL, NE, SR, OSR, SPL, nDTW, SDTW, CLS.
//!
//! Reproduces VLN-DUET `r2r/env.py::R2RNavBatch._eval_item` / `eval_metrics` and
//! `r2r/eval_utils.py::{cal_dtw, cal_cls}` (HAMT and ObVLN's `DynamicBatch` are identical; ObVLN
//! evaluates against `detailed_path` with the blocked graph's distances).
//!
//! Everything is generic over the node type `T` (viewpoint ids, graph indices, ...) and the distance
//! `d(a, b)` (a [`Distance`]: any `Fn(&T, &T) -> f64`, or a nested `HashMap` as the reference's
//! `shortest_distances[scan]`). Sums follow numpy's pairwise summation, so values match the reference
//! to the last bit except for `exp`.

use std::collections::HashMap;
use std::fmt::Debug;
use std::hash::{BuildHasher, Hash};

use serde::{Deserialize, Serialize};

/// Success radius in metres (`ERROR_MARGIN`).
pub const ERROR_MARGIN: f64 = 3.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    #[error("predicted trajectory is empty")]
    EmptyPrediction,
    #[error("ground-truth path is empty")]
    EmptyReference,
    #[error("trajectory starts at {pred} but the ground-truth path starts at {gt}")]
    StartMismatch { pred: String, gt: String },
    #[error("distance from {from} to {to} is {value} (unreachable or unknown viewpoint)")]
    BadDistance {
        from: String,
        to: String,
        value: f64,
    },
    #[error("no episodes to aggregate")]
    NoEpisodes,
}

/// Shortest-path distance between two nodes of one (possibly obstructed) scan graph.
pub trait Distance<T: ?Sized> {
    /// Distance in metres; non-finite for unreachable or unknown nodes.
    fn distance(&self, a: &T, b: &T) -> f64;
}

impl<T: ?Sized, F: Fn(&T, &T) -> f64> Distance<T> for F {
    fn distance(&self, a: &T, b: &T) -> f64 {
        self(a, b)
    }
}

/// `shortest_distances[a][b]` as the reference stores it; missing entries are `f64::INFINITY`.
impl<K, S> Distance<K> for HashMap<K, HashMap<K, f64, S>, S>
where
    K: Hash + Eq,
    S: BuildHasher,
{
    fn distance(&self, a: &K, b: &K) -> f64 {
        self.get(a)
            .and_then(|row| row.get(b))
            .copied()
            .unwrap_or(f64::INFINITY)
    }
}

/// Per-episode scores, named as in DUET's `_eval_item` output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// `len(pred_path) - 1`: number of decisions (segments) — equals `trajectory_steps` for a flat
    /// trajectory.
    pub action_steps: usize,
    /// `|P| - 1`.
    pub trajectory_steps: usize,
    /// TL: Σ d(P_i, P_{i+1}).
    pub trajectory_lengths: f64,
    /// NE: d(P_last, goal).
    pub nav_error: f64,
    /// d(n*, goal), n* the first predicted node with the smallest distance to the goal.
    pub oracle_error: f64,
    /// 1 if NE < 3 (strict) else 0.
    pub success: f64,
    /// 1 if oracle_error < 3 else 0.
    pub oracle_success: f64,
    /// success · L_R / max(TL, L_R, 0.01), L_R = Σ d over consecutive gt nodes.
    pub spl: f64,
    /// Raw DTW cost.
    #[serde(rename = "DTW")]
    pub dtw: f64,
    /// exp(−DTW / (3 · |R|)).
    #[serde(rename = "nDTW")]
    pub ndtw: f64,
    /// success · nDTW.
    #[serde(rename = "SDTW")]
    pub sdtw: f64,
    /// Coverage weighted by length score.
    #[serde(rename = "CLS")]
    pub cls: f64,
    /// L_R (not in the reference output; kept for inspection).
    pub gt_length: f64,
}

/// numpy's `np.add.reduce` over a float64 array (identity 0 + pairwise summation,
/// `pairwise_sum` in numpy's `loops_utils.h`).
pub fn np_sum(a: &[f64]) -> f64 {
    0.0 + pairwise_sum(a)
}

fn pairwise_sum(a: &[f64]) -> f64 {
    const BLOCK: usize = 128;
    let n = a.len();
    if n < 8 {
        let mut res = 0.0;
        for &x in a {
            res += x;
        }
        res
    } else if n <= BLOCK {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - (n % 8) {
            for (j, rj) in r.iter_mut().enumerate() {
                *rj += a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// `np.mean` of a non-empty slice.
fn np_mean(a: &[f64]) -> f64 {
    np_sum(a) / a.len() as f64
}

struct Checked<'a, T, D: ?Sized> {
    d: &'a D,
    _t: std::marker::PhantomData<fn(&T)>,
}

impl<T: Debug, D: Distance<T> + ?Sized> Checked<'_, T, D> {
    fn get(&self, a: &T, b: &T) -> Result<f64, MetricsError> {
        let v = self.d.distance(a, b);
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(MetricsError::BadDistance {
                from: format!("{a:?}"),
                to: format!("{b:?}"),
                value: v,
            })
        }
    }

    fn length(&self, nodes: &[T]) -> Result<f64, MetricsError> {
        let parts = nodes
            .windows(2)
            .map(|w| self.get(&w[0], &w[1]))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(np_sum(&parts))
    }
}

/// Scores of one episode from a flat predicted trajectory `pred` (start included) against the
/// reference path `gt` (DUET `_eval_item` with `path = sum(pred_path, [])`).
/// `action_steps` is set to `|pred| − 1` (one decision per move, HAMT convention); use
/// [`episode_metrics_segments`] for DUET's per-decision segments.
pub fn episode_metrics<T, D>(pred: &[T], gt: &[T], d: &D) -> Result<EpisodeMetrics, MetricsError>
where
    T: PartialEq + Debug,
    D: Distance<T> + ?Sized,
{
    let (Some(start), Some(last)) = (pred.first(), pred.last()) else {
        return Err(MetricsError::EmptyPrediction);
    };
    let (Some(gt_start), Some(goal)) = (gt.first(), gt.last()) else {
        return Err(MetricsError::EmptyReference);
    };
    if start != gt_start {
        return Err(MetricsError::StartMismatch {
            pred: format!("{start:?}"),
            gt: format!("{gt_start:?}"),
        });
    }
    let d = Checked {
        d,
        _t: std::marker::PhantomData,
    };

    // `_get_nearest`: first strict minimum in path order.
    let mut oracle_error = d.get(start, goal)?;
    for p in pred {
        let v = d.get(p, goal)?;
        if v < oracle_error {
            oracle_error = v;
        }
    }
    let nav_error = d.get(last, goal)?;
    let trajectory_lengths = d.length(pred)?;
    let gt_length = d.length(gt)?;
    let success = if nav_error < ERROR_MARGIN { 1.0 } else { 0.0 };
    let oracle_success = if oracle_error < ERROR_MARGIN {
        1.0
    } else {
        0.0
    };
    let spl = success * gt_length / trajectory_lengths.max(gt_length).max(0.01);

    // `cal_dtw`.
    let (n, m) = (pred.len(), gt.len());
    let mut dtw = vec![f64::INFINITY; (n + 1) * (m + 1)];
    let at = |i: usize, j: usize| i * (m + 1) + j;
    dtw[0] = 0.0;
    for i in 1..=n {
        for j in 1..=m {
            let best = dtw[at(i - 1, j)]
                .min(dtw[at(i, j - 1)])
                .min(dtw[at(i - 1, j - 1)]);
            dtw[at(i, j)] = d.get(&pred[i - 1], &gt[j - 1])? + best;
        }
    }
    let dtw = dtw[at(n, m)];
    let ndtw = (-dtw / (ERROR_MARGIN * m as f64)).exp();
    let sdtw = success * ndtw;

    // `cal_cls`.
    let mut cover = Vec::with_capacity(m);
    for u in gt {
        let mut best = f64::INFINITY;
        for v in pred {
            best = best.min(d.get(u, v)?);
        }
        cover.push((-best / ERROR_MARGIN).exp());
    }
    let coverage = np_mean(&cover);
    let expected = coverage * gt_length;
    let score = expected / (expected + (expected - trajectory_lengths).abs());
    let cls = coverage * score;

    Ok(EpisodeMetrics {
        action_steps: n - 1,
        trajectory_steps: n - 1,
        trajectory_lengths,
        nav_error,
        oracle_error,
        success,
        oracle_success,
        spl,
        dtw,
        ndtw,
        sdtw,
        cls,
        gt_length,
    })
}

/// DUET's form: `pred_path` is the list of per-decision segments (the first is `[start]`);
/// the trajectory is their concatenation and `action_steps = len(segments) − 1`.
pub fn episode_metrics_segments<T, D>(
    segments: &[Vec<T>],
    gt: &[T],
    d: &D,
) -> Result<EpisodeMetrics, MetricsError>
where
    T: PartialEq + Debug + Clone,
    D: Distance<T> + ?Sized,
{
    let flat: Vec<T> = segments.iter().flatten().cloned().collect();
    let mut m = episode_metrics(&flat, gt, d)?;
    m.action_steps = segments.len().saturating_sub(1);
    Ok(m)
}

/// Mean scores over episodes as `eval_metrics` reports them: rates ×100, lengths in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aggregate {
    pub episodes: usize,
    pub action_steps: f64,
    pub steps: f64,
    pub lengths: f64,
    pub nav_error: f64,
    pub oracle_error: f64,
    pub sr: f64,
    pub oracle_sr: f64,
    pub spl: f64,
    #[serde(rename = "nDTW")]
    pub ndtw: f64,
    #[serde(rename = "SDTW")]
    pub sdtw: f64,
    #[serde(rename = "CLS")]
    pub cls: f64,
}

impl Aggregate {
    /// Means over `episodes` (DUET `eval_metrics`); an error for an empty set.
    pub fn from_episodes<'a, I>(episodes: I) -> Result<Aggregate, MetricsError>
    where
        I: IntoIterator<Item = &'a EpisodeMetrics>,
    {
        let eps: Vec<&EpisodeMetrics> = episodes.into_iter().collect();
        if eps.is_empty() {
            return Err(MetricsError::NoEpisodes);
        }
        let mean = |f: &dyn Fn(&EpisodeMetrics) -> f64| {
            np_mean(&eps.iter().map(|e| f(e)).collect::<Vec<_>>())
        };
        Ok(Aggregate {
            episodes: eps.len(),
            action_steps: mean(&|e| e.action_steps as f64),
            steps: mean(&|e| e.trajectory_steps as f64),
            lengths: mean(&|e| e.trajectory_lengths),
            nav_error: mean(&|e| e.nav_error),
            oracle_error: mean(&|e| e.oracle_error),
            sr: mean(&|e| e.success) * 100.0,
            oracle_sr: mean(&|e| e.oracle_success) * 100.0,
            spl: mean(&|e| e.spl) * 100.0,
            ndtw: mean(&|e| e.ndtw) * 100.0,
            sdtw: mean(&|e| e.sdtw) * 100.0,
            cls: mean(&|e| e.cls) * 100.0,
        })
    }
}

/// Block count of an ObVLN instr_id `"<path_id>_<instr>_<x>_<k>"` (`instr_id.split('_')[2]`, the
/// key ObVLN reports metrics under); `None` for plain R2R ids.
pub fn block_count(instr_id: &str) -> Option<&str> {
    instr_id.split('_').nth(2)
}

#[cfg(test)]
mod tests;
