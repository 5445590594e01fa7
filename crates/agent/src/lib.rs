//! Navigation agents: a model-agnostic rollout loop and the policies that plug into it.
//!
//! * [`rollout`]: one batched rollout (feedback teacher / sample / argmax, teacher
//!   cross-entropy, sampling, entropy, ended flags, trajectories).
//! * [`policy`]: the [`Policy`] trait a model implements for the loop.
//! * [`duet`]: the DUET policy: graph map (`FloydGraph` / `GraphMap` replicated exactly), panorama
//!   tokens, teacher (`_teacher_action_r4r`), ObVLN virtual nodes.

pub mod duet;
pub mod policy;
pub mod rollout;

pub use duet::graph_map::{FloydGraph, GraphMap};
pub use duet::{AgentConfig, DuetPolicy, ExpertGoal, GraphMode};
pub use policy::{Move, Policy, TeacherStep};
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
}
