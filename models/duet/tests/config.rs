//! `DuetConfig`: the flat official `config.json` of the fixtures and the nested serialised form
//! (checkpoints' `model_config.json`) both read back.

use obvln_duet::{DuetConfig, DuetError};

fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}

#[test]
fn flat_official_config_json_reads() {
    let p = manifest_dir().join("tests/fixtures/h32_l2p1x2_sprel_fuse/config.json");
    let c = DuetConfig::from_json_file(&p).unwrap();
    assert_eq!(c.bert.hidden_size, 32);
    assert_eq!(c.bert.num_attention_heads, 4);
    assert_eq!(c.bert.intermediate_size, 64);
    assert_eq!(c.bert.vocab_size, 120);
    assert_eq!(
        (c.num_l_layers, c.num_pano_layers, c.num_x_layers),
        (2, 1, 2)
    );
    assert_eq!(c.image_feat_size, 16);
    // keys absent from the file keep the base values
    assert_eq!(c.bert.initializer_range, 0.02);
    assert_eq!(c.feat_dropout, 0.4);
}

#[test]
fn nested_serialised_config_reads_back() {
    let mut c = DuetConfig::tiny()
        .with_feat_dropout(0.3)
        .with_num_x_layers(3);
    c.bert.hidden_dropout_prob = 0.2;
    c.bert.vocab_size = 77;
    let json = serde_json::to_string_pretty(&c).unwrap();
    assert!(json.contains("\"bert\": {"), "{json}");
    assert_eq!(DuetConfig::from_json_str(&json).unwrap(), c);
}

#[test]
fn bad_values_name_the_key() {
    let e =
        DuetConfig::from_json_str(r#"{"hidden_size": 30, "num_attention_heads": 4}"#).unwrap_err();
    match &e {
        DuetError::Config { key, .. } => assert_eq!(key, "num_attention_heads"),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("not a multiple"), "{e}");
    let e = DuetConfig::from_json_str(r#"{"type_vocab_size": 1}"#).unwrap_err();
    assert!(
        matches!(&e, DuetError::Config { key, .. } if key == "type_vocab_size"),
        "{e:?}"
    );
    let p = manifest_dir().join("tests/fixtures/none/config.json");
    let e = DuetConfig::from_json_file(&p).unwrap_err().to_string();
    assert!(e.contains("tests/fixtures/none/config.json"), "{e}");
}
