//! One batched rollout, model-agnostic: reset, instructions once, then per step the policy's
//! scores → teacher labels and their cross-entropy → the feedback's action → a walk in the env
//! (`GMapNavAgent.rollout` of
//! <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/r2r/agent.py>, with the model
//! parts behind [`Policy`]).

use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};
use obvln_env::{Episode, NavEnv};
use rand::Rng;

use crate::AgentError;
use crate::a2c::{RlTrace, step_reward};
use crate::policy::{Move, Policy, TeacherStep};

/// The ignore index of the cross-entropy (`--ignoreid`).
pub const IGNORE: i64 = -100;

/// How the next action is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feedback {
    /// Teacher forcing along the episode path.
    Teacher,
    /// Sample from the policy (student forcing with exploration).
    Sample,
    /// Greedy (evaluation).
    Argmax,
}

/// How one rollout runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RolloutSettings {
    pub feedback: Feedback,
    /// Compute the teacher labels and return their summed cross-entropy.
    pub train_ml: bool,
    /// Decisions per episode at most (`max_action_len`).
    pub max_action_len: usize,
    /// Record what A2C needs ([`RlTrace`]): log-probabilities, entropies, critic states,
    /// rewards and masks per step, and the states of the final observations.
    pub train_rl: bool,
}

/// Result of one rollout.
pub struct RolloutOutput {
    /// Σ_t CE_sum(logits, teacher) (not divided by the batch); `None` without `train_ml`.
    pub ml_loss: Option<Tensor<1>>,
    /// Per item: the trajectory as walked segments (first = `[start]`).
    pub paths: Vec<Vec<Vec<String>>>,
    pub instr_ids: Vec<String>,
    /// Sum over steps of the mean policy entropy (sample feedback only).
    pub entropy: f64,
    /// Decisions taken (batch steps).
    pub steps: usize,
    /// With `train_rl`.
    pub rl: Option<RlTrace>,
}

fn host_f32<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, AgentError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| AgentError::Tensor(format!("{e:?}")))
}

/// Sum of cross-entropies with ignore index −100 (`nn.CrossEntropyLoss(reduction='sum')`).
/// Rows labelled −100 contribute nothing (their label is replaced by 0 and weighted 0, so a −inf
/// logit there never produces a NaN).
pub fn ce_sum(logits: Tensor<2>, targets: &[i64], device: &Device) -> Tensor<1> {
    let [b, _] = logits.dims();
    let idx: Vec<i64> = targets
        .iter()
        .map(|&t| if t == IGNORE { 0 } else { t })
        .collect();
    let w: Vec<f32> = targets
        .iter()
        .map(|&t| if t == IGNORE { 0.0 } else { 1.0 })
        .collect();
    let idx = Tensor::<2, Int>::from_data(TensorData::new(idx, [b, 1]), device);
    let logp = log_softmax(logits, 1).gather(1, idx);
    logp.reshape([b])
        .mul(Tensor::from_data(TensorData::new(w, [b]), device))
        .sum()
        .neg()
}

/// Index of the first maximum of a row.
fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (j, &v) in row.iter().enumerate() {
        if v > row[best] {
            best = j;
        }
    }
    best
}

/// Inverse-CDF draw from a probability row (zero entries are never drawn); returns the pick and
/// the row's entropy.
fn sample<R: Rng>(row: &[f32], rng: &mut R) -> (usize, f64) {
    let h: f64 = row
        .iter()
        .filter(|&&p| p > 0.0)
        .map(|&p| -(p as f64) * (p as f64).ln())
        .sum();
    let u: f32 = rng.random();
    let mut acc = 0f32;
    let mut pick = 0;
    for (j, &p) in row.iter().enumerate() {
        if p > 0.0 {
            pick = j;
            acc += p;
            if u < acc {
                break;
            }
        }
    }
    (pick, h)
}

/// Runs one rollout of `episodes` in `env` with `policy`. With `train_ml` the teacher labels
/// are computed and their summed CE returned; `rng` drives `Sample` feedback.
pub fn rollout<P: Policy, R: Rng>(
    policy: &P,
    env: &mut NavEnv,
    episodes: Vec<Episode>,
    settings: RolloutSettings,
    rng: &mut R,
) -> Result<RolloutOutput, AgentError> {
    let RolloutSettings {
        feedback,
        train_ml,
        max_action_len,
        train_rl,
    } = settings;
    let mut obs = env.reset(episodes)?;
    let b = obs.len();
    if b == 0 {
        return Err(AgentError::EmptyBatch);
    }
    let eps: Vec<Episode> = (0..b)
        .map(|i| env.episode(i).cloned())
        .collect::<Result<_, _>>()?;
    let mut states: Vec<P::State> = obs.iter().map(|ob| policy.start(ob)).collect();
    let mut paths: Vec<Vec<Vec<String>>> = obs
        .iter()
        .map(|ob| vec![vec![ob.viewpoint.clone()]])
        .collect();
    let instructions = policy.encode_instructions(&eps)?;

    let mut ended = vec![false; b];
    let mut ml_loss: Option<Tensor<1>> = None;
    let mut entropy = 0.0;
    let mut steps = 0;
    let mut rl = train_rl.then(|| RlTrace::start(&obs, &eps, env));
    for t in 0..max_action_len {
        steps += 1;

        // 1. the policy's scores
        let scores = policy.score(&instructions, &mut states, &obs, &ended, t, train_rl)?;
        let logits = scores.logits;
        let [_, n_actions] = logits.dims();
        let probs = host_f32(softmax(logits.clone(), 1))?;
        for i in 0..b {
            if !ended[i] {
                let row = &probs[i * n_actions..(i + 1) * n_actions];
                policy.observe_probs(&mut states[i], &obs[i], row);
            }
        }
        let host_logits = host_f32(logits.clone().detach())?;

        // 2. teacher labels and loss
        let mut targets = vec![IGNORE; b];
        if train_ml || feedback == Feedback::Teacher {
            let step = TeacherStep {
                t,
                imitation: feedback == Feedback::Teacher,
            };
            for i in 0..b {
                if ended[i] {
                    continue;
                }
                let env_distance =
                    |x: &str, y: &str| env.distance(i, x, y).unwrap_or(f64::INFINITY);
                let a = policy.teacher(&states[i], &obs[i], &eps[i], step, &env_distance);
                // a label on a masked (−inf) entry would give an infinite loss: ignore it
                targets[i] = if a >= 0 && host_logits[i * n_actions + a as usize].is_infinite() {
                    tracing::debug!(
                        item = i,
                        label = a,
                        "teacher label on a masked entry; ignored"
                    );
                    IGNORE
                } else {
                    a
                };
            }
            if train_ml {
                let ce = ce_sum(logits.clone(), &targets, &logits.device());
                ml_loss = Some(match ml_loss {
                    Some(l) => l + ce,
                    None => ce,
                });
            }
        }

        // 3. actions
        let mut a_t = vec![0usize; b];
        for i in 0..b {
            a_t[i] = match feedback {
                Feedback::Teacher => targets[i].max(0) as usize,
                Feedback::Argmax => argmax(&host_logits[i * n_actions..(i + 1) * n_actions]),
                Feedback::Sample => {
                    let (pick, h) = sample(&probs[i * n_actions..(i + 1) * n_actions], rng);
                    entropy += h / b as f64;
                    pick
                }
            };
        }
        if let Some(rl) = &mut rl {
            rl.record_step(
                logits.clone(),
                &a_t,
                feedback == Feedback::Sample,
                scores.states,
            )?;
        }
        let mut walks: Vec<Option<Vec<String>>> = vec![None; b];
        for i in 0..b {
            if ended[i] || (t == max_action_len - 1 && !P::MOVES_AT_LAST_STEP) {
                continue;
            }
            if let Move::Walk(p) = policy.decide(&states[i], &obs[i], &eps[i], feedback, a_t[i]) {
                walks[i] = Some(p);
            }
        }

        // 4. walk, and the final walk of the episodes that end now
        for i in 0..b {
            if let Some(p) = &walks[i] {
                env.move_along(i, p)?;
                paths[i].push(p.clone());
            }
        }
        for i in 0..b {
            if !ended[i]
                && walks[i].is_none()
                && let Some(p) = policy.final_walk(&states[i], &obs[i])
            {
                env.record(i, &p)?;
                paths[i].push(p);
            }
        }

        // 5. new observations
        obs = env.observations()?;
        for i in 0..b {
            if !ended[i] {
                policy.update(&mut states[i], &obs[i]);
            }
        }
        if let Some(rl) = &mut rl {
            let stopped: Vec<bool> = walks.iter().map(Option::is_none).collect();
            rl.record_rewards(&obs, &eps, &paths, &ended, &stopped, env, step_reward);
        }
        for i in 0..b {
            ended[i] |= walks[i].is_none();
        }
        if ended.iter().all(|&e| e) {
            break;
        }
    }
    if let Some(rl) = &mut rl {
        // one more pass at the final observations: the bootstrap states
        let last = policy.score(&instructions, &mut states, &obs, &ended, steps, true)?;
        rl.finish(last.states, &ended)?;
    }

    Ok(RolloutOutput {
        ml_loss,
        paths,
        instr_ids: eps.iter().map(|e| e.instr_id.clone()).collect(),
        entropy,
        steps,
        rl,
    })
}
