//! How training episodes mix original (R2R) and obstructed (R2R-UNO) environments: the paper's
//! Table 3 strategies, including the ObVLN curriculum α(t) of `AugBatch.reset` (augenv.py).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// What the curriculum's t counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurriculumUnit {
    /// Environment resets (two per dagger iteration) — the released code.
    Resets,
    /// Optimizer iterations — the paper's text.
    Iterations,
}

/// A sampling strategy of the paper's Table 3 (plus `none` = Basic: R2R only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Strategy {
    /// Basic: only unobstructed R2R episodes.
    None,
    /// Path-wise (+OE): episodes drawn uniformly from the union of R2R paths and all obstructed
    /// copies (`DynamicBatch` training env); see [`expand_pathwise`].
    PathWise,
    /// Task-wise: per item, obstructed with fixed probability `alpha` (Bernoulli mixture).
    TaskWise { alpha: f64 },
    /// Instruction-wise: per item, one path uniformly among the R2R path and its obstructed copies.
    InstructionWise,
    /// ObVLN curriculum: α(t) = min(α_max, t / c · α_max).
    Curriculum {
        alpha_max: f64,
        c: f64,
        unit: CurriculumUnit,
    },
}

impl Strategy {
    /// The released ObVLN schedule: α_max 0.5, c = 20000 env resets.
    pub fn released_curriculum() -> Self {
        Strategy::Curriculum {
            alpha_max: 0.5,
            c: 20000.0,
            unit: CurriculumUnit::Resets,
        }
    }

    /// The obstruction probability α at reset number `resets` (0-based, counted before this
    /// reset) during optimizer iteration `iteration` (0-based).
    pub fn alpha(&self, resets: u64, iteration: u64) -> f64 {
        match *self {
            Strategy::None | Strategy::PathWise | Strategy::InstructionWise => 0.0,
            Strategy::TaskWise { alpha } => alpha,
            Strategy::Curriculum { alpha_max, c, unit } => {
                let t = match unit {
                    CurriculumUnit::Resets => resets,
                    CurriculumUnit::Iterations => iteration,
                } as f64;
                if c <= 0.0 {
                    alpha_max
                } else {
                    alpha_max.min(t / c * alpha_max)
                }
            }
        }
    }

    /// Whether the training data must be expanded to the path-wise union.
    pub fn is_pathwise(&self) -> bool {
        matches!(self, Strategy::PathWise)
    }

    /// Per item at a reset: `None` = original environment, `Some(j)` = obstructed entry j of the
    /// item's pool of `pool_len` entries (all loaded block files concatenated).
    /// Reference (curriculum): `len(cands) > 0 and random() <= α` then `random.choice(cands)`.
    pub fn choose<R: Rng>(&self, pool_len: usize, alpha: f64, rng: &mut R) -> Option<usize> {
        if pool_len == 0 {
            return None;
        }
        match self {
            Strategy::None | Strategy::PathWise => None,
            Strategy::TaskWise { .. } | Strategy::Curriculum { .. } => {
                let u: f64 = rng.random();
                (u <= alpha && alpha > 0.0).then(|| rng.random_range(0..pool_len))
            }
            Strategy::InstructionWise => {
                let k = rng.random_range(0..=pool_len);
                (k > 0).then(|| k - 1)
            }
        }
    }
}

/// The path-wise union: every item once unobstructed and once per pool entry,
/// as `(item index, entry)` pairs in the order of `DynamicBatch` (`_0_0`, then each entry).
pub fn expand_pathwise(pool_lens: &[usize]) -> Vec<(usize, Option<usize>)> {
    let mut out = Vec::new();
    for (i, &n) in pool_lens.iter().enumerate() {
        out.push((i, None));
        out.extend((0..n).map(|j| (i, Some(j))));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn curriculum_alpha_values() {
        let s = Strategy::released_curriculum();
        // released: aug_pro = training_iters / 40000 capped at 0.5 (20000 resets)
        assert_eq!(s.alpha(0, 0), 0.0);
        assert_eq!(s.alpha(4000, 0), 0.1);
        assert_eq!(s.alpha(20000, 0), 0.5);
        assert_eq!(s.alpha(100000, 0), 0.5);
        let p = Strategy::Curriculum {
            alpha_max: 0.5,
            c: 20000.0,
            unit: CurriculumUnit::Iterations,
        };
        assert_eq!(p.alpha(999, 10000), 0.25);
        assert_eq!(p.alpha(0, 30000), 0.5);
        assert_eq!(Strategy::TaskWise { alpha: 0.3 }.alpha(5, 5), 0.3);
        assert_eq!(Strategy::None.alpha(5, 5), 0.0);
    }

    fn freq(s: Strategy, alpha: f64, pool: usize, n: usize) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = vec![0usize; pool + 1];
        for _ in 0..n {
            match s.choose(pool, alpha, &mut rng) {
                None => counts[0] += 1,
                Some(j) => counts[j + 1] += 1,
            }
        }
        counts.iter().map(|&c| c as f64 / n as f64).collect()
    }

    #[test]
    fn sampling_mixtures() {
        let n = 200_000;
        // task-wise/curriculum with α: original 1−α, each of 4 entries α/4
        let f = freq(Strategy::TaskWise { alpha: 0.4 }, 0.4, 4, n);
        assert!((f[0] - 0.6).abs() < 0.01, "{f:?}");
        for x in &f[1..] {
            assert!((x - 0.1).abs() < 0.01, "{f:?}");
        }
        // α = 0: never obstructed
        assert_eq!(freq(Strategy::released_curriculum(), 0.0, 4, 1000)[0], 1.0);
        // instruction-wise: uniform over the R2R path and 4 entries
        let f = freq(Strategy::InstructionWise, 0.0, 4, n);
        for x in &f {
            assert!((x - 0.2).abs() < 0.01, "{f:?}");
        }
        // empty pool: always original
        assert_eq!(freq(Strategy::InstructionWise, 0.0, 0, 100), vec![1.0]);
        assert_eq!(freq(Strategy::None, 1.0, 3, 100)[0], 1.0);
    }

    #[test]
    fn sampling_pathwise_union() {
        let u = expand_pathwise(&[2, 0, 1]);
        assert_eq!(
            u,
            vec![
                (0, None),
                (0, Some(0)),
                (0, Some(1)),
                (1, None),
                (2, None),
                (2, Some(0))
            ]
        );
        // share of obstructed episodes = 3/6: paths with many entries dominate
        assert_eq!(u.iter().filter(|(_, e)| e.is_some()).count(), 3);
    }
}
