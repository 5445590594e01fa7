//! A2C as HAMT trains it (`Seq2SeqCMTAgent.rollout` with `train_rl`, in
//! <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_cmt.py>): the shaped
//! step rewards, the per-step trace a rollout records, and the actor-critic loss.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};
use obvln_env::{Episode, NavEnv, Observation};

use crate::AgentError;

/// Success radius of the stop reward (metres).
pub const SUCCESS_RADIUS: f64 = 3.0;

/// What an item did at a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepAction {
    Stop,
    Move,
}

/// The shaped reward of one step of an item that had not ended (`dist`: shortest distance to the
/// goal after the step, `ndtw`: nDTW of the trajectory so far; `last_*`: before the step):
/// stop → `2 + 2·nDTW` within [`SUCCESS_RADIUS`], else −2; move → `±1 + ΔnDTW` by the sign of
/// the distance gained, minus `2·(1 − last_dist)` when it leaves a goal it was within 1 m of.
///
/// The reference raises `NameError` when a move leaves the distance unchanged (two nodes
/// equidistant from the goal); here that move earns `0 + ΔnDTW` (no progress, no penalty), so a
/// rollout never aborts on it.
pub fn step_reward(
    action: StepAction,
    dist: f64,
    last_dist: f64,
    ndtw: f64,
    last_ndtw: f64,
) -> f64 {
    match action {
        StepAction::Stop if dist < SUCCESS_RADIUS => 2.0 + 2.0 * ndtw,
        StepAction::Stop => -2.0,
        StepAction::Move => {
            let gain = -(dist - last_dist);
            let dn = ndtw - last_ndtw;
            let mut r = if gain > 0.0 {
                1.0 + dn
            } else if gain < 0.0 {
                -1.0 + dn
            } else {
                dn
            };
            if last_dist <= 1.0 && dist - last_dist > 0.0 {
                r -= (1.0 - last_dist) * 2.0;
            }
            r
        }
    }
}

/// What a rollout with `train_rl` records, step by step (index t).
#[derive(Debug, Clone)]
pub struct RlTrace {
    /// `[B]` log π(a_t) (with gradients).
    pub log_probs: Vec<Tensor<1>>,
    /// `[B]` policy entropy (sample feedback; `None` otherwise).
    pub entropies: Vec<Option<Tensor<1>>>,
    /// `[B, D]` critic inputs of the step's pass.
    pub states: Vec<Tensor<2>>,
    /// Per item: the shaped reward of step t (0 after the item ended).
    pub rewards: Vec<Vec<f32>>,
    /// Per item: 1 while the item had not ended before step t.
    pub masks: Vec<Vec<f32>>,
    /// `[B, D]` the states at the final observations (the bootstrap).
    pub last_states: Option<Tensor<2>>,
    /// Items that ended (stopped) during the rollout; the others bootstrap from the critic.
    pub ended: Vec<bool>,
    /// Per item: distance to the goal and nDTW after the last recorded step.
    pub last_dist: Vec<f64>,
    pub last_ndtw: Vec<f64>,
}

/// nDTW of the walked trajectory (segments flattened) against the episode's path, on the
/// episode's graph; 0 where the metrics cannot be computed (e.g. an unreachable node).
fn ndtw(env: &NavEnv, i: usize, walked: &[String], ep: &Episode) -> f64 {
    let d = |a: &String, b: &String| env.distance(i, a, b).unwrap_or(f64::INFINITY);
    obvln_metrics::episode_metrics(walked, &ep.path, &d)
        .map(|m| m.ndtw)
        .unwrap_or_else(|e| {
            tracing::debug!(item = i, error = %e, "nDTW not computable; 0");
            0.0
        })
}

fn flat(segments: &[Vec<String>]) -> Vec<String> {
    segments.iter().flatten().cloned().collect()
}

impl RlTrace {
    /// The trace at the first observations (distances and nDTW of the start).
    pub fn start(obs: &[Observation], eps: &[Episode], env: &NavEnv) -> Self {
        let last_ndtw = obs
            .iter()
            .zip(eps)
            .enumerate()
            .map(|(i, (ob, ep))| ndtw(env, i, std::slice::from_ref(&ob.viewpoint), ep))
            .collect();
        Self {
            log_probs: Vec::new(),
            entropies: Vec::new(),
            states: Vec::new(),
            rewards: Vec::new(),
            masks: Vec::new(),
            last_states: None,
            ended: vec![false; obs.len()],
            last_dist: obs.iter().map(|o| o.distance_to_goal).collect(),
            last_ndtw,
        }
    }

    /// The step's log-probabilities of the chosen actions, entropies and critic states.
    pub fn record_step(
        &mut self,
        logits: Tensor<2>,
        actions: &[usize],
        with_entropy: bool,
        states: Option<Tensor<2>>,
    ) -> Result<(), AgentError> {
        let [b, _] = logits.dims();
        let device = logits.device();
        let states = states.ok_or_else(|| {
            AgentError::Tensor("train_rl: the policy returned no critic states".into())
        })?;
        let logp = log_softmax(logits.clone(), 1);
        if with_entropy {
            let masked = logits.equal_elem(f32::NEG_INFINITY);
            let p = logp.clone().exp();
            // 0 · log 0 = 0 at the masked entries
            let h = (p * logp.clone().mask_fill(masked, 0.0)).sum_dim(1).neg();
            self.entropies.push(Some(h.reshape([b])));
        } else {
            self.entropies.push(None);
        }
        let idx: Vec<i64> = actions.iter().map(|&a| a as i64).collect();
        let idx = Tensor::<2, Int>::from_data(TensorData::new(idx, [b, 1]), &device);
        self.log_probs.push(logp.gather(1, idx).reshape([b]));
        self.states.push(states);
        Ok(())
    }

    /// Rewards and masks after the env moved (`obs` are the new observations, `ended` the flags
    /// before this step, `stopped` whether the item stopped at it).
    #[allow(clippy::too_many_arguments)]
    pub fn record_rewards(
        &mut self,
        obs: &[Observation],
        eps: &[Episode],
        paths: &[Vec<Vec<String>>],
        ended: &[bool],
        stopped: &[bool],
        env: &NavEnv,
        reward: fn(StepAction, f64, f64, f64, f64) -> f64,
    ) {
        let b = obs.len();
        let mut rewards = vec![0f32; b];
        let mut masks = vec![0f32; b];
        for i in 0..b {
            let dist = obs[i].distance_to_goal;
            let nd = ndtw(env, i, &flat(&paths[i]), &eps[i]);
            if !ended[i] {
                let action = if stopped[i] {
                    StepAction::Stop
                } else {
                    StepAction::Move
                };
                rewards[i] = reward(action, dist, self.last_dist[i], nd, self.last_ndtw[i]) as f32;
                masks[i] = 1.0;
            }
            self.last_dist[i] = dist;
            self.last_ndtw[i] = nd;
        }
        self.rewards.push(rewards);
        self.masks.push(masks);
    }

    /// The bootstrap states and the final ended flags.
    pub fn finish(
        &mut self,
        last_states: Option<Tensor<2>>,
        ended: &[bool],
    ) -> Result<(), AgentError> {
        self.last_states = Some(last_states.ok_or_else(|| {
            AgentError::Tensor("train_rl: the policy returned no critic states".into())
        })?);
        self.ended = ended.to_vec();
        Ok(())
    }
}

/// How the RL loss is normalised (`--normalize`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalize {
    /// By the number of (item, step) pairs taken (run_r2r.sh).
    Total,
    /// By the batch size.
    Batch,
    None,
}

/// A2C constants (run_r2r.sh: γ 0.9, entropy 0.01, total).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct A2cSettings {
    pub gamma: f64,
    pub entropy_weight: f64,
    pub normalize: Normalize,
}

impl Default for A2cSettings {
    fn default() -> Self {
        Self {
            gamma: 0.9,
            entropy_weight: 0.01,
            normalize: Normalize::Total,
        }
    }
}

/// Discounted returns `R_t = γ R_{t+1} + r_t` from the bootstrap `R_T` (per item), host-side.
pub fn discounted_returns(rewards: &[Vec<f32>], bootstrap: &[f32], gamma: f64) -> Vec<Vec<f32>> {
    let mut r: Vec<f32> = bootstrap.to_vec();
    let mut out = vec![Vec::new(); rewards.len()];
    for t in (0..rewards.len()).rev() {
        for (ri, &rt) in r.iter_mut().zip(&rewards[t]) {
            *ri = *ri * gamma as f32 + rt;
        }
        out[t] = r.clone();
    }
    out
}

/// The A2C loss of a trace: Σ_t [ Σ −log π·(R − v)ᵀ·m + ½ Σ (R − v)²·m − w Σ H·m ], normalised;
/// `value` is the critic (`[B, D]` → `[B]`), applied to each step's states (gradients flow into
/// the policy through them) and, detached, to the final states of items that did not end.
pub fn a2c_loss(
    trace: &RlTrace,
    value: &dyn Fn(Tensor<2>) -> Tensor<1>,
    settings: A2cSettings,
    device: &Device,
) -> Result<Tensor<1>, AgentError> {
    let last = trace
        .last_states
        .clone()
        .ok_or_else(|| AgentError::Tensor("a2c: the trace has no final states".into()))?;
    let b = trace.ended.len();
    let last_v: Vec<f32> = value(last)
        .detach()
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| AgentError::Tensor(format!("{e:?}")))?;
    let bootstrap: Vec<f32> = (0..b)
        .map(|i| if trace.ended[i] { 0.0 } else { last_v[i] })
        .collect();
    let returns = discounted_returns(&trace.rewards, &bootstrap, settings.gamma);
    let vec1 = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [b]), device);
    let mut loss = Tensor::<1>::zeros([1], device);
    let mut total = 0f64;
    for t in (0..trace.rewards.len()).rev() {
        let mask = vec1(&trace.masks[t]);
        let r = vec1(&returns[t]);
        let v = value(trace.states[t].clone());
        let adv = (r.clone() - v.clone()).detach();
        loss = loss
            + (trace.log_probs[t].clone().neg() * adv * mask.clone()).sum()
            + ((r - v).powi_scalar(2) * mask.clone())
                .sum()
                .mul_scalar(0.5);
        if let Some(h) = &trace.entropies[t] {
            loss = loss
                - (h.clone() * mask.clone())
                    .sum()
                    .mul_scalar(settings.entropy_weight);
        }
        total += trace.masks[t].iter().map(|&m| m as f64).sum::<f64>();
    }
    Ok(match settings.normalize {
        Normalize::Total => loss.div_scalar(total.max(1.0)),
        Normalize::Batch => loss.div_scalar(b as f64),
        Normalize::None => loss,
    })
}
