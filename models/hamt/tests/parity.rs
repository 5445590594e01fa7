//! Parity with the official PyTorch model on the fixtures in tests/fixtures/<case>/ (made by the
//! reference implementation), on every available backend.

mod common;

use common::manifest_dir;
use obvln_hamt::parity::{OUTPUT_NAMES, run_fixture};
use obvln_vlnbert::parity::{check_fixtures, fixture_dirs};
use obvln_vlnbert::test_devices;

const TOL: f64 = 1e-4;

#[test]
fn all_fixtures_match_the_official_model() {
    let dirs = fixture_dirs(&manifest_dir().join("tests/fixtures"));
    assert!(
        dirs.len() >= 4,
        "expected the committed fixtures under tests/fixtures, found {dirs:?}"
    );
    let run = |dir: &std::path::Path, device: &burn::tensor::Device| {
        run_fixture(dir, device)
            .map(|(_, outs)| outs)
            .map_err(|e| e.to_string())
    };
    let failures = check_fixtures(&dirs, &OUTPUT_NAMES, TOL, &run);
    assert!(
        failures.is_empty(),
        "parity failures:\n{}",
        failures.join("\n")
    );
}

#[test]
fn critic_matches_the_official_critic() {
    use burn::tensor::{Tensor, TensorData};
    use obvln_hamt::HamtConfig;
    use obvln_vlnbert::parity::{HostTensor, compare, read_safetensors};
    let dir = manifest_dir().join("tests/fixtures/h32_l2x2_hp2");
    let critic_file = dir.join("critic.safetensors");
    assert!(critic_file.is_file(), "{} missing", critic_file.display());
    let c = HamtConfig::from_json_file(&dir.join("config.json")).unwrap();
    let outputs = read_safetensors(&dir.join("outputs.safetensors")).unwrap();
    let want = read_safetensors(&dir.join("critic_outputs.safetensors")).unwrap();
    let HostTensor::Float { shape, data } = &outputs["states"] else {
        panic!("states")
    };
    for (backend, device) in test_devices() {
        let mut critic = c.init_critic(&device);
        let report = critic.load_official(&critic_file).unwrap();
        report.require_complete(&critic_file).unwrap();
        let states: Tensor<2> =
            Tensor::from_data(TensorData::new(data.clone(), shape.clone()), &device);
        let v = critic.forward(states);
        let ours = (v.dims().to_vec(), v.into_data().iter::<f32>().collect());
        let e = compare("values", &ours, &want["values"]);
        eprintln!("critic [{backend}] rel_err {:.3e}", e.rel_err);
        assert!(e.passes(TOL), "[{backend}] {e:?}");
    }
}
