//! `HamtConfig`: the flat official `config.json` and the nested serialised form both read back;
//! unsupported reference options are errors.

use obvln_hamt::{HamtConfig, HamtError};

#[test]
fn flat_official_config_json_reads() {
    let c = HamtConfig::from_json_str(
        r#"{"hidden_size": 32, "num_attention_heads": 4, "intermediate_size": 64,
            "vocab_size": 120, "image_feat_size": 16, "num_l_layers": 2, "num_x_layers": 2,
            "num_h_pano_layers": 1, "hist_enc_pano": false, "max_action_steps": 16,
            "layer_norm_eps": 1e-6, "num_h_layers": 0, "act_pred_token": "ob_txt"}"#,
    )
    .unwrap();
    assert_eq!(c.bert.hidden_size, 32);
    assert_eq!(c.bert.layer_norm_eps, 1e-6);
    assert_eq!((c.num_l_layers, c.num_x_layers), (2, 2));
    assert!(!c.hist_enc_pano);
    assert_eq!(c.max_action_steps, 16);
    // keys absent from the file keep the run_r2r.sh values
    assert_eq!(c.feat_dropout, 0.4);
    assert!(c.fix_lang_embedding && c.fix_hist_embedding && !c.fix_obs_embedding);
    assert_eq!(c.bert.initializer_range, 0.02);
}

#[test]
fn nested_serialised_config_reads_back() {
    let mut c = HamtConfig::tiny()
        .with_feat_dropout(0.3)
        .with_fix_hist_embedding(false);
    c.bert.vocab_size = 77;
    let json = serde_json::to_string_pretty(&c).unwrap();
    assert!(json.contains("\"bert\": {"), "{json}");
    assert_eq!(HamtConfig::from_json_str(&json).unwrap(), c);
}

#[test]
fn unsupported_options_and_bad_values_name_the_key() {
    for (json, key) in [
        (r#"{"num_h_layers": 2}"#, "num_h_layers"),
        (r#"{"no_lang_ca": true}"#, "no_lang_ca"),
        (r#"{"act_pred_token": "ob_hist"}"#, "act_pred_token"),
        (
            r#"{"hidden_size": 30, "num_attention_heads": 4}"#,
            "num_attention_heads",
        ),
        (r#"{"num_x_layers": "four"}"#, "num_x_layers"),
        (r#"{"type_vocab_size": 1}"#, "type_vocab_size"),
    ] {
        match HamtConfig::from_json_str(json) {
            Err(HamtError::Config { key: k, .. }) => assert_eq!(k, key, "{json}"),
            other => panic!("{json}: {other:?}"),
        }
    }
    let e = HamtConfig::from_json_file(std::path::Path::new("tests/none/config.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("tests/none/config.json"), "{e}");
}
