//! HAMT training end to end on a small synthetic world: teacher forcing + A2C, exact resume,
//! the frozen language and history embeddings untouched, and the config rules HAMT adds.

mod common;

use common::*;

use std::path::Path;

use obvln_vlnbert::parity::read_safetensors;
use train::{Config, RunOptions};

fn text(root: &Path, runs: &Path, name: &str, extra: &str) -> String {
    format!(
        r#"name = "{name}"
runs_dir = "{runs}"
seed = 5
[data]
root = "{root}"
train_blocks = [1, 2]
eval_blocks = [1]
eval_splits = ["val_unseen"]
max_instr_len = 40
max_eval_episodes = 4
[model]
kind = "hamt"
preset = "tiny"
[model.hamt]
hidden_size = 32
intermediate_size = 64
[agent]
max_action_len = 6
[train]
algorithm = "a2c"
iterations = 4
batch_size = 3
eval_interval = 2
log_every = 1
[optim]
lr = 1e-3
[sampling]
kind = "curriculum"
alpha_max = 0.5
c = 2.0
unit = "iterations"
{extra}"#,
        runs = runs.display(),
        root = root.display()
    )
}

fn config(root: &Path, runs: &Path, name: &str) -> Config {
    Config::from_toml(&text(root, runs, name, ""), Path::new("hamt.toml")).expect("config")
}

#[test]
fn hamt_a2c_trains_resumes_exactly_and_keeps_the_frozen_parts() {
    let _g = serial();
    let tmp = tempfile::tempdir().unwrap();
    let root = world(tmp.path());
    let runs = tmp.path().join("runs");
    let full = config(&root, &runs, "full");
    train::run(&full, &RunOptions::default()).unwrap();
    let split = config(&root, &runs, "split");
    let st = train::run(&split, &stop_after(2)).unwrap();
    assert_eq!(st.step, 2);
    let st = train::run(&split, &resume()).unwrap();
    assert_eq!(st.step, 4);
    let a = train_lines(&full.run_dir());
    let b = train_lines(&split.run_dir());
    assert_eq!(a.len(), 4);
    assert!(a.iter().all(|l| l["loss"].as_f64().unwrap().is_finite()));
    assert_eq!(a, b, "resumed run differs from the uninterrupted one");

    // the checkpoint holds the official layout; frozen tensors equal the seeded init
    let data = train::data::load(&full, false).unwrap();
    let mcfg = train::model_config(&full, data.vocab_size, data.features.dim());
    let device = burn::tensor::Device::flex();
    let init = train::build_model(&full, &mcfg, &device, train::Weights::Config).unwrap();
    let init_file = tmp.path().join("init.safetensors");
    init.export_official(&init_file).unwrap();
    let before = read_safetensors(&init_file).unwrap();
    let after =
        read_safetensors(&full.run_dir().join("checkpoints/latest/model.safetensors")).unwrap();
    assert_eq!(before.len(), after.len());
    for k in [
        "vln_bert.embeddings.word_embeddings.weight",
        "vln_bert.encoder.layer.0.attention.self.query.weight",
        "vln_bert.hist_embeddings.img_linear.weight",
        "vln_bert.hist_embeddings.pano_encoder.layer.0.output.dense.weight",
    ] {
        assert_eq!(before[k], after[k], "{k} changed");
    }
    for k in [
        "vln_bert.next_action.net.0.weight",
        "vln_bert.encoder.x_layers.0.visual_attention.att.query.weight",
        "vln_bert.embeddings.token_type_embeddings.weight",
        "state2value.0.weight",
    ] {
        assert_ne!(before[k], after[k], "{k} did not train");
    }

    // what `cargo xtask export` does: the model as the checkpoint describes it, in the official
    // layout, which HAMT's own loader reads back completely
    let ck = full.run_dir().join("checkpoints/latest");
    let saved =
        train::NavigatorConfig::from_json_file(&ck.join("model_config.json"), true).unwrap();
    assert_eq!(saved, mcfg);
    let weights = train::Weights::File {
        path: &ck.join("model.safetensors"),
        strict: true,
    };
    let model = train::build_model(&full, &saved, &device, weights).unwrap();
    let out = tmp.path().join("export.safetensors");
    model.export_official(&out).unwrap();
    let train::NavigatorConfig::Hamt(hc) = &saved else {
        panic!("{saved:?}")
    };
    let (_, _, report) = hc.init_official(&out, &device).unwrap();
    assert!(report.navcmt.missing.is_empty() && report.navcmt.unused.is_empty());
    assert_eq!(report.critic.loaded.len(), 4);
    assert_eq!(read_safetensors(&out).unwrap(), after);
}

#[test]
fn hamt_config_rules_name_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let (root, runs) = (tmp.path().join("r"), tmp.path().join("runs"));
    let err = |extra: &str, replace: Option<(&str, &str)>| {
        let mut t = text(&root, &runs, "x", extra);
        if let Some((a, b)) = replace {
            t = t.replace(a, b);
        }
        Config::from_toml(&t, Path::new("hamt.toml"))
            .unwrap_err()
            .to_string()
    };
    let e = err(
        "",
        Some((
            "max_action_len = 6",
            "max_action_len = 6\ngraph = \"virtual\"",
        )),
    );
    assert!(e.contains("agent.graph") && e.contains("HAMT"), "{e}");
    let e = err("", Some(("algorithm = \"a2c\"", "algorithm = \"dagger\"")));
    assert!(e.contains("train.algorithm"), "{e}");
    let e = err("", Some(("kind = \"hamt\"", "kind = \"duet\"")));
    // the DUET table is absent, but [model.hamt] is present: an unknown-key style error or the
    // a2c rule, both naming where
    assert!(e.contains("hamt.toml"), "{e}");
    let e = err(
        "",
        Some(("[model.hamt]\n", "[model.hamt]\ncritic_dropout = 1.5\n")),
    );
    assert!(e.contains("model.hamt.critic_dropout"), "{e}");
}

#[test]
fn every_shipped_config_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            Config::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 10, "{n} configs in {}", dir.display());
}
