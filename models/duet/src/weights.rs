//! Official DUET checkpoints: load (safetensors with official keys, or torch `.pt` pretrained /
//! fine-tuned) and export back with official keys and PyTorch layouts, through the generic
//! loader of [`obvln_vlnbert::weights`] with DUET's own key rules ([`duet_key_rules`]).

use std::path::Path;

use burn::tensor::Device;
use obvln_vlnbert::weights::{self as shared, KeyRules};

use crate::{DuetConfig, DuetError, GlocalTextPathNavCMT, LoadReport};

/// Prefixes stripped from checkpoint keys: DDP `module.`, the fine-tune pickle
/// `{"vln_bert": {"state_dict": {"vln_bert.*"}}}` and the pretraining backbone `bert.`
/// (`get_vlnbert_models` in
/// <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/vlnbert_init.py>, the
/// `VLNBert` wrapper in <https://github.com/cshizhe/VLN-DUET/blob/93e8b23/map_nav_src/models/model.py>;
/// heads and `sap_fuse_linear` keep their names).
const PREFIX_RULE: &str = r"^(?:module\.)?(?:vln_bert\.)?(?:state_dict\.)?(?:module\.)?(?:vln_bert\.)?(?:module\.)?(?:bert\.)?";

/// DUET's `nn.Sequential` modules besides `*.net` (their `.N` children are `.lN` here).
const SEQUENTIAL: [&str; 2] = ["vp_pos_embeddings", "gmap_pos_embeddings"];

/// The generic BERT rules plus DUET's Sequential modules and checkpoint prefixes.
pub fn duet_key_rules() -> KeyRules {
    KeyRules::bert()
        .with_sequential(&SEQUENTIAL)
        .with_prefix(PREFIX_RULE)
}

/// Burn path (as reported by burn-store) → official key.
pub fn official_key(burn_path: &str) -> String {
    duet_key_rules().official_key(burn_path)
}

impl GlocalTextPathNavCMT {
    /// Loads official weights: `*.safetensors` with official keys, or a torch checkpoint
    /// (`.pt`/`.pth`/`.bin`, pretrained or fine-tuned). Tensors not in the file keep their current
    /// values; shape mismatches are errors.
    pub fn load_official(&mut self, path: &Path) -> Result<LoadReport, DuetError> {
        Ok(shared::load_official(self, path, &duet_key_rules())?)
    }

    /// Serialises the parameters as safetensors with official keys and PyTorch layouts.
    pub fn export_official_bytes(&self) -> Result<Vec<u8>, DuetError> {
        Ok(shared::export_official_bytes(self, &duet_key_rules())?)
    }

    /// Writes [`Self::export_official_bytes`] to `path` atomically.
    pub fn export_official(&self, path: &Path) -> Result<(), DuetError> {
        Ok(shared::export_official(self, path, &duet_key_rules())?)
    }
}

impl DuetConfig {
    /// `init` then [`GlocalTextPathNavCMT::load_official`].
    pub fn init_official(
        &self,
        path: &Path,
        device: &Device,
    ) -> Result<(GlocalTextPathNavCMT, LoadReport), DuetError> {
        let mut model = self.init(device);
        let report = model.load_official(path)?;
        Ok((model, report))
    }
}
