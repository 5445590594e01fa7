//! Step 04's selection: per object category, a two-component Gaussian mixture on the CLIP scores of
//! all candidates, keeping the candidates labelled with the higher-mean component
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/R2R-UNO/step04_gmm_selection.py>,
//! `gmm_filter`: `GaussianMixture(n_components=2, random_state=0).fit(x).predict(x)`).
//!
//! A port of scikit-learn 1.0.2 (the reference's pin) for one feature: `KMeans(2, n_init=1,
//! random_state)` initialisation (k-means++ with numpy's legacy `RandomState(0)` Mersenne
//! Twister, Lloyd iterations, tolerance `1e-4 · var(x)`), then EM with the `full` covariance
//! (a variance here), `reg_covar = 1e-6`, `tol = 1e-3` on the mean log-likelihood, at most 100
//! iterations; `predict` is the argmax of the *weighted* log densities (the paper's eq. (8) compares
//! unweighted ones).

use std::f64::consts::PI;

/// numpy's legacy `RandomState`: MT19937 seeded by `init_genrand(seed)`.
struct RandomState {
    mt: [u32; 624],
    index: usize,
}

impl RandomState {
    fn new(seed: u32) -> Self {
        let mut mt = [0u32; 624];
        mt[0] = seed;
        for i in 1..624 {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        RandomState { mt, index: 624 }
    }

    fn next_u32(&mut self) -> u32 {
        if self.index >= 624 {
            for i in 0..624 {
                let y = (self.mt[i] & 0x8000_0000) | (self.mt[(i + 1) % 624] & 0x7fff_ffff);
                let mut v = self.mt[(i + 397) % 624] ^ (y >> 1);
                if y & 1 != 0 {
                    v ^= 0x9908_b0df;
                }
                self.mt[i] = v;
            }
            self.index = 0;
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `random_sample()`: 53-bit double from two draws.
    fn random_sample(&mut self) -> f64 {
        let a = (self.next_u32() >> 5) as f64;
        let b = (self.next_u32() >> 6) as f64;
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// `randint(n)` for `0 < n ≤ 2³²`: masked rejection sampling on 32-bit draws.
    fn randint(&mut self, n: usize) -> usize {
        let range = (n - 1) as u32;
        if range == 0 {
            return 0;
        }
        let mut mask = range;
        for s in [1, 2, 4, 8, 16] {
            mask |= mask >> s;
        }
        loop {
            let v = self.next_u32() & mask;
            if v <= range {
                return v as usize;
            }
        }
    }
}

/// The k-means initialisation of the mixture.
#[derive(Debug, Clone, PartialEq)]
pub struct KMeansInit {
    /// The two k-means++ seed points (indices into the scores).
    pub seeds: [usize; 2],
    pub labels: Vec<usize>,
}

/// `KMeans(n_clusters=2, n_init=1, random_state=RandomState(0)).fit(x)` as GaussianMixture
/// runs it (sklearn 1.0.2); `x` needs at least two values.
pub fn kmeans_init(x: &[f64]) -> KMeansInit {
    kmeans2(x, &mut RandomState::new(0))
}

fn kmeans2(x: &[f64], rs: &mut RandomState) -> KMeansInit {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
    let tol = var * 1e-4;
    // the data are centred before fitting
    let xc: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let sq: Vec<f64> = xc.iter().map(|v| v * v).collect();
    // `_euclidean_distances(c, X, squared=True)`: −2·c·x + c² + x², clipped at 0
    let dist = |c: f64| -> Vec<f64> {
        xc.iter()
            .zip(&sq)
            .map(|(&xi, &xx)| ((-2.0 * (c * xi)) + c * c + xx).max(0.0))
            .collect()
    };
    // k-means++ with 2 + int(log 2) = 2 local trials
    let first = rs.randint(n);
    let mut centers = [xc[first], 0.0];
    let closest = dist(centers[0]);
    let pot: f64 = closest.iter().sum();
    let rand_vals = [rs.random_sample() * pot, rs.random_sample() * pot];
    let mut cumsum = Vec::with_capacity(n);
    let mut acc = 0.0;
    for d in &closest {
        acc += d;
        cumsum.push(acc);
    }
    let mut best: Option<(f64, usize, Vec<f64>)> = None;
    for r in rand_vals {
        // np.searchsorted (side left), clipped to the last index
        let id = cumsum.partition_point(|&c| c < r).min(n - 1);
        let d: Vec<f64> = dist(xc[id])
            .iter()
            .zip(&closest)
            .map(|(a, b)| a.min(*b))
            .collect();
        let p: f64 = d.iter().sum();
        if best.as_ref().is_none_or(|(bp, _, _)| p < *bp) {
            best = Some((p, id, d));
        }
    }
    let (_, second, _) = best.expect("two trials");
    centers[1] = xc[second];
    // Lloyd iterations (max_iter 300): labels by the nearer centre (ties to the first), centres
    // as means, stop when the labels repeat or the squared centre shift is ≤ tol
    let mut labels = vec![usize::MAX; n];
    let mut strict = false;
    for _ in 0..300 {
        let old = labels.clone();
        assign(&xc, &centers, &mut labels);
        let new_centers = means(&xc, &labels, centers);
        let shift: f64 = (0..2).map(|k| (new_centers[k] - centers[k]).powi(2)).sum();
        centers = new_centers;
        if labels == old {
            strict = true;
            break;
        }
        if shift <= tol {
            break;
        }
    }
    if !strict {
        assign(&xc, &centers, &mut labels);
    }
    KMeansInit {
        seeds: [first, second],
        labels,
    }
}

fn assign(xc: &[f64], centers: &[f64; 2], labels: &mut [usize]) {
    for (l, &x) in labels.iter_mut().zip(xc) {
        // ‖c‖² − 2·x·c (the x² term is common)
        let d0 = centers[0] * centers[0] - 2.0 * x * centers[0];
        let d1 = centers[1] * centers[1] - 2.0 * x * centers[1];
        *l = usize::from(d1 < d0);
    }
}

fn means(xc: &[f64], labels: &[usize], old: [f64; 2]) -> [f64; 2] {
    let mut sum = [0.0; 2];
    let mut count = [0usize; 2];
    for (&x, &l) in xc.iter().zip(labels) {
        sum[l] += x;
        count[l] += 1;
    }
    // an empty cluster keeps its centre (cannot happen with distinct k-means++ seeds)
    [0, 1].map(|k| {
        if count[k] > 0 {
            sum[k] / count[k] as f64
        } else {
            old[k]
        }
    })
}

/// A fitted two-component 1-D mixture.
#[derive(Debug, Clone, PartialEq)]
pub struct Mixture {
    pub weights: [f64; 2],
    pub means: [f64; 2],
    pub variances: [f64; 2],
    pub n_iter: usize,
    pub converged: bool,
    /// Mean log-likelihood of the last EM step.
    pub lower_bound: f64,
    /// The k-means labels of the initialisation.
    pub init_labels: Vec<usize>,
}

const REG_COVAR: f64 = 1e-6;
const TOL: f64 = 1e-3;
const MAX_ITER: usize = 100;

impl Mixture {
    /// `GaussianMixture(n_components=2, random_state=0).fit(x)`; `None` for fewer than 2 scores
    /// (sklearn raises).
    pub fn fit(x: &[f64]) -> Option<Mixture> {
        if x.len() < 2 {
            return None;
        }
        Some(Self::fit_from_labels(x, kmeans_init(x).labels))
    }

    /// EM from the one-hot responsibilities of `init_labels` (0 / 1 per score).
    pub fn fit_from_labels(x: &[f64], init_labels: Vec<usize>) -> Mixture {
        let resp: Vec<[f64; 2]> = init_labels
            .iter()
            .map(|&l| if l == 0 { [1.0, 0.0] } else { [0.0, 1.0] })
            .collect();
        let mut m = Mixture {
            weights: [0.0; 2],
            means: [0.0; 2],
            variances: [0.0; 2],
            n_iter: 0,
            converged: false,
            lower_bound: f64::NEG_INFINITY,
            init_labels,
        };
        m.m_step(x, &resp);
        let mut lower_bound = f64::NEG_INFINITY;
        for n_iter in 1..=MAX_ITER {
            let prev = lower_bound;
            let (mean_log_prob, resp) = m.e_step(x);
            m.m_step(x, &resp);
            lower_bound = mean_log_prob;
            m.n_iter = n_iter;
            if (lower_bound - prev).abs() < TOL {
                m.converged = true;
                break;
            }
        }
        m.lower_bound = lower_bound;
        m
    }

    /// `_estimate_gaussian_parameters` + `weights /= n` (responsibilities `resp`).
    fn m_step(&mut self, x: &[f64], resp: &[[f64; 2]]) {
        let n = x.len() as f64;
        for k in 0..2 {
            let nk = resp.iter().map(|r| r[k]).sum::<f64>() + 10.0 * f64::EPSILON;
            let mean = resp.iter().zip(x).map(|(r, v)| r[k] * v).sum::<f64>() / nk;
            let var = resp
                .iter()
                .zip(x)
                .map(|(r, v)| r[k] * (v - mean) * (v - mean))
                .sum::<f64>()
                / nk
                + REG_COVAR;
            self.weights[k] = nk / n;
            self.means[k] = mean;
            self.variances[k] = var;
        }
    }

    /// `log π_k + log N(x | μ_k, σ²_k)` with the Cholesky form sklearn uses.
    fn weighted_log_prob(&self, v: f64) -> [f64; 2] {
        [0, 1].map(|k| {
            let prec_chol = 1.0 / self.variances[k].sqrt();
            let y = v * prec_chol - self.means[k] * prec_chol;
            -0.5 * ((2.0 * PI).ln() + y * y) + prec_chol.ln() + self.weights[k].ln()
        })
    }

    /// Mean log-likelihood and the responsibilities.
    fn e_step(&self, x: &[f64]) -> (f64, Vec<[f64; 2]>) {
        let mut total = 0.0;
        let resp = x
            .iter()
            .map(|&v| {
                let w = self.weighted_log_prob(v);
                let max = w[0].max(w[1]);
                let norm = ((w[0] - max).exp() + (w[1] - max).exp()).ln() + max;
                total += norm;
                [(w[0] - norm).exp(), (w[1] - norm).exp()]
            })
            .collect();
        (total / x.len() as f64, resp)
    }

    /// `predict`: the component with the larger weighted log density (ties to 0).
    pub fn predict(&self, v: f64) -> usize {
        let w = self.weighted_log_prob(v);
        usize::from(w[1] > w[0])
    }

    /// The component the reference keeps: `int(means[0] < means[1])`.
    pub fn kept_component(&self) -> usize {
        usize::from(self.means[0] < self.means[1])
    }
}

/// Indices of the scores `gmm_filter` keeps: those predicted as the higher-mean component. With
/// fewer than two scores (sklearn would raise) every score is kept.
pub fn qualified(scores: &[f64]) -> Vec<usize> {
    match Mixture::fit(scores) {
        None => (0..scores.len()).collect(),
        Some(m) => {
            let keep = m.kept_component();
            (0..scores.len())
                .filter(|&i| m.predict(scores[i]) == keep)
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mersenne_twister_matches_numpy_random_state_0() {
        // numpy: np.random.RandomState(0).randint(0, 2**32, dtype=np.uint64)… — the first raw
        // 32-bit outputs of MT19937 seeded with init_genrand(0) (reference values of the
        // algorithm: 2357136044, 2546248239, 3071714933)
        let mut rs = RandomState::new(0);
        assert_eq!(
            [rs.next_u32(), rs.next_u32(), rs.next_u32()],
            [2_357_136_044, 2_546_248_239, 3_071_714_933]
        );
        // np.random.RandomState(0).random_sample() == 0.5488135039273248
        assert_eq!(RandomState::new(0).random_sample(), 0.548_813_503_927_324_8);
    }
}
