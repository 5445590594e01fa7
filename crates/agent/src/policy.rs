//! What a model contributes to a rollout (burn-rl's environment / policy split): the
//! model-agnostic loop in [`crate::rollout`] drives any [`Policy`].

use burn::tensor::Tensor;
use obvln_env::{Episode, Observation};

use crate::AgentError;
use crate::rollout::Feedback;

/// The step and mode a teacher label is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TeacherStep {
    /// Step index (0 = first decision).
    pub t: usize,
    /// Teacher forcing: follow the episode path by step index; otherwise the expert policy.
    pub imitation: bool,
}

/// What a chosen action does in the environment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Move {
    /// The episode ends here.
    Stop,
    /// Walk these nodes, in order (the current node excluded), and take the next decision there.
    Walk(Vec<String>),
}

/// What a policy scores at one step.
#[derive(Debug, Clone)]
pub struct Scores {
    /// `[B, A]` logits of this step's actions (−inf = not allowed).
    pub logits: Tensor<2>,
    /// `[B, D]` the state a critic values (A2C); `None` for policies without one.
    pub states: Option<Tensor<2>>,
}

impl Scores {
    /// Logits only.
    pub fn logits(logits: Tensor<2>) -> Self {
        Self {
            logits,
            states: None,
        }
    }
}

/// A navigation model as the rollout sees it: per-episode state, the instruction encoded once,
/// the scores of the current step's actions, and what an action does.
pub trait Policy {
    /// Per-episode state carried from step to step (DUET: its graph map).
    type State;
    /// Whether the action of the last allowed step is still executed (HAMT moves at step
    /// `max_action_len − 1`; DUET stops there).
    const MOVES_AT_LAST_STEP: bool = false;
    /// The batch's encoded instructions (computed once per rollout).
    type Instructions;

    /// The state at the episode's first observation.
    fn start(&self, ob: &Observation) -> Self::State;

    /// Encodes the batch's instructions.
    fn encode_instructions(&self, episodes: &[Episode]) -> Result<Self::Instructions, AgentError>;

    /// This step's [`Scores`]. Items that have `ended` are scored too (their rows are ignored),
    /// but their state must not change. With `with_states` the critic states are returned too.
    fn score(
        &self,
        instructions: &Self::Instructions,
        states: &mut [Self::State],
        obs: &[Observation],
        ended: &[bool],
        t: usize,
        with_states: bool,
    ) -> Result<Scores, AgentError>;

    /// Sees the softmax row of an item that has not ended (DUET records its stop score).
    fn observe_probs(&self, _state: &mut Self::State, _ob: &Observation, _probs: &[f32]) {}

    /// The teacher's action index for an item that has not ended, or [`crate::IGNORE`].
    /// `env_distance(a, b)` is the episode's true (obstructed) shortest distance.
    fn teacher(
        &self,
        state: &Self::State,
        ob: &Observation,
        episode: &Episode,
        step: TeacherStep,
        env_distance: &dyn Fn(&str, &str) -> f64,
    ) -> i64;

    /// What action `a` (chosen under `feedback`) does for an item that has not ended.
    fn decide(
        &self,
        state: &Self::State,
        ob: &Observation,
        episode: &Episode,
        feedback: Feedback,
        a: usize,
    ) -> Move;

    /// The walk recorded when an episode ends (DUET: back to the map's best stop node).
    fn final_walk(&self, _state: &Self::State, _ob: &Observation) -> Option<Vec<String>> {
        None
    }

    /// The state after the environment moved (an item that has not ended).
    fn update(&self, state: &mut Self::State, ob: &Observation);
}

/// The batch's instructions as `[B, Lt]` ids (padded with 0) and validity masks, each cut to
/// `max_len` tokens (`Lt` = the longest kept, at least 1) — the `_language_variable` of both
/// reference agents.
pub fn instruction_batch(
    episodes: &[Episode],
    max_len: usize,
    device: &burn::tensor::Device,
) -> (Tensor<2, burn::tensor::Int>, Tensor<2, burn::tensor::Bool>) {
    use burn::tensor::TensorData;
    let b = episodes.len();
    let lt = episodes
        .iter()
        .map(|e| e.instr_encoding.len().min(max_len))
        .max()
        .unwrap_or(1)
        .max(1);
    let mut ids = vec![0i64; b * lt];
    let mut mask = vec![false; b * lt];
    for (i, e) in episodes.iter().enumerate() {
        for (j, &tok) in e.instr_encoding.iter().take(max_len).enumerate() {
            ids[i * lt + j] = tok as i64;
            mask[i * lt + j] = true;
        }
    }
    (
        Tensor::from_data(TensorData::new(ids, [b, lt]), device),
        Tensor::from_data(TensorData::new(mask, [b, lt]), device),
    )
}
