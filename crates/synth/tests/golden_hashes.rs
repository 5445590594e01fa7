//! Byte-identity of a small generated world: the sha256 of every file `generate` writes for a
//! fixed config, compared with digests recorded from the generator before the refactor that split
//! `generate_building` into steps: recorded from commit 7ae77269b707e89f61383d13897adb7eb71a1117
//! on x86_64 Linux (the features go through libm's transcendental functions).
//!
//! A change that alters these bytes changes every synthetic world for its seed (the demo's and
//! its published table's included): if that is intended, bump `GENERATOR_VERSION` and record the
//! new digests here.

use std::collections::BTreeMap;
use std::path::Path;

use obvln_synth::{SynthConfig, generate};
use sha2::{Digest, Sha256};

const RECORDED: &[(&str, &str)] = &[
    (
        "R2R-UNO/block_1_edge_list.json",
        "f157b600d8a163aec45745b639a4f0fd4ecfe382e37ffdb18c74d654d1a357e7",
    ),
    (
        "R2R-UNO/block_2_edge_list.json",
        "8442cac301e8ec384061a597d76f4f76c62b236d6b50f52885469fb4caa3e458",
    ),
    (
        "R2R-UNO/block_3_edge_list.json",
        "d73c7374e5b4029f804022085bb63e4151ffce2c4a96a548fa52191f33729c27",
    ),
    (
        "R2R-UNO/block_edge_list.json",
        "121d2a2da8dcbbaf27e7b3d1204d14e1e0e7913d017c01bf00f385521ec6eea1",
    ),
    (
        "R2R/R2R_train.json",
        "472af000f3f3d47d2a1be0697a4005d5c477092530b154ff41637de265425bef",
    ),
    (
        "R2R/R2R_val_seen.json",
        "25de4e6a8fbeb4f80ffdf1a87c75542cd8592a94371e9f09331f6a0c809df675",
    ),
    (
        "R2R/R2R_val_unseen.json",
        "e9beeced20fcc5e957a7450c7437e910e9b09780557a389df6a15caaaa089a09",
    ),
    (
        "connectivity/3V3E9hKj4e2_connectivity.json",
        "4dd80f1407210c7314fce5bc8a237c55369161b773ed475b40684c387d0d280c",
    ),
    (
        "connectivity/DQQjtaTIu8J_connectivity.json",
        "aac8420bef16ddfe29491ed3f2ca9d6afa239e0bab8c85d35c53bf8dd8751ada",
    ),
    (
        "connectivity/J20dROw8INC_connectivity.json",
        "d502c827f810e6f74637b147334c884310e05a678c2db5937712928c3fcc6cfb",
    ),
    (
        "connectivity/hPIZuT2vpNR_connectivity.json",
        "03b2541f76d463780c7209d735e254ed01023affde9091f5f257fbab8e1b7a75",
    ),
    (
        "connectivity/scans.txt",
        "ab0658ec076265e96b342dee2083f6880479fc5ca1d83b75d5d3986e1f99d6c5",
    ),
    (
        "features/inpaint.safetensors",
        "04283bb9c1b215da858fab6fabbe94c7f66bd2475b43f06ec7d55fc4131db41d",
    ),
    (
        "features/views.safetensors",
        "dccd947ef6aea70a5520bafe57ffe28257c586d1acaea0e0a8ef45980e694926",
    ),
    (
        "manifest.json",
        "69735ef0e6c77de5b6729d7437467c88580f182ef7b0395b0849e2936ddcdde8",
    ),
    (
        "tokenizer/tokenizer.json",
        "6f3694c8919ac6bc81f2e480fdeb6af610871b7de0f13935185b96b77644c75c",
    ),
    (
        "tokenizer/vocab.txt",
        "7cab8565132384f12e53e9c975315e7fdfecac3e836a347284b039e9c3f64044",
    ),
    (
        "world.json",
        "f91dd0866458e31839b5164f9f52ee80ca0781fff2358eaefabeca5a2fa72b73",
    ),
];

fn config() -> SynthConfig {
    SynthConfig {
        buildings: 4,
        val_unseen_buildings: 1,
        paths_per_building: 4,
        val_seen_paths_per_building: 1,
        val_unseen_paths_per_building: 3,
        dim: 16,
        ..SynthConfig::tiny(3)
    }
}

fn digests(root: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let rel = path
                    .strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                let hex: String = Sha256::digest(std::fs::read(&path).unwrap())
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect();
                out.insert(rel, hex);
            }
        }
    }
    out
}

#[test]
fn small_world_bytes_match_recorded_digests() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("world");
    generate(&config(), &out).unwrap();
    let got = digests(&out);
    let want: BTreeMap<String, String> = RECORDED
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let differ: Vec<&str> = want
        .keys()
        .chain(got.keys())
        .filter(|k| want.get(*k) != got.get(*k))
        .map(String::as_str)
        .collect();
    assert!(
        differ.is_empty(),
        "files whose bytes changed, appeared or vanished: {differ:?}"
    );
}
