//! Fuzzed loaders of the training side: TOML configs, a checkpoint's `state.json`,
//! `model_config.json` and `model.safetensors`, and the official DUET / HAMT `.pt` checkpoints
//! (the committed torch fixtures); the loaders' errors are compared by their message. Same contract as `tests/fuzz_loaders.rs`: accepted, or an error
//! naming the file; never a panic, never a new file. `OBVLN_FUZZ_CASES` sets the cases per loader.

mod common;

use common::*;

use std::fs;
use std::path::{Path, PathBuf};

use burn::tensor::Device;
use obvln_tests::fuzz::{Format, fuzz_file};
use train::{Config, Navigator, NavigatorConfig, RunOptions, checkpoint};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

#[test]
fn toml_configs() {
    let mut bases: Vec<Vec<u8>> = fs::read_dir(workspace().join("configs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| fs::read(p).unwrap())
        .collect();
    bases.sort();
    assert!(bases.len() >= 6, "configs/ has {} files", bases.len());
    let dir = tempfile::tempdir().unwrap();
    let o = fuzz_file(
        "TOML config",
        dir.path(),
        "fuzzed.toml",
        Format::Toml,
        &bases,
        Config::load,
    );
    assert!(o.rejected > 0, "{o:?}");
}

/// A checkpoint of a 2-iteration tiny DUET run, copied to its own directory.
fn tiny_checkpoint(tmp: &Path) -> (PathBuf, Config) {
    let _g = serial();
    let root = world(tmp);
    let text = tiny_duet_toml(&root, &tmp.join("runs"), "fuzz", 2);
    let cfg = Config::from_toml(&text, Path::new("fuzz.toml")).unwrap();
    train::run(&cfg, &RunOptions::default()).unwrap();
    (cfg.run_dir().join("checkpoints").join("latest"), cfg)
}

/// `model_config.json` as eval and export read it: parsed and validated.
fn read_model_config(p: &Path) -> Result<NavigatorConfig, String> {
    let c = NavigatorConfig::from_json_file(p, false).map_err(|e| e.to_string())?;
    c.validate().map_err(|e| e.to_string())?;
    Ok(c)
}

/// Copies checkpoint `src` to `dst` (the fuzzed file is overwritten there).
fn copy_dir(src: &Path, dst: &Path) {
    fs::create_dir_all(dst).unwrap();
    for e in fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        fs::copy(&p, dst.join(p.file_name().unwrap())).unwrap();
    }
}

#[test]
fn checkpoint_state_model_config_and_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let (latest, _cfg) = tiny_checkpoint(tmp.path());

    let dir = tmp.path().join("state");
    copy_dir(&latest, &dir);
    let base = fs::read(dir.join(checkpoint::STATE_FILE)).unwrap();
    let o = fuzz_file(
        "state.json",
        &dir,
        checkpoint::STATE_FILE,
        Format::Json,
        &[base],
        |p: &Path| checkpoint::load_state(p.parent().unwrap()).map_err(|e| e.to_string()),
    );
    assert!(o.rejected > 0, "{o:?}");

    let dir = tmp.path().join("model_config");
    copy_dir(&latest, &dir);
    let base = fs::read(dir.join(checkpoint::MODEL_CONFIG_FILE)).unwrap();
    let o = fuzz_file(
        "model_config.json",
        &dir,
        checkpoint::MODEL_CONFIG_FILE,
        Format::Json,
        &[base],
        read_model_config,
    );
    assert!(o.rejected > 0, "{o:?}");

    let nav_config =
        NavigatorConfig::from_json_file(&latest.join(checkpoint::MODEL_CONFIG_FILE), false)
            .unwrap();
    let device = Device::flex();
    let mut model = nav_config.init(&device);
    let dir = tmp.path().join("weights");
    copy_dir(&latest, &dir);
    let base = fs::read(dir.join(checkpoint::MODEL_FILE)).unwrap();
    let o = fuzz_file(
        "checkpoint weights",
        &dir,
        checkpoint::MODEL_FILE,
        Format::Safetensors,
        &[base],
        |p: &Path| checkpoint::load_weights(p, &mut model, true).map_err(|e| e.to_string()),
    );
    assert!(o.rejected > 0, "{o:?}");
}

/// The official torch layouts: DUET's pretraining and fine-tuned checkpoints, HAMT's pretraining,
/// fine-tuned and DDP fine-tuned ones (the fixtures the weight tests load).
#[test]
fn official_torch_checkpoints() {
    let device = Device::flex();
    let models = workspace().join("models");
    let duet_config = obvln_duet::DuetConfig::from_json_file(
        &models.join("duet/tests/fixtures/h32_l2p1x2_sprel_fuse/config.json"),
    )
    .unwrap();
    let hamt_config = obvln_hamt::HamtConfig::from_json_file(
        &models.join("hamt/tests/fixtures/h32_l2x2_hp2/config.json"),
    )
    .unwrap();
    for (label, config, files) in [
        (
            "DUET .pt",
            NavigatorConfig::Duet(duet_config),
            &["pretrained.pt", "finetuned.pt"][..],
        ),
        (
            "HAMT .pt",
            NavigatorConfig::Hamt(hamt_config),
            &["pretrained.pt", "finetuned.pt", "finetuned_ddp.pt"][..],
        ),
    ] {
        let kind = if label.starts_with("DUET") {
            "duet"
        } else {
            "hamt"
        };
        let bases: Vec<Vec<u8>> = files
            .iter()
            .map(|f| fs::read(models.join(kind).join("tests/data/pt").join(f)).unwrap())
            .collect();
        let mut model: Navigator = config.init(&device);
        let dir = tempfile::tempdir().unwrap();
        let o = fuzz_file(
            label,
            dir.path(),
            "official.pt",
            Format::Binary,
            &bases,
            |p: &Path| model.load_official(p, true).map_err(|e| e.to_string()),
        );
        assert!(o.rejected > 0, "{label}: {o:?}");
    }
}
