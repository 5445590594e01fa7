//! The navigation models a run can train, behind one type: DUET
//! (<https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vilmodel.py>) and HAMT with
//! its critic (<https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vilmodel_cmt.py>).
//! Everything model-specific that training, evaluation and export need is here: sizes, init,
//! official weights, the policy of a rollout.

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use obvln_agent::{
    AgentConfig, AgentError, DuetPolicy, Feedback, HamtAgentConfig, HamtPolicy, RolloutOutput,
    RolloutSettings,
};
use obvln_duet::{DuetConfig, GlocalTextPathNavCMT};
use obvln_env::{Episode, NavEnv};
use obvln_hamt::{Critic, HamtConfig, NavCMT};
use obvln_vlnbert::LoadReport;
use rand_chacha::ChaCha8Rng;

use crate::error::{Result, TrainError};

/// The sizes of a run's model (`model_config.json` of its checkpoints).
#[derive(Debug, Clone, PartialEq)]
pub enum NavigatorConfig {
    Duet(DuetConfig),
    Hamt(HamtConfig),
}

/// HAMT's navigator and critic, trained together (separate modules in the reference).
#[derive(Module, Debug)]
pub struct HamtPair {
    pub model: NavCMT,
    pub critic: Critic,
}

/// A run's model.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per run; both variants are about the same size
pub enum Navigator {
    Duet(GlocalTextPathNavCMT),
    Hamt(HamtPair),
}

impl NavigatorConfig {
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Duet(c) => Ok(c.validate()?),
            Self::Hamt(c) => Ok(c.validate()?),
        }
    }

    /// Seeded init (the device must be seeded by the caller).
    pub fn init(&self, device: &Device) -> Navigator {
        match self {
            Self::Duet(c) => Navigator::Duet(c.init(device)),
            Self::Hamt(c) => Navigator::Hamt(HamtPair {
                model: c.init(device),
                critic: c.init_critic(device),
            }),
        }
    }

    /// The JSON of the kind's config.
    pub fn to_json(&self) -> serde_json::Value {
        match self {
            Self::Duet(c) => serde_json::to_value(c),
            Self::Hamt(c) => serde_json::to_value(c),
        }
        .unwrap_or(serde_json::Value::Null)
    }

    /// Reads `model_config.json` of a checkpoint of kind `hamt` or not.
    pub fn from_json_file(path: &Path, hamt: bool) -> Result<Self> {
        Ok(if hamt {
            Self::Hamt(HamtConfig::from_json_file(path)?)
        } else {
            Self::Duet(DuetConfig::from_json_file(path)?)
        })
    }
}

/// Loads `file` into a module with its loader, then applies the strictness rule.
fn check_report(file: &Path, report: &LoadReport, strict: bool) -> Result<()> {
    if report.missing.is_empty() {
        return Ok(());
    }
    if strict {
        return Err(TrainError::checkpoint(
            file,
            format!(
                "{} model tensors missing, e.g. {}",
                report.missing.len(),
                report.missing[0]
            ),
        ));
    }
    tracing::warn!(
        missing = report.missing.len(),
        "weights missing in {}",
        file.display()
    );
    Ok(())
}

impl Navigator {
    /// Official weights from `file` (tensors it lacks keep their values: an error with `strict`).
    /// HAMT: the navigator must be complete under `strict`; a file without the critic (an
    /// official pretraining checkpoint) leaves the critic at its init.
    pub fn load_official(&mut self, file: &Path, strict: bool) -> Result<()> {
        let err = |e: String| TrainError::checkpoint(file, e);
        match self {
            Self::Duet(m) => {
                let r = m.load_official(file).map_err(|e| err(e.to_string()))?;
                check_report(file, &r, strict)
            }
            Self::Hamt(p) => {
                let r = p
                    .model
                    .load_official(file)
                    .map_err(|e| err(e.to_string()))?;
                check_report(file, &r, strict)?;
                let c = p
                    .critic
                    .load_official(file)
                    .map_err(|e| err(e.to_string()))?;
                if !c.missing.is_empty() {
                    tracing::info!(
                        "{}: no critic tensors; critic keeps its init",
                        file.display()
                    );
                }
                Ok(())
            }
        }
    }

    /// Safetensors bytes in the official key layout (HAMT: `vln_bert.*` and `state2value.*`).
    pub fn export_official_bytes(&self) -> Result<Vec<u8>> {
        Ok(match self {
            Self::Duet(m) => m.export_official_bytes()?,
            Self::Hamt(p) => obvln_hamt::weights::export_official_bytes(&p.model, Some(&p.critic))?,
        })
    }

    /// Writes [`Self::export_official_bytes`] atomically.
    pub fn export_official(&self, path: &Path) -> Result<()> {
        let bytes = self.export_official_bytes()?;
        obvln_io::atomic_write_bytes(path, &bytes)?;
        Ok(())
    }

    /// Gives every parameter an id derived from its module path.
    pub fn with_stable_ids(self) -> Self {
        match self {
            Self::Duet(m) => Self::Duet(crate::params::stable_param_ids(m)),
            Self::Hamt(p) => Self::Hamt(crate::params::stable_param_ids(p)),
        }
    }

    /// The model with its parameters on `device` (same parameter ids).
    pub fn fork(self, device: &Device) -> Self {
        match self {
            Self::Duet(m) => Self::Duet(m.fork(device)),
            Self::Hamt(p) => Self::Hamt(p.fork(device)),
        }
    }

    /// The model without autodiff (evaluation).
    pub fn valid(&self) -> Self {
        match self {
            Self::Duet(m) => Self::Duet(m.valid()),
            Self::Hamt(p) => Self::Hamt(p.valid()),
        }
    }

    /// True for HAMT.
    pub fn is_hamt(&self) -> bool {
        matches!(self, Self::Hamt(_))
    }

    /// One rollout with the model's policy.
    #[allow(clippy::too_many_arguments)]
    pub fn rollout(
        &self,
        agent: &AgentConfig,
        env: &mut NavEnv,
        episodes: Vec<Episode>,
        feedback: Feedback,
        train_ml: bool,
        train_rl: bool,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> std::result::Result<RolloutOutput, AgentError> {
        let settings = RolloutSettings {
            feedback,
            train_ml,
            max_action_len: agent.max_action_len,
            train_rl,
        };
        match self {
            Self::Duet(model) => {
                let policy = DuetPolicy {
                    model,
                    config: *agent,
                    device: device.clone(),
                };
                obvln_agent::rollout(&policy, env, episodes, settings, rng)
            }
            Self::Hamt(p) => {
                let policy = HamtPolicy {
                    model: &p.model,
                    config: HamtAgentConfig {
                        max_instr_len: agent.max_instr_len,
                    },
                    device: device.clone(),
                };
                obvln_agent::rollout(&policy, env, episodes, settings, rng)
            }
        }
    }
}
