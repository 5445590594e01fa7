//! Official checkpoints: load (safetensors with official keys, or torch `.pt` pretrained /
//! fine-tuned) through burn-store, and export back with official keys and PyTorch layouts.
//!
//! Key mapping is a handful of generic regex rules (no per-key table): Rust cannot name a field
//! `self` (→ `self_`) or `0` (`nn.Sequential` indices → `l0`, `l1`, …); burn-store's PyTorch
//! adapters transpose `Linear` weights and rename LayerNorm `weight/bias` ↔ `gamma/beta`.

use std::path::Path;

use burn::store::{
    BurnToPyTorchAdapter, KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore,
    SafetensorsStore,
};
use burn::tensor::Device;

use crate::{DuetConfig, DuetError, GlocalTextPathNavCMT};

/// Outcome of [`GlocalTextPathNavCMT::load_official`]; keys use official names.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// Model tensors loaded from the file.
    pub loaded: Vec<String>,
    /// Model tensors absent from the file (kept at their spec §2.4 initialisation).
    pub missing: Vec<String>,
    /// File tensors the model does not use (after prefix stripping), e.g. `lang_self_att.*`,
    /// `mlm_head.*`, `image_classifier.*`, optimizer or critic state.
    pub unused: Vec<String>,
}

/// Prefixes stripped from checkpoint keys: DDP `module.`, the fine-tune pickle
/// `{"vln_bert": {"state_dict": {"vln_bert.*"}}}` and the pretraining backbone `bert.`
/// (spec §2.2/§2.3; heads and `sap_fuse_linear` keep their names).
const PREFIX_RULE: (&str, &str) = (
    r"^(?:module\.)?(?:vln_bert\.)?(?:state_dict\.)?(?:module\.)?(?:vln_bert\.)?(?:module\.)?(?:bert\.)?",
    "",
);

/// Official → burn module path.
const LOAD_RULES: &[(&str, &str)] = &[
    (r"(^|\.)self\.", "${1}self_."),
    (r"\.net\.(\d+)\.", ".net.l${1}."),
    (
        r"(vp_pos_embeddings|gmap_pos_embeddings)\.(\d+)\.",
        "${1}.l${2}.",
    ),
];

/// Burn module path → official.
const EXPORT_RULES: &[(&str, &str)] = &[
    (r"(^|\.)self_\.", "${1}self."),
    (r"\.net\.l(\d+)\.", ".net.${1}."),
    (
        r"(vp_pos_embeddings|gmap_pos_embeddings)\.l(\d+)\.",
        "${1}.${2}.",
    ),
];

fn remapper(rules: &[(&str, &str)]) -> Result<KeyRemapper, DuetError> {
    let mut r = KeyRemapper::new();
    for (from, to) in rules {
        r = r
            .add_pattern(*from, *to)
            .map_err(|e| DuetError::Weights(format!("bad key pattern {from}: {e}")))?;
    }
    Ok(r)
}

fn load_remapper() -> Result<KeyRemapper, DuetError> {
    let mut rules = vec![PREFIX_RULE];
    rules.extend_from_slice(LOAD_RULES);
    remapper(&rules)
}

/// A remapped file key (as burn-store reports unused ones) → the name it has in the file
/// (after prefix stripping): the load rules undone, nothing else.
fn file_key(remapped: &str) -> String {
    let mut k = remapped.to_string();
    if let Ok(r) = remapper(EXPORT_RULES) {
        for (re, to) in r.to_regex_pairs() {
            k = re.replace_all(&k, to.as_str()).into_owned();
        }
    }
    k
}

/// Burn path (as reported by burn-store) → official key.
pub fn official_key(burn_path: &str) -> String {
    let mut k = file_key(burn_path);
    if let Some(stem) = k.strip_suffix(".gamma") {
        k = format!("{stem}.weight");
    } else if let Some(stem) = k.strip_suffix(".beta") {
        k = format!("{stem}.bias");
    }
    k
}

impl GlocalTextPathNavCMT {
    /// Loads official weights: `*.safetensors` with official keys, or a torch checkpoint
    /// (`.pt`/`.pth`/`.bin`, pretrained or fine-tuned). Tensors not in the file keep their current
    /// values; shape mismatches are errors.
    pub fn load_official(&mut self, path: &Path) -> Result<LoadReport, DuetError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if !path.exists() {
            return Err(DuetError::io(
                path,
                std::io::Error::from(std::io::ErrorKind::NotFound),
            ));
        }
        let result = if ext == "safetensors" {
            let mut store = SafetensorsStore::from_file(path)
                .with_from_adapter(PyTorchToBurnAdapter)
                .remap(load_remapper()?)
                .map_indices_contiguous(false)
                .allow_partial(true)
                .validate(true);
            self.load_from(&mut store)
                .map_err(|e| DuetError::Weights(format!("{}: {e}", path.display())))?
        } else {
            let mut store = PytorchStore::from_file(path)
                .remap(load_remapper()?)
                .map_indices_contiguous(false)
                .allow_partial(true)
                .validate(true);
            self.load_from(&mut store)
                .map_err(|e| DuetError::Weights(format!("{}: {e}", path.display())))?
        };
        if !result.errors.is_empty() {
            let msgs: Vec<String> = result.errors.iter().map(|e| e.to_string()).collect();
            return Err(DuetError::Weights(format!(
                "{}: {}",
                path.display(),
                msgs.join("; ")
            )));
        }
        let report = LoadReport {
            loaded: result.applied.iter().map(|k| official_key(k)).collect(),
            missing: result
                .missing
                .iter()
                .map(|(k, _)| official_key(k))
                .collect(),
            unused: result.unused.iter().map(|k| file_key(k)).collect(),
        };
        tracing::info!(
            file = %path.display(),
            loaded = report.loaded.len(),
            missing = report.missing.len(),
            unused = report.unused.len(),
            "loaded official DUET weights"
        );
        for k in &report.missing {
            tracing::warn!(key = %k, "missing in checkpoint, keeping initialisation");
        }
        Ok(report)
    }

    /// Serialises the parameters as safetensors with official keys and PyTorch layouts.
    pub fn export_official_bytes(&self) -> Result<Vec<u8>, DuetError> {
        let mut store = SafetensorsStore::from_bytes(None)
            .with_to_adapter(BurnToPyTorchAdapter)
            .remap(remapper(EXPORT_RULES)?);
        self.save_into(&mut store)
            .map_err(|e| DuetError::Weights(format!("export: {e}")))?;
        store
            .get_bytes()
            .map_err(|e| DuetError::Weights(format!("export: {e}")))
    }

    /// Writes [`Self::export_official_bytes`] to `path` atomically.
    pub fn export_official(&self, path: &Path) -> Result<(), DuetError> {
        let bytes = self.export_official_bytes()?;
        obvln_io::atomic_write_bytes(path, &bytes).map_err(|e| DuetError::Weights(e.to_string()))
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
