//! Navigation agents: a model-agnostic rollout loop and the policies that plug into it.
//!
//! * [`rollout`]: one batched rollout (feedback teacher / sample / argmax, teacher
//!   cross-entropy, sampling, entropy, ended flags, trajectories).
//! * [`policy`]: the [`Policy`] trait a model implements for the loop.
//! * [`duet`]: the DUET policy: graph map (`FloydGraph` / `GraphMap` replicated exactly), panorama
//!   tokens, teacher (`_teacher_action_r4r`), ObVLN virtual nodes.
//! * [`hamt`]: the HAMT policy: observation tokens, one history token per move, teacher by step.
//! * [`a2c`]: HAMT's shaped rewards, the per-step RL trace and the actor-critic loss.
//! * [`timing`]: the model-call clock that splits a rollout's time into model and host work.

pub mod a2c;
pub mod duet;
pub mod hamt;
pub mod policy;
pub mod rollout;
pub mod timing;

pub use a2c::{
    A2cSettings, Normalize, RlTrace, StepAction, a2c_loss, discounted_returns, step_reward,
};
pub use duet::graph_map::{FloydGraph, GraphMap};
pub use duet::{AgentConfig, DuetPolicy, ExpertGoal, GraphMode};
pub use hamt::{HamtAgentConfig, HamtPolicy};
pub use policy::{Move, Policy, Scores, TeacherStep};
pub use rollout::{Feedback, IGNORE, RolloutOutput, RolloutSettings, ce_sum, rollout};

/// Errors of the agent.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("empty batch")]
    EmptyBatch,
    #[error("tensor readback: {0}")]
    Tensor(String),
    #[error(transparent)]
    Env(#[from] obvln_env::EnvError),
    #[error(transparent)]
    Model(#[from] obvln_duet::DuetError),
    #[error(transparent)]
    Hamt(#[from] obvln_hamt::HamtError),
}
