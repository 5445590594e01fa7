//! The DUET navigation agent: graph map, rollout, teacher, ObVLN curriculum and virtual nodes.
//!
//! * [`graph_map`]: `FloydGraph` / `GraphMap` replicated exactly (no burn imports).
//! * [`teacher`]: teacher actions (`_teacher_action_r4r`).
//! * [`sampling`]: Table 3 sampling strategies and the curriculum α(t).
//! * [`rollout`]: one batched rollout (`GMapNavAgent.rollout`).
//! * [`params`]: deterministic parameter ids and global grad-norm clipping.

pub mod graph_map;
pub mod params;
pub mod rollout;
pub mod sampling;
pub mod teacher;

pub use graph_map::{FloydGraph, GraphMap};
pub use rollout::{AgentConfig, ExpertGoal, Feedback, GraphMode, RolloutOutput, ce_sum, rollout};
pub use sampling::{CurriculumUnit, Strategy};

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
