//! Official checkpoints for any module: load (safetensors with official keys, or torch
//! `.pt`/`.pth`/`.bin`) through burn-store, and export back with official keys and PyTorch layouts.
//!
//! Key mapping is a handful of regex rules (no per-key table), [`KeyRules`]: Rust cannot name a
//! field `self` (→ `self_`) or `0` (`nn.Sequential` indices → `l0`, `l1`, …); each model adds the
//! names of its own `nn.Sequential` modules and the prefixes its checkpoints carry. burn-store's
//! PyTorch adapters transpose `Linear` weights and rename LayerNorm `weight/bias` ↔ `gamma/beta`.

use std::path::{Path, PathBuf};

use burn::store::{
    ApplyError, BurnToPyTorchAdapter, KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter,
    PytorchStore, PytorchStoreError, SafetensorsStore, SafetensorsStoreError,
};

use crate::VlnBertError;

/// Outcome of [`load_official`]; keys use official names.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// Model tensors loaded from the file.
    pub loaded: Vec<String>,
    /// Model tensors absent from the file (kept at their `BertPreTrainedModel._init_weights`
    /// initialisation).
    pub missing: Vec<String>,
    /// File tensors the model does not use (after prefix stripping), e.g. pretraining heads,
    /// optimizer or critic state.
    pub unused: Vec<String>,
}

/// What went wrong reading or writing a checkpoint (the file, if any, is in [`VlnBertError`]).
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error(transparent)]
    Safetensors(#[from] SafetensorsStoreError),
    #[error(transparent)]
    Pytorch(#[from] PytorchStoreError),
    /// Tensors the file has but cannot be applied (shape or dtype mismatch, …).
    #[error("{}", .0.iter().map(ToString::to_string).collect::<Vec<_>>().join("; "))]
    Apply(Vec<ApplyError>),
    /// The caller required every model tensor to be in the file.
    #[error("{count} model tensors missing from the file, e.g. {first}")]
    Missing { count: usize, first: String },
    #[error(transparent)]
    Write(#[from] obvln_io::IoError),
}

/// Official ↔ burn key rules of one model: regex `(pattern, replacement)` pairs applied in order.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyRules {
    /// Official → burn module path.
    load: Vec<(String, String)>,
    /// Burn module path → official.
    export: Vec<(String, String)>,
    /// Prepended to every exported key (a wrapper's attribute name, e.g. HAMT's `vln_bert.`).
    export_prefix: String,
}

impl Default for KeyRules {
    fn default() -> Self {
        Self::bert()
    }
}

impl KeyRules {
    /// The rules every BERT-based model needs: `self` ↔ `self_` and `net.N` ↔ `net.lN`.
    pub fn bert() -> Self {
        let s = |a: &str, b: &str| (a.to_string(), b.to_string());
        Self {
            load: vec![
                s(r"(^|\.)self\.", "${1}self_."),
                s(r"\.net\.(\d+)\.", ".net.l${1}."),
            ],
            export: vec![
                s(r"(^|\.)self_\.", "${1}self."),
                s(r"\.net\.l(\d+)\.", ".net.${1}."),
            ],
            export_prefix: String::new(),
        }
    }

    /// Exported keys get `prefix` in front (load rules should strip it, [`Self::with_prefix`]).
    /// Report keys ([`Self::official_key`]) stay without it.
    pub fn with_export_prefix(mut self, prefix: &str) -> Self {
        self.export_prefix = prefix.to_string();
        self
    }

    /// Adds `name.N` ↔ `name.lN` for the model's `nn.Sequential` modules named `names`.
    pub fn with_sequential(mut self, names: &[&str]) -> Self {
        let alt = names.join("|");
        self.load
            .push((format!(r"({alt})\.(\d+)\."), "${1}.l${2}.".into()));
        self.export
            .push((format!(r"({alt})\.l(\d+)\."), "${1}.${2}.".into()));
        self
    }

    /// Strips `pattern` (a regex matched at the start of the key) from checkpoint keys before the
    /// other load rules, e.g. DDP's `module.` or a wrapper's attribute name.
    pub fn with_prefix(mut self, pattern: &str) -> Self {
        let anchored = if pattern.starts_with('^') {
            pattern.to_string()
        } else {
            format!("^{pattern}")
        };
        self.load.insert(0, (anchored, String::new()));
        self
    }

    fn remapper(rules: &[(String, String)]) -> Result<KeyRemapper, VlnBertError> {
        let mut r = KeyRemapper::new();
        for (from, to) in rules {
            r = r
                .add_pattern(from, to.as_str())
                .map_err(|e| VlnBertError::KeyPattern {
                    pattern: from.clone(),
                    problem: e.to_string(),
                })?;
        }
        Ok(r)
    }

    /// Remapper of official keys to burn paths (prefixes stripped first).
    pub fn load_remapper(&self) -> Result<KeyRemapper, VlnBertError> {
        Self::remapper(&self.load)
    }

    /// Remapper of burn paths to official keys, with the export prefix.
    pub fn export_remapper(&self) -> Result<KeyRemapper, VlnBertError> {
        let mut rules = self.export.clone();
        if !self.export_prefix.is_empty() {
            rules.push(("^".into(), regex_escape_replacement(&self.export_prefix)));
        }
        Self::remapper(&rules)
    }

    /// Remapper of burn paths to official keys without the export prefix.
    fn unprefixed_export_remapper(&self) -> Result<KeyRemapper, VlnBertError> {
        Self::remapper(&self.export)
    }

    /// A remapped file key (as burn-store reports unused ones) → the name it has in the file
    /// (after prefix stripping): the load rules undone, nothing else.
    pub fn file_key(&self, remapped: &str) -> String {
        let mut k = remapped.to_string();
        if let Ok(r) = self.unprefixed_export_remapper() {
            for (re, to) in r.to_regex_pairs() {
                k = re.replace_all(&k, to.as_str()).into_owned();
            }
        }
        k
    }

    /// Burn path (as reported by burn-store) → official key (LayerNorm `gamma/beta` →
    /// `weight/bias`).
    pub fn official_key(&self, burn_path: &str) -> String {
        let mut k = self.file_key(burn_path);
        if let Some(stem) = k.strip_suffix(".gamma") {
            k = format!("{stem}.weight");
        } else if let Some(stem) = k.strip_suffix(".beta") {
            k = format!("{stem}.bias");
        }
        k
    }
}

/// `s` as a literal regex replacement (`$` doubled).
fn regex_escape_replacement(s: &str) -> String {
    s.replace('$', "$$")
}

fn weights_err(file: &Path) -> impl Fn(WeightsError) -> VlnBertError + '_ {
    move |source| VlnBertError::Weights {
        file: file.to_path_buf(),
        source,
    }
}

/// Loads official weights into `module`: `*.safetensors` with official keys, or a torch checkpoint
/// (`.pt`/`.pth`/`.bin`). Tensors not in the file keep their current values; shape mismatches are
/// errors naming the file and the tensor.
pub fn load_official<M: ModuleSnapshot>(
    module: &mut M,
    path: &Path,
    rules: &KeyRules,
) -> Result<LoadReport, VlnBertError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    if !path.exists() {
        return Err(VlnBertError::io(
            path,
            std::io::Error::from(std::io::ErrorKind::NotFound),
        ));
    }
    let bad = weights_err(path);
    let result = if ext == "safetensors" {
        let mut store = SafetensorsStore::from_file(path)
            .with_from_adapter(PyTorchToBurnAdapter)
            .remap(rules.load_remapper()?)
            .map_indices_contiguous(false)
            .allow_partial(true)
            .validate(true);
        module
            .load_from(&mut store)
            .map_err(|e| bad(WeightsError::Safetensors(e)))?
    } else {
        let mut store = PytorchStore::from_file(path)
            .remap(rules.load_remapper()?)
            .map_indices_contiguous(false)
            .allow_partial(true)
            .validate(true);
        module
            .load_from(&mut store)
            .map_err(|e| bad(WeightsError::Pytorch(e)))?
    };
    if !result.errors.is_empty() {
        return Err(bad(WeightsError::Apply(result.errors)));
    }
    let report = LoadReport {
        loaded: result
            .applied
            .iter()
            .map(|k| rules.official_key(k))
            .collect(),
        missing: result
            .missing
            .iter()
            .map(|(k, _)| rules.official_key(k))
            .collect(),
        unused: result.unused.iter().map(|k| rules.file_key(k)).collect(),
    };
    tracing::info!(
        file = %path.display(),
        loaded = report.loaded.len(),
        missing = report.missing.len(),
        unused = report.unused.len(),
        "loaded official weights"
    );
    for k in &report.missing {
        tracing::warn!(key = %k, "missing in checkpoint, keeping initialisation");
    }
    Ok(report)
}

impl LoadReport {
    /// Error unless every model tensor was in `file`.
    pub fn require_complete(&self, file: &Path) -> Result<(), VlnBertError> {
        match self.missing.first() {
            None => Ok(()),
            Some(first) => Err(VlnBertError::Weights {
                file: file.to_path_buf(),
                source: WeightsError::Missing {
                    count: self.missing.len(),
                    first: first.clone(),
                },
            }),
        }
    }
}

/// Serialises `module`'s parameters as safetensors with official keys and PyTorch layouts.
pub fn export_official_bytes<M: ModuleSnapshot>(
    module: &M,
    rules: &KeyRules,
) -> Result<Vec<u8>, VlnBertError> {
    let export = |source| VlnBertError::Export { source };
    let mut store = SafetensorsStore::from_bytes(None)
        .with_to_adapter(BurnToPyTorchAdapter)
        .remap(rules.export_remapper()?);
    module
        .save_into(&mut store)
        .map_err(|e| export(WeightsError::Safetensors(e)))?;
    store
        .get_bytes()
        .map_err(|e| export(WeightsError::Safetensors(e)))
}

/// Writes [`export_official_bytes`] to `path` atomically.
pub fn export_official<M: ModuleSnapshot>(
    module: &M,
    path: &Path,
    rules: &KeyRules,
) -> Result<(), VlnBertError> {
    let bytes = export_official_bytes(module, rules)?;
    obvln_io::atomic_write_bytes(path, &bytes).map_err(|e| VlnBertError::Weights {
        file: PathBuf::from(path),
        source: WeightsError::Write(e),
    })
}
