//! Checkpoints: a directory `{model.safetensors (official keys), optimizer.bpk (burn's AdamW
//! state, burnpack), state.json (step, data cursors, RNG seed, best scores), config.toml}` that is
//! replaced atomically (written beside it, then renamed).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;
use obvln_duet::GlocalTextPathNavCMT;
use serde::{Deserialize, Serialize};

use crate::data::Cursor;

/// Everything besides the tensors that a resumed run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimizer iterations done.
    pub step: u64,
    pub seed: u64,
    /// Training-env resets so far (the released curriculum's t).
    pub resets: u64,
    pub cursor: Cursor,
    pub aug_cursor: Cursor,
    /// Best SPL per key (`"<split>/<set>"`, `"avg_val_unseen"`) and the step it was reached at.
    pub best: BTreeMap<String, (f64, u64)>,
}

impl TrainState {
    pub fn new(seed: u64) -> Self {
        Self {
            step: 0,
            seed,
            resets: 0,
            cursor: Cursor { epoch: 0, ix: 0 },
            aug_cursor: Cursor { epoch: 0, ix: 0 },
            best: BTreeMap::new(),
        }
    }
}

pub const MODEL_FILE: &str = "model.safetensors";
pub const OPTIM_FILE: &str = "optimizer.bpk";
pub const STATE_FILE: &str = "state.json";
pub const CONFIG_FILE: &str = "config.toml";
/// The model sizes (`DuetConfig`, official field names), for tools that rebuild the model.
pub const MODEL_CONFIG_FILE: &str = "model_config.json";

/// Writes a checkpoint directory atomically: everything goes to `<dir>.tmp.<pid>` first; the old
/// directory is replaced only when all files are complete.
pub fn save(
    dir: &Path,
    model: &GlocalTextPathNavCMT,
    model_config: &obvln_duet::DuetConfig,
    optim: Option<&ModuleOptimizer>,
    state: &TrainState,
    config_toml: &str,
) -> Result<()> {
    let name = dir
        .file_name()
        .context("checkpoint dir has no name")?
        .to_string_lossy()
        .to_string();
    let parent = dir
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    fs::create_dir_all(&parent).with_context(|| format!("creating {}", parent.display()))?;
    let tmp = parent.join(format!(".{name}.tmp.{}", std::process::id()));
    let _ = fs::remove_dir_all(&tmp);
    let result = (|| -> Result<()> {
        fs::create_dir_all(&tmp)?;
        let bytes = model.export_official_bytes()?;
        obvln_io::atomic_write_bytes(&tmp.join(MODEL_FILE), &bytes)?;
        if let Some(o) = optim {
            let ob = o
                .into_bytes()
                .map_err(|e| anyhow::anyhow!("optimizer state: {e}"))?;
            obvln_io::atomic_write_bytes(&tmp.join(OPTIM_FILE), &ob)?;
        }
        obvln_io::atomic_write_json(&tmp.join(STATE_FILE), state, Some(2))?;
        obvln_io::atomic_write_bytes(&tmp.join(CONFIG_FILE), config_toml.as_bytes())?;
        obvln_io::atomic_write_json(&tmp.join(MODEL_CONFIG_FILE), model_config, Some(2))?;
        Ok(())
    })();
    if let Err(e) = result {
        let _ = fs::remove_dir_all(&tmp);
        return Err(e.context(format!("writing checkpoint {}", dir.display())));
    }
    let old = parent.join(format!(".{name}.old.{}", std::process::id()));
    if dir.exists() {
        fs::rename(dir, &old).with_context(|| format!("replacing {}", dir.display()))?;
    }
    fs::rename(&tmp, dir).with_context(|| format!("replacing {}", dir.display()))?;
    let _ = fs::remove_dir_all(&old);
    Ok(())
}

/// Reads `state.json` of a checkpoint.
pub fn load_state(dir: &Path) -> Result<TrainState> {
    Ok(obvln_io::read_json(&dir.join(STATE_FILE))?)
}

/// Loads the model weights of a checkpoint into `model` (ids are kept).
pub fn load_model(dir: &Path, model: &mut GlocalTextPathNavCMT) -> Result<()> {
    let f = dir.join(MODEL_FILE);
    let report = model.load_official(&f)?;
    if !report.missing.is_empty() {
        anyhow::bail!(
            "{}: {} model tensors missing, e.g. {}",
            f.display(),
            report.missing.len(),
            report.missing[0]
        );
    }
    Ok(())
}

/// Restores the optimizer state of a checkpoint.
pub fn load_optimizer(dir: &Path, optim: ModuleOptimizer) -> Result<ModuleOptimizer> {
    let f = dir.join(OPTIM_FILE);
    let bytes = fs::read(&f).with_context(|| format!("reading {}", f.display()))?;
    optim
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))
}
