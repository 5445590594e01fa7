//! Parity with timm's `VisionTransformer` on random-weight fixtures (made with timm 1.0.31, checked
//! against timm 0.4.9; see crates/uno-visual/tests/fixtures/README.md): token 0 after the final
//! norm (timm 0.4.8's `forward_features`), all tokens, the head's logits, on every backend.
//! The 224-pixel case runs on the two real transform outputs of the PIL fixture (the 330×248
//! bicubic resize, centre crop at top 12, left 53, `(x / 255 − 0.5) / 0.5`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use obvln_vit::VitConfig;
use obvln_vlnbert::parity::{HostTensor, compare, read_safetensors};
use obvln_vlnbert::test_devices;

const TOL: f64 = 1e-4;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// The `config` JSON of the file's metadata as a [`VitConfig`].
fn config_of(file: &Path) -> VitConfig {
    let bytes = std::fs::read(file).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let c: serde_json::Value =
        serde_json::from_str(&meta.metadata().as_ref().unwrap()["config"]).unwrap();
    let u = |k: &str| c[k].as_u64().unwrap() as usize;
    VitConfig::new()
        .with_img_size(u("img_size"))
        .with_patch_size(u("patch_size"))
        .with_embed_dim(u("embed_dim"))
        .with_depth(u("depth"))
        .with_num_heads(u("num_heads"))
        .with_num_classes(u("num_classes"))
        .with_mlp_ratio(c["mlp_ratio"].as_f64().unwrap())
}

fn float(t: &HostTensor) -> (Vec<usize>, Vec<f32>) {
    match t {
        HostTensor::Float { shape, data } => (shape.clone(), data.clone()),
        HostTensor::Int { .. } => panic!("expected floats"),
    }
}

fn host<const D: usize>(t: Tensor<D>) -> (Vec<usize>, Vec<f32>) {
    (t.dims().to_vec(), t.into_data().iter::<f32>().collect())
}

fn load(file: &Path, device: &Device) -> obvln_vit::VisionTransformer {
    let mut model = config_of(file).init(device);
    let report = model.load_timm(file).unwrap();
    report.require_complete(file).unwrap();
    assert!(
        report.unused.iter().all(|k| k.starts_with("test.")),
        "{:?}",
        report.unused
    );
    model
}

fn check(what: &str, ours: (Vec<usize>, Vec<f32>), want: &HostTensor) {
    let e = compare(what, &ours, want);
    eprintln!("{what}: rel_err {:.2e}", e.rel_err);
    assert!(e.passes(TOL), "{e:?}");
}

#[test]
fn tiny_vit_matches_timm() {
    let file = fixtures().join("vit_tiny.safetensors");
    let t: BTreeMap<String, HostTensor> = read_safetensors(&file).unwrap();
    for (backend, device) in test_devices() {
        let model = load(&file, &device);
        for k in 0..3 {
            let (shape, data) = float(&t[&format!("test.input{k}")]);
            let x: Tensor<4> = Tensor::from_data(TensorData::new(data, shape), &device);
            check(
                &format!("[{backend}] tokens{k}"),
                host(model.tokens(x.clone())),
                &t[&format!("test.tokens{k}")],
            );
            let f = model.forward_features(x);
            check(
                &format!("[{backend}] features{k}"),
                host(f.clone()),
                &t[&format!("test.features{k}")],
            );
            check(
                &format!("[{backend}] logits{k}"),
                host(model.logits(f)),
                &t[&format!("test.logits{k}")],
            );
        }
    }
}

#[test]
fn vit_on_the_real_transform_of_two_images_matches_timm() {
    let file = fixtures().join("vit_tiny_224.safetensors");
    let t = read_safetensors(&file).unwrap();
    let pil = read_safetensors(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../crates/uno-visual/tests/fixtures/pil_bicubic.safetensors"),
    )
    .unwrap();
    let (_, lut) = float(&pil["lut"]);
    let mut batch = Vec::with_capacity(2 * 3 * 224 * 224);
    for i in 0..2 {
        let HostTensor::Int { shape, data } = &pil[&format!("resized{i}")] else {
            panic!("resized{i} is uint8");
        };
        assert_eq!(shape, &vec![248, 330, 3]);
        for c in 0..3 {
            for y in 12..236 {
                for x in 53..277 {
                    batch.push(lut[data[(y * 330 + x) * 3 + c] as usize]);
                }
            }
        }
    }
    for (backend, device) in test_devices() {
        let model = load(&file, &device);
        let x: Tensor<4> =
            Tensor::from_data(TensorData::new(batch.clone(), [2, 3, 224, 224]), &device);
        let f = model.forward_features(x);
        check(
            &format!("[{backend}] features"),
            host(f.clone()),
            &t["test.features0"],
        );
        check(
            &format!("[{backend}] logits"),
            host(model.logits(f)),
            &t["test.logits0"],
        );
    }
}
