//! Official HAMT checkpoints, through the generic loader of [`obvln_vlnbert::weights`]:
//! - safetensors with the fine-tuned keys (`vln_bert.*` for NavCMT, `state2value.*` for the
//!   critic; one file may hold both);
//! - the pretraining checkpoint (`model_step_130000.pt`: `bert.*` → NavCMT, top-level
//!   `next_action.*` → `next_action.*`, the other heads reported unused), as
//!   `get_vlnbert_models` in
//!   <https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/models/vlnbert_init.py> maps it;
//! - the fine-tuned pickle `{'vln_bert': {'state_dict'}, 'critic': {'state_dict'}}` of
//!   `Seq2SeqCMTAgent.save` (<https://github.com/cshizhe/VLN-HAMT/blob/c8b9ee1/finetune_src/r2r/agent_cmt.py>),
//!   DDP's `module.` stripped.
//!
//! Export writes the official layout (`vln_bert.*` and `state2value.*`, PyTorch layouts).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use obvln_vlnbert::weights::{self as shared, KeyRules, WeightsError};
use safetensors::SafeTensors;

use crate::{Critic, HamtConfig, HamtError, LoadReport, NavCMT, VlnBertError};

/// Prefixes stripped from NavCMT keys: the fine-tune pickle's `vln_bert.state_dict.`, DDP
/// `module.`, the wrapper attribute `vln_bert.` and the pretraining backbone `bert.`.
const NAVCMT_PREFIX: &str =
    r"^(?:module\.)?(?:vln_bert\.)?(?:state_dict\.)?(?:module\.)?(?:vln_bert\.)?(?:bert\.)?";

/// Prefixes stripped from critic keys: the pickle's `critic.state_dict.` and DDP `module.`.
const CRITIC_PREFIX: &str = r"^(?:module\.)?(?:critic\.)?(?:state_dict\.)?(?:module\.)?";

/// NavCMT's rules: the generic BERT rules (`self`, `net.N`), its checkpoint prefixes, and the
/// `vln_bert.` prefix on export.
pub fn navcmt_key_rules() -> KeyRules {
    KeyRules::bert()
        .with_prefix(NAVCMT_PREFIX)
        .with_export_prefix("vln_bert.")
}

/// The critic's rules (`state2value.N`).
pub fn critic_key_rules() -> KeyRules {
    KeyRules::bert()
        .with_sequential(&["state2value"])
        .with_prefix(CRITIC_PREFIX)
}

/// Burn path → official NavCMT key (without `vln_bert.`).
pub fn official_key(burn_path: &str) -> String {
    navcmt_key_rules().official_key(burn_path)
}

impl NavCMT {
    /// Loads official weights (see the module docs). Tensors not in the file keep their current
    /// values; shape mismatches are errors naming the file and tensor.
    pub fn load_official(&mut self, path: &Path) -> Result<LoadReport, HamtError> {
        Ok(shared::load_official(self, path, &navcmt_key_rules())?)
    }

    /// Safetensors bytes with keys `vln_bert.*`.
    pub fn export_official_bytes(&self) -> Result<Vec<u8>, HamtError> {
        Ok(shared::export_official_bytes(self, &navcmt_key_rules())?)
    }
}

impl Critic {
    /// Loads `state2value.*` from a safetensors file or a torch checkpoint (fine-tuned pickle).
    pub fn load_official(&mut self, path: &Path) -> Result<LoadReport, HamtError> {
        Ok(shared::load_official(self, path, &critic_key_rules())?)
    }

    /// Safetensors bytes with keys `state2value.*`.
    pub fn export_official_bytes(&self) -> Result<Vec<u8>, HamtError> {
        Ok(shared::export_official_bytes(self, &critic_key_rules())?)
    }
}

/// Reports of [`HamtConfig::init_official`]. File tensors neither module takes are listed once,
/// in `navcmt.unused`.
#[derive(Debug, Clone, PartialEq)]
pub struct HamtLoadReport {
    pub navcmt: LoadReport,
    pub critic: LoadReport,
}

impl HamtConfig {
    /// `init` + `init_critic`, then both load from `path` (a file without critic tensors leaves
    /// the critic at its init, reported as missing).
    pub fn init_official(
        &self,
        path: &Path,
        device: &Device,
    ) -> Result<(NavCMT, Critic, HamtLoadReport), HamtError> {
        let mut model = self.init(device);
        let mut critic = self.init_critic(device);
        let mut navcmt = model.load_official(path)?;
        let mut critic_report = critic.load_official(path)?;
        navcmt.unused.retain(|k| {
            !critic_report
                .loaded
                .iter()
                .any(|c| k == c || k.ends_with(&format!(".{c}")))
        });
        critic_report.unused.clear();
        Ok((
            model,
            critic,
            HamtLoadReport {
                navcmt,
                critic: critic_report,
            },
        ))
    }
}

/// Name, dtype, shape and bytes of one tensor.
type OwnedTensor = (String, safetensors::Dtype, Vec<usize>, Vec<u8>);

/// Safetensors bytes of the official fine-tuned layout: NavCMT under `vln_bert.` and, if given,
/// the critic's `state2value.*`.
pub fn export_official_bytes(
    model: &NavCMT,
    critic: Option<&Critic>,
) -> Result<Vec<u8>, HamtError> {
    let nav = model.export_official_bytes()?;
    let Some(critic) = critic else {
        return Ok(nav);
    };
    let crit = critic.export_official_bytes()?;
    let parse = |bytes: &[u8]| -> Result<Vec<OwnedTensor>, HamtError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| export_err(e.to_string()))?;
        Ok(st
            .tensors()
            .into_iter()
            .map(|(k, v)| (k, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
            .collect())
    };
    let mut all = parse(&nav)?;
    all.extend(parse(&crit)?);
    let views = all
        .iter()
        .map(|(k, dt, s, b)| {
            safetensors::tensor::TensorView::new(*dt, s.clone(), b)
                .map(|v| (k.clone(), v))
                .map_err(|e| export_err(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let meta = HashMap::from([("format".to_string(), "pt".to_string())]);
    safetensors::serialize(views, Some(meta)).map_err(|e| export_err(e.to_string()))
}

fn export_err(problem: String) -> HamtError {
    HamtError::Export { problem }
}

/// Writes [`export_official_bytes`] to `path` atomically.
pub fn export_official(
    model: &NavCMT,
    critic: Option<&Critic>,
    path: &Path,
) -> Result<(), HamtError> {
    let bytes = export_official_bytes(model, critic)?;
    obvln_io::atomic_write_bytes(path, &bytes).map_err(|e| {
        HamtError::VlnBert(VlnBertError::Weights {
            file: PathBuf::from(path),
            source: WeightsError::Write(e),
        })
    })
}
