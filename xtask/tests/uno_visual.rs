//! `cargo xtask uno-visual` as a process on a synthetic world: steps 01–06 and the (tiny, seeded)
//! ViT features for the first entries, an output store of the world's feature width, a resumed
//! rerun that redoes nothing, and a clear error for a data root without block_edge_list.json.
#![cfg(feature = "model")]

use std::process::Command;

use obvln_data::features::{InpaintStore, SafetensorsFeatureStore};

fn xtask(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .env_remove(obvln_io::DATA_DIR_ENV)
        .output()
        .expect("run xtask")
}

/// `<command> --data-dir ROOT --views synthetic --out OUT --vit tiny --vit-dim 16 --limit 2`.
fn synthetic_args<'a>(command: &[&'a str], root: &'a str, out: &'a str) -> Vec<&'a str> {
    let mut args = command.to_vec();
    args.extend([
        "--data-dir",
        root,
        "--views",
        "synthetic",
        "--out",
        out,
        "--vit",
        "tiny",
        "--vit-dim",
        "16",
        "--limit",
        "2",
    ]);
    args
}

#[test]
fn uno_visual_runs_end_to_end_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("world");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(2), &root).unwrap();
    let out = tmp.path().join("visual");
    let (root_s, out_s) = (root.to_str().unwrap(), out.to_str().unwrap());
    let args = synthetic_args(&["uno-visual", "--fidelity", "fixed"], root_s, out_s);
    let o = xtask(&args);
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{text}");
    assert!(text.contains("2 entries (2 scored, 2 projected"), "{text}");
    let store = SafetensorsFeatureStore::open(&out.join("inpaint_features.safetensors")).unwrap();
    assert_eq!((store.len(), InpaintStore::dim(&store)), (2, 16));
    let h5 = tmp.path().join("inpaint_features.hdf5");
    #[allow(unused_mut)]
    let mut again = args.clone();
    #[cfg(feature = "hdf5")]
    again.extend(["--hdf5", h5.to_str().unwrap()]);
    let o = xtask(&again);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(text.contains("2 entries (0 scored, 0 projected"), "{text}");
    if cfg!(feature = "hdf5") {
        assert!(text.contains("2 datasets ->"), "{text}");
        assert!(h5.is_file());
    }

    std::fs::remove_file(root.join("R2R-UNO/block_edge_list.json")).unwrap();
    let o = xtask(&args);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("block_edge_list.json"), "{err}");
}

#[test]
fn features_extract_writes_a_views_store() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("world");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(2), &root).unwrap();
    let out = tmp.path().join("views.safetensors");
    let o = xtask(&synthetic_args(
        &["features", "extract"],
        root.to_str().unwrap(),
        out.to_str().unwrap(),
    ));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let store = SafetensorsFeatureStore::open(&out).unwrap();
    assert_eq!(store.len(), 2);
    let key = store.keys()[0].to_string();
    let (scan, vp) = key.split_once('_').unwrap();
    let v = obvln_data::features::FeatureStore::views(&store, scan, vp).unwrap();
    assert_eq!(v.len(), 36 * 16);
    // the 36 views differ, so their features do
    assert_ne!(&v[..16], &v[16..32]);
}
