//! `train::check` (`cargo xtask data check`) on the synthetic world and the real data root.

use std::fs;
use std::path::{Path, PathBuf};

use obvln_data::features::{
    FeatureKind, FeatureStore, SafetensorsFeatureStore, write_features_with,
};
use train::Config;
use train::check::{ConfigReport, Piece, Status, check_config};

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn world(dir: &Path) -> PathBuf {
    let root = dir.join("synthetic");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(3), &root).expect("synthetic world");
    root
}

/// A shipped config (its data.root does not matter: the check is given the root).
fn shipped(name: &str) -> (Config, PathBuf) {
    let file = configs_dir().join(name);
    (Config::load(&file).unwrap(), file)
}

fn check(root: &Path, name: &str) -> ConfigReport {
    let (cfg, file) = shipped(name);
    check_config(&cfg, &file, root)
}

fn status(r: &ConfigReport, piece: Piece) -> Status {
    r.finding(&piece)
        .unwrap_or_else(|| panic!("no finding for {piece}:\n{r}"))
        .status
}

#[test]
fn complete_synthetic_root_passes() {
    let dir = tempfile::tempdir().unwrap();
    let root = world(dir.path());
    for name in [
        "demo.toml",
        "demo_obvln.toml",
        "demo_hamt.toml",
        "demo_hamt_obvln.toml",
    ] {
        let r = check(&root, name);
        assert!(r.can_run(), "{name}:\n{r}");
        assert!(
            r.findings
                .iter()
                .all(|f| f.status == Status::Ok && f.source.is_none()),
            "{name}:\n{r}"
        );
        for piece in [
            Piece::Connectivity,
            Piece::Split("train".into()),
            Piece::Split("val_unseen".into()),
            Piece::Tokenizer,
            Piece::Features,
            Piece::Inpaint,
            Piece::Uno(1),
            Piece::Uno(2),
            Piece::Uno(3),
        ] {
            assert_eq!(status(&r, piece), Status::Ok);
        }
        // SynthConfig::small: 3 buildings, views 16 wide
        let f = r.finding(&Piece::Features).unwrap();
        assert!(f.detail.contains("width 16"), "{}", f.detail);
        let c = r.finding(&Piece::Connectivity).unwrap();
        assert!(c.detail.contains("the 3 scans"), "{}", c.detail);
        assert!(r.to_string().contains("ready"), "{r}");
    }
}

#[test]
fn missing_split_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = world(dir.path());
    fs::remove_file(root.join("R2R").join("R2R_val_unseen.json")).unwrap();
    let r = check(&root, "demo.toml");
    assert!(!r.can_run() && !r.can_evaluate(), "{r}");
    let f = r.finding(&Piece::Split("val_unseen".into())).unwrap();
    assert_eq!(f.status, Status::Missing);
    assert!(f.detail.contains("R2R_val_unseen.json"), "{}", f.detail);
    assert!(f.source.as_ref().unwrap().contains("R2R release"));
    let text = r.to_string();
    assert!(text.contains("MISSING  split val_unseen"), "{text}");
    assert!(text.contains("CANNOT RUN"), "{text}");
    // the train split alone missing: evaluation can still run
    let dir2 = tempfile::tempdir().unwrap();
    let root2 = world(dir2.path());
    fs::remove_file(root2.join("R2R").join("R2R_train.json")).unwrap();
    let r = check(&root2, "demo.toml");
    assert!(!r.can_run() && r.can_evaluate(), "{r}");
    assert_eq!(status(&r, Piece::Split("train".into())), Status::Missing);
}

#[test]
fn missing_tokenizer_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = world(dir.path());
    fs::remove_file(root.join("tokenizer").join("tokenizer.json")).unwrap();
    let r = check(&root, "demo_hamt.toml");
    assert!(!r.can_run(), "{r}");
    let f = r.finding(&Piece::Tokenizer).unwrap();
    assert_eq!(f.status, Status::Missing);
    assert!(f.path.ends_with("tokenizer/tokenizer.json"));
    assert!(r.to_string().contains("tokenizer.json: not found"), "{r}");
    assert!(f.source.as_ref().unwrap().contains("bert-base-uncased"));
}

#[test]
fn missing_feature_key_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = world(dir.path());
    let file = root.join("features").join("views.safetensors");
    let store = SafetensorsFeatureStore::open(&file).unwrap();
    let mut keys: Vec<String> = store.keys().into_iter().map(String::from).collect();
    // a viewpoint of a val_unseen scan
    let val_unseen: Vec<obvln_data::annotations::PathAnnotation> =
        obvln_data::annotations::load_paths(&root.join("R2R").join("R2R_val_unseen.json")).unwrap();
    let dropped = format!("{}_{}", val_unseen[0].scan, val_unseen[0].path[0]);
    let n = keys.len();
    keys.retain(|k| k != &dropped);
    assert_eq!(
        keys.len(),
        n - 1,
        "{dropped} is not a key of the synthetic store"
    );
    let smaller = root.join("features").join("smaller.safetensors");
    write_features_with(
        &smaller,
        FeatureStore::dim(&store),
        FeatureKind::Views,
        &keys,
        |_, key, buf| {
            let (scan, vp) = key.split_once('_').unwrap();
            buf.copy_from_slice(&store.views(scan, vp)?);
            Ok(())
        },
    )
    .unwrap();
    drop(store);
    fs::rename(&smaller, &file).unwrap();
    let r = check(&root, "demo.toml");
    assert!(!r.can_run() && !r.can_evaluate(), "{r}");
    let f = r.finding(&Piece::Features).unwrap();
    assert_eq!(f.status, Status::Missing);
    assert!(f.detail.contains(&dropped), "{}", f.detail);
    assert!(f.detail.contains("1 of the"), "{}", f.detail);
    assert!(
        f.source
            .as_ref()
            .unwrap()
            .contains("cargo xtask features import")
    );
}

#[test]
fn block_set_of_other_annotations_fails() {
    let dir = tempfile::tempdir().unwrap();
    let root = world(dir.path());
    let file = root.join("R2R-UNO").join("block_1_edge_list.json");
    let mut set: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&file).unwrap()).unwrap();
    // the first entry's original_path no longer the R2R path
    let (scan, per_path) = set.as_object_mut().unwrap().iter_mut().next().unwrap();
    let scan = scan.clone();
    let (pid, entries) = per_path.as_object_mut().unwrap().iter_mut().next().unwrap();
    let pid = pid.clone();
    entries[0][2].as_array_mut().unwrap().reverse();
    fs::write(&file, serde_json::to_string(&set).unwrap()).unwrap();
    let r = check(&root, "demo_obvln.toml");
    let f = r.finding(&Piece::Uno(1)).unwrap();
    assert_eq!(f.status, Status::Missing, "{r}");
    assert!(
        f.detail.contains(&format!("{scan}/{pid}/entry 0")),
        "{}",
        f.detail
    );
    assert!(f.source.as_ref().unwrap().contains("cargo xtask uno"));
    assert!(!r.can_run());
}

#[test]
fn empty_root_lacks_everything() {
    let dir = tempfile::tempdir().unwrap();
    let r = check(dir.path(), "demo_obvln.toml");
    for piece in [
        Piece::Connectivity,
        Piece::Split("val_unseen".into()),
        Piece::Split("train".into()),
        Piece::Tokenizer,
        Piece::Features,
        Piece::Inpaint,
        Piece::Uno(1),
    ] {
        let f = r.finding(&piece).unwrap();
        assert_eq!(f.status, Status::Missing, "{piece}:\n{r}");
        assert!(f.source.is_some(), "{piece}");
    }
}

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn real_root_has_graphs_and_annotations_but_no_features() {
    let root = obvln_io::require_real_data("data check on the real data root");
    for name in ["duet_obvln.toml", "hamt_basic.toml"] {
        let r = check(&root, name);
        assert_eq!(status(&r, Piece::Connectivity), Status::Ok, "{r}");
        for split in ["train", "val_seen", "val_unseen"] {
            assert_eq!(status(&r, Piece::Split(split.into())), Status::Ok, "{r}");
        }
        // R2R: 4675 + 340 + 783 paths on 61 + 56 + 11 scans, 72 distinct (val_seen ⊂ train)
        let c = r.finding(&Piece::Connectivity).unwrap();
        assert!(c.detail.contains("the 72 scans"), "{}", c.detail);
        assert_eq!(status(&r, Piece::Tokenizer), Status::Ok, "{r}");
        let f = r.finding(&Piece::Features).unwrap();
        assert_eq!(f.status, Status::Missing, "{r}");
        assert!(f.detail.contains("not found"));
        assert!(!r.can_run() && !r.can_evaluate());
    }
}
