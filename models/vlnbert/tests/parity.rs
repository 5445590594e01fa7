//! The generic parity harness (feature `parity`).

use std::collections::BTreeMap;

use burn::tensor::Device;
use obvln_vlnbert::VlnBertError;
use obvln_vlnbert::parity::{
    HostTensor, Inputs, NamedOutputs, compare, compare_outputs, is_our_output, read_safetensors,
    safetensors_bytes,
};

fn outputs() -> NamedOutputs {
    BTreeMap::from([
        (
            "a".to_string(),
            (vec![2, 2], vec![1.0, -2.0, f32::NEG_INFINITY, 4.0]),
        ),
        ("b".to_string(), (vec![3], vec![0.5, 0.25, 0.125])),
    ])
}

#[test]
fn written_outputs_read_back_and_are_marked_ours() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("o.safetensors");
    std::fs::write(&p, safetensors_bytes(&outputs()).unwrap()).unwrap();
    assert!(is_our_output(&p));
    let m = read_safetensors(&p).unwrap();
    assert_eq!(
        m["a"],
        HostTensor::Float {
            shape: vec![2, 2],
            data: vec![1.0, -2.0, f32::NEG_INFINITY, 4.0]
        }
    );
    let errs = compare_outputs(&outputs(), &p, &["a", "b"]).unwrap();
    assert!(errs.iter().all(|e| e.passes(0.0)), "{errs:?}");
    // a reference without producer metadata is not ours
    let bytes = std::fs::read(&p).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let r = dir.path().join("ref.safetensors");
    std::fs::write(&r, safetensors::serialize(st.tensors(), None).unwrap()).unwrap();
    assert!(!is_our_output(&r));
    match compare_outputs(&outputs(), &p, &["a", "c"]) {
        Err(VlnBertError::Tensor { key, .. }) => assert_eq!(key, "c"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn compare_flags_inf_and_shape_mismatches() {
    let r = HostTensor::Float {
        shape: vec![2, 2],
        data: vec![1.0, -2.0, 0.0, 4.5],
    };
    let e = compare("a", &outputs()["a"], &r);
    assert_eq!(e.inf_mismatch, 1);
    assert!((e.rel_err - 0.5 / 4.5).abs() < 1e-12);
    assert!(!e.passes(1.0));
    let e = compare("a", &(vec![4], vec![0.0; 4]), &r);
    assert!(!e.shape_ok && !e.passes(1.0));
}

#[test]
fn typed_inputs_name_file_and_key() {
    let file = std::path::Path::new("fixture/inputs.safetensors");
    let map = BTreeMap::from([
        (
            "ids".to_string(),
            HostTensor::Int {
                shape: vec![2, 3],
                data: vec![1, -1, 2, 3, 4, -5],
            },
        ),
        (
            "lens".to_string(),
            HostTensor::Int {
                shape: vec![2],
                data: vec![3, -1],
            },
        ),
        (
            "x".to_string(),
            HostTensor::Float {
                shape: vec![1, 2],
                data: vec![0.5, 1.5],
            },
        ),
    ]);
    let inp = Inputs::new(file, &map);
    let device = Device::flex();
    assert_eq!(
        inp.id_lists("ids").unwrap(),
        vec![vec![Some(1), None, Some(2)], vec![Some(3), Some(4), None]]
    );
    assert_eq!(inp.float::<2>("x", &device).unwrap().dims(), [1, 2]);
    assert_eq!(inp.bool2("ids", &device).unwrap().dims(), [2, 3]);
    for err in [
        inp.lens("lens").unwrap_err(),
        inp.int2("x", &device).unwrap_err(),
        inp.float::<3>("x", &device).unwrap_err(),
        inp.get("nope", 1).unwrap_err(),
    ] {
        let msg = err.to_string();
        assert!(
            msg.starts_with("fixture/inputs.safetensors: tensor `"),
            "{msg}"
        );
    }
}
