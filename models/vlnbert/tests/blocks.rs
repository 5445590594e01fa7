//! The shared blocks on their own: HAMT's key layout, forward identities, masks and init draws.

use std::collections::BTreeMap;

use burn::module::Module;
use burn::tensor::{Bool, Device, Distribution, Tensor, TensorData};
use obvln_vlnbert::weights::{KeyRules, export_official_bytes};
use obvln_vlnbert::{
    BertConfig, BertEmbeddings, BertEmbeddingsConfig, BertEncoder, BertEncoderConfig,
    BertLayerConfig, BertXAttention, BertXAttentionConfig, gelu, init, test_devices,
};

/// burn's device RNG is process-global: tests that draw from it (or seed it) run one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The three shared blocks as HAMT's `NavCMT` holds them (paths without their parents).
#[derive(Module, Debug)]
struct HamtBlocks {
    embeddings: BertEmbeddings,
    pano_encoder: BertEncoder,
    visual_attention: BertXAttention,
}

fn hamt_blocks(c: &BertConfig, device: &Device) -> HamtBlocks {
    HamtBlocks {
        embeddings: BertEmbeddingsConfig::new(c.clone()).init(device),
        pano_encoder: BertEncoderConfig::new(c.clone(), 2).init(device),
        visual_attention: BertXAttentionConfig::new(c.clone()).init(device),
    }
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().iter::<f32>().collect()
}

/// HAMT (`cshizhe/VLN-HAMT@c8b9ee1`) reuses `BertEmbeddings`, a 2-layer `BertEncoder` and
/// `BertXAttention` unchanged: the generic rules export exactly its keys and shapes.
#[test]
fn hamt_key_layout_of_the_shared_blocks() {
    let _serial = serial();
    let device = Device::flex();
    let blocks = hamt_blocks(&BertConfig::base(), &device);
    let bytes = export_official_bytes(&blocks, &KeyRules::bert()).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let ours: BTreeMap<String, Vec<usize>> = st
        .tensors()
        .into_iter()
        .map(|(k, v)| (k, v.shape().to_vec()))
        .collect();
    let want: BTreeMap<String, Vec<usize>> = include_str!("data/hamt_blocks.txt")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let (k, s) = l.split_once(' ').unwrap();
            let k = k
                .trim_start_matches("vln_bert.")
                .replace("hist_embeddings.", "")
                .replace("encoder.x_layers.0.", "");
            let dims = s
                .trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .map(|x| x.parse().unwrap())
                .collect();
            (k, dims)
        })
        .collect();
    assert_eq!(want.len(), 47);
    assert_eq!(ours, want);
}

/// `BertXAttention.forward` over a context = `attend` over its precomputed keys/values; `ctx_dim`
/// sizes the key/value linears only.
#[test]
fn cross_attention_forward_equals_cached_context() {
    let _serial = serial();
    let c = BertConfig::new()
        .with_hidden_size(8)
        .with_num_attention_heads(2)
        .with_intermediate_size(16);
    for (name, device) in test_devices() {
        device.seed(4);
        let xa = BertXAttentionConfig::new(c.clone()).init(&device);
        let x = Tensor::<3>::random([2, 3, 8], Distribution::Default, &device);
        let ctx = Tensor::<3>::random([2, 5, 8], Distribution::Default, &device);
        let mask = init::extend_neg_masks(init::seq_masks(&[5, 2], 5, &device));
        let a = values(xa.forward(x.clone(), ctx.clone(), Some(mask.clone())));
        let b = values(xa.attend(x, xa.att.context(ctx), Some(mask)));
        assert_eq!(a, b, "{name}");

        let wide = BertXAttentionConfig::new(c.clone())
            .with_ctx_dim(Some(6))
            .init(&device);
        assert_eq!(wide.att.query.weight.dims(), [8, 8]);
        assert_eq!(wide.att.key.weight.dims(), [6, 8]);
        assert_eq!(wide.att.value.weight.dims(), [6, 8]);
        let out = wide.forward(
            Tensor::random([1, 3, 8], Distribution::Default, &device),
            Tensor::random([1, 4, 6], Distribution::Default, &device),
            None,
        );
        assert_eq!(out.dims(), [1, 3, 8]);
    }
}

/// The additive mask is (1 − m)·(−10000) as `[B, 1, 1, L]`; no mask = an all-zero mask (HAMT's
/// pano encoder).
#[test]
fn masks_are_additive_minus_10000() {
    let _serial = serial();
    let device = Device::flex();
    let m = init::seq_masks(&[2, 0], 3, &device);
    let ext = init::extend_neg_masks(m);
    assert_eq!(ext.dims(), [2, 1, 1, 3]);
    assert_eq!(
        values(ext),
        vec![-0.0, -0.0, -10000.0, -10000.0, -10000.0, -10000.0]
    );
    device.seed(8);
    let c = BertConfig::new()
        .with_hidden_size(8)
        .with_num_attention_heads(2)
        .with_intermediate_size(16);
    let enc = BertEncoderConfig::new(c, 2).init(&device);
    let x = Tensor::<3>::random([2, 3, 8], Distribution::Default, &device);
    let all: Tensor<2, Bool> = Tensor::from_data(TensorData::new(vec![true; 6], [2, 3]), &device);
    let a = values(enc.forward(x.clone(), None));
    let b = values(enc.forward(x, Some(init::extend_neg_masks(all))));
    assert_eq!(a, b);
}

/// `hidden_act = "gelu"` is the exact erf form: gelu(1) = Φ(1) = 0.841345 (tanh form: 0.841192).
#[test]
fn gelu_is_exact_erf() {
    let _serial = serial();
    let device = Device::flex();
    let y = values(gelu(Tensor::<1>::from_data(
        TensorData::new(vec![1.0f32, -1.0], [2]),
        &device,
    )));
    assert!((y[0] - 0.841_344_7).abs() < 1e-6, "{y:?}");
    assert!((y[1] + 0.158_655_3).abs() < 1e-6, "{y:?}");
}

/// Init as `_init_weights`: linears N(0, std²) with zero bias, LayerNorm 1/0, padding row 0; and a
/// seeded device gives the same block twice.
#[test]
fn init_matches_bert_and_is_seeded() {
    let _serial = serial();
    let c = BertConfig::new()
        .with_hidden_size(64)
        .with_num_attention_heads(4)
        .with_intermediate_size(128)
        .with_vocab_size(50);
    let device = Device::flex();
    device.seed(3);
    let layer = BertLayerConfig::new(c.clone()).init(&device);
    device.seed(3);
    let again = BertLayerConfig::new(c.clone()).init(&device);
    let w = values(layer.intermediate.dense.weight.val());
    assert_eq!(w, values(again.intermediate.dense.weight.val()));
    let std = (w.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
    assert!((std - 0.02).abs() < 0.002, "std {std}");
    let bias = layer.attention.self_.query.bias.as_ref().unwrap().val();
    assert!(values(bias).iter().all(|&x| x == 0.0));
    assert!(
        values(layer.output.LayerNorm.gamma.val())
            .iter()
            .all(|&x| x == 1.0)
    );
    assert_eq!(layer.output.dense.weight.dims(), [128, 64]);
    let emb = BertEmbeddingsConfig::new(c).init(&device);
    let we = values(emb.word_embeddings.weight.val());
    assert!(we[..64].iter().all(|&x| x == 0.0));
    assert!(we[64..].iter().any(|&x| x != 0.0));
}
