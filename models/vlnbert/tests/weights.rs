//! The generic checkpoint key rules and loader on the shared blocks alone.

use burn::module::Module;
use burn::tensor::Device;
use obvln_vlnbert::weights::{KeyRules, export_official, load_official};
use obvln_vlnbert::{
    BertConfig, BertEncoder, BertEncoderConfig, BertXAttention, BertXAttentionConfig, VlnBertError,
};

#[test]
fn generic_rules_map_self_net_and_sequential_indices() {
    let r = KeyRules::bert().with_sequential(&["pos_embeddings", "state2value"]);
    assert_eq!(
        r.official_key("layer.0.attention.self_.query.weight"),
        "layer.0.attention.self.query.weight"
    );
    assert_eq!(
        r.official_key("next_action.net.l4.bias"),
        "next_action.net.4.bias"
    );
    assert_eq!(
        r.official_key("pos_embeddings.l1.gamma"),
        "pos_embeddings.1.weight"
    );
    assert_eq!(r.official_key("state2value.l3.beta"), "state2value.3.bias");
    // file_key undoes the load renames only (no LayerNorm renaming)
    assert_eq!(r.file_key("a.self_.b.gamma"), "a.self.b.gamma");
    // plain `self` inside a name is not touched
    assert_eq!(r.official_key("myself.x"), "myself.x");
}

#[test]
fn bad_pattern_is_a_typed_error() {
    let r = KeyRules::bert().with_prefix("(unclosed");
    match r.load_remapper() {
        Err(VlnBertError::KeyPattern { pattern, .. }) => assert_eq!(pattern, "^(unclosed"),
        other => panic!("{other:?}"),
    }
}

#[derive(Module, Debug)]
struct Blocks {
    layer: BertEncoder,
    visual_attention: BertXAttention,
}

fn blocks(c: &BertConfig, device: &Device) -> Blocks {
    Blocks {
        layer: BertEncoderConfig::new(c.clone(), 2).init(device),
        visual_attention: BertXAttentionConfig::new(c.clone()).init(device),
    }
}

fn tiny() -> BertConfig {
    BertConfig::new()
        .with_hidden_size(16)
        .with_num_attention_heads(2)
        .with_intermediate_size(32)
        .with_vocab_size(10)
}

/// Export → load (with a wrapper prefix stripped) → export is bit-identical; the report uses the
/// official names.
#[test]
fn prefixed_round_trip_is_bit_identical() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    device.seed(1);
    let a = blocks(&tiny(), &device);
    let plain = KeyRules::bert();
    let first = dir.path().join("a.safetensors");
    export_official(&a, &first, &plain).unwrap();
    // the same tensors under `vln_bert.` (as in HAMT's fine-tuned checkpoint)
    let bytes = std::fs::read(&first).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let renamed: Vec<(String, safetensors::tensor::TensorView)> = st
        .tensors()
        .into_iter()
        .map(|(k, v)| (format!("vln_bert.{k}"), v))
        .collect();
    let prefixed = dir.path().join("p.safetensors");
    std::fs::write(&prefixed, safetensors::serialize(renamed, None).unwrap()).unwrap();

    device.seed(2);
    let mut b = blocks(&tiny(), &device);
    let rules = KeyRules::bert().with_prefix(r"(?:module\.)?vln_bert\.");
    let report = load_official(&mut b, &prefixed, &rules).unwrap();
    assert!(
        report.missing.is_empty() && report.unused.is_empty(),
        "{report:?}"
    );
    assert!(
        report
            .loaded
            .contains(&"layer.layer.1.attention.self.key.weight".to_string())
    );
    let second = dir.path().join("b.safetensors");
    export_official(&b, &second, &plain).unwrap();
    let (ra, rb) = (
        std::fs::read(&first).unwrap(),
        std::fs::read(&second).unwrap(),
    );
    let (sa, sb) = (
        safetensors::SafeTensors::deserialize(&ra).unwrap(),
        safetensors::SafeTensors::deserialize(&rb).unwrap(),
    );
    assert_eq!(sa.len(), sb.len());
    for (k, v) in sa.tensors() {
        assert_eq!(v.data(), sb.tensor(&k).unwrap().data(), "{k}");
    }
    report.require_complete(&prefixed).unwrap();
}

/// A shape mismatch names the file and the tensor; a missing file is an I/O error naming it.
#[test]
fn load_errors_name_file_and_key() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("w.safetensors");
    export_official(&blocks(&tiny(), &device), &p, &KeyRules::bert()).unwrap();
    let mut other = blocks(&tiny().with_intermediate_size(24), &device);
    let err = load_official(&mut other, &p, &KeyRules::bert()).unwrap_err();
    assert!(matches!(err, VlnBertError::Weights { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(
        msg.contains("w.safetensors") && msg.contains("layer.0.intermediate.dense"),
        "{msg}"
    );
    let gone = dir.path().join("gone.safetensors");
    let err = load_official(&mut other, &gone, &KeyRules::bert()).unwrap_err();
    assert!(matches!(err, VlnBertError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("gone.safetensors"), "{err}");
}
