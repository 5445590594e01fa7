//! `cargo xtask data check` and `cargo xtask encode` as processes: exit status, output files.

use std::path::Path;
#[cfg(feature = "model")]
use std::path::PathBuf;
use std::process::{Command, Output};

fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .env_remove(obvln_io::DATA_DIR_ENV)
        .output()
        .expect("run xtask")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[cfg(feature = "model")]
fn demo_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/demo.toml")
}

#[cfg(feature = "model")]
#[test]
fn data_check_exit_status() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("synthetic");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(3), &root).unwrap();
    let args = |root: &Path| {
        vec![
            "data".to_string(),
            "check".into(),
            "--data-dir".into(),
            root.display().to_string(),
            "--config".into(),
            demo_config().display().to_string(),
        ]
    };
    let run = |root: &Path| xtask(&args(root).iter().map(String::as_str).collect::<Vec<_>>());
    let ok = run(&root);
    assert!(ok.status.success(), "{}", text(&ok));
    assert!(text(&ok).contains("demo.toml"), "{}", text(&ok));
    assert!(text(&ok).contains("ready"), "{}", text(&ok));
    std::fs::remove_file(root.join("tokenizer").join("tokenizer.json")).unwrap();
    let bad = run(&root);
    assert_eq!(bad.status.code(), Some(1), "{}", text(&bad));
    let out = text(&bad);
    assert!(out.contains("MISSING  tokenizer"), "{out}");
    assert!(out.contains("1 of 1 configs cannot run"), "{out}");
}

#[test]
fn encode_bad_input_fails_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let tok = dir.path().join("tokenizer.json");
    obvln_data::tokenizer::BertTokenizer::from_vocab(&["stop"])
        .unwrap()
        .save(&tok)
        .unwrap();
    let input = dir.path().join("R2R_bad.json");
    std::fs::write(
        &input,
        r#"[{"scan": "S", "path_id": 1, "path": ["a"], "heading": 0, "instructions": "stop"}]"#,
    )
    .unwrap();
    let out = dir.path().join("R2R_bad_enc.json");
    let s = |p: &Path| p.display().to_string();
    let o = xtask(&[
        "encode",
        "--in",
        &s(&input),
        "--out",
        &s(&out),
        "--tokenizer",
        &s(&tok),
    ]);
    assert!(!o.status.success());
    let msg = text(&o);
    assert!(msg.contains("R2R_bad.json"), "{msg}");
    assert!(msg.contains("entry 0 (path_id 1)"), "{msg}");
    assert!(!out.exists());
    // a good file: written, with the hand-known ids ([CLS]2 stop5 [SEP]3)
    std::fs::write(
        &input,
        r#"[{"scan": "S", "path_id": 1, "path": ["a"], "heading": 0, "instructions": ["Stop"]}]"#,
    )
    .unwrap();
    let o = xtask(&[
        "encode",
        "--in",
        &s(&input),
        "--out",
        &s(&out),
        "--tokenizer",
        &s(&tok),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let paths = obvln_data::annotations::load_paths(&out).unwrap();
    assert_eq!(paths[0].instr_encodings, Some(vec![vec![2, 5, 3]]));
}
