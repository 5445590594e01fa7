use super::*;
use std::fs;

fn pano(seed: f32, dim: usize) -> Vec<f32> {
    (0..NUM_VIEWS * dim)
        .map(|i| seed + i as f32 * 0.5)
        .collect()
}

#[test]
fn safetensors_round_trip_views_and_inpaint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sub").join("views.safetensors");
    let mut w = FeatureWriter::new(4, FeatureKind::Views);
    w.insert(view_key("S", "b"), pano(1.0, 4)).unwrap();
    w.insert(view_key("S", "a"), pano(-2.0, 4)).unwrap();
    w.insert(inpaint_key("S", "7", "a", "b"), pano(9.0, 4))
        .unwrap();
    w.write(&path).unwrap();
    let store = SafetensorsFeatureStore::open(&path).unwrap().with_cache();
    assert_eq!(store.len(), 3);
    assert_eq!(FeatureStore::dim(&store), 4);
    assert_eq!(store.kind(), Some(FeatureKind::Views));
    assert_eq!(store.keys(), ["S_7_a_b", "S_a", "S_b"]);
    assert_eq!(&*store.views("S", "a").unwrap(), &pano(-2.0, 4)[..]);
    assert_eq!(&*store.views("S", "b").unwrap(), &pano(1.0, 4)[..]);
    // cached second read
    assert_eq!(&*store.views("S", "b").unwrap(), &pano(1.0, 4)[..]);
    assert_eq!(
        &*store.inpainted("S", "7", "a", "b").unwrap().unwrap(),
        &pano(9.0, 4)[..]
    );
    assert!(store.inpainted("S", "7", "b", "a").unwrap().is_none());
    let e = store.views("S", "zz").unwrap_err();
    assert!(
        matches!(&e, FeatureError::MissingKey { key, .. } if key == "S_zz"),
        "{e}"
    );
    assert!(e.to_string().contains("views.safetensors"));
    // Through the trait objects the environment uses.
    let shared: Arc<dyn FeatureStore> = Arc::new(store);
    assert_eq!(shared.views("S", "a").unwrap()[0], -2.0);
}

#[test]
fn file_is_standard_safetensors() {
    // Parse with the safetensors crate itself: F32 [36, dim], row-major little endian.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("f.safetensors");
    write_features(&path, 2, FeatureKind::Inpaint, [("k1", pano(3.0, 2))]).unwrap();
    let bytes = fs::read(&path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor("k1").unwrap();
    assert_eq!(t.shape(), [36, 2]);
    assert_eq!(t.dtype(), safetensors::Dtype::F32);
    assert_eq!(&t.data()[4..8], &3.5f32.to_le_bytes());
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let m = meta.metadata().as_ref().unwrap();
    assert_eq!(m["kind"], "inpaint");
    assert_eq!(m["dim"], "2");
}

#[test]
fn empty_store_keeps_dim() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.safetensors");
    FeatureWriter::new(768, FeatureKind::Inpaint)
        .write(&path)
        .unwrap();
    let s = SafetensorsFeatureStore::open(&path).unwrap();
    assert!(s.is_empty());
    assert_eq!(InpaintStore::dim(&s), 768);
}

#[test]
fn writer_and_store_errors() {
    let mut w = FeatureWriter::new(4, FeatureKind::Views);
    assert!(matches!(
        w.insert("k", vec![0.0; 10]),
        Err(FeatureError::BadShape { .. })
    ));
    w.insert("k", pano(0.0, 4)).unwrap();
    assert!(
        w.insert("k", pano(0.0, 4))
            .unwrap_err()
            .to_string()
            .contains("duplicate")
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.safetensors");
    // A failing source leaves no file and no temp file.
    let keys = vec!["a".to_string(), "b".to_string()];
    let e = write_features_with(&path, 4, FeatureKind::Views, &keys, |i, k, _| {
        if i == 1 {
            Err(FeatureError::MissingKey {
                file: "src".into(),
                key: k.into(),
            })
        } else {
            Ok(())
        }
    })
    .unwrap_err();
    assert!(matches!(&e, FeatureError::MissingKey { key, .. } if key == "b"));
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    let dup = vec!["a".to_string(), "a".to_string()];
    assert!(write_features_with(&path, 4, FeatureKind::Views, &dup, |_, _, _| Ok(())).is_err());
    // Not a safetensors file.
    fs::write(&path, b"hello world, not safetensors").unwrap();
    let e = SafetensorsFeatureStore::open(&path).unwrap_err();
    assert!(e.to_string().contains("x.safetensors"), "{e}");
    assert!(SafetensorsFeatureStore::open(&dir.path().join("missing")).is_err());
    // Wrong shape / dtype written by someone else.
    let other = dir.path().join("other.safetensors");
    let data = vec![0u8; 35 * 4 * 4];
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![35, 4], &data).unwrap();
    safetensors::serialize_to_file([("S_a", view)], None, &other).unwrap();
    let e = SafetensorsFeatureStore::open(&other).unwrap_err();
    assert!(
        matches!(&e, FeatureError::BadShape { key, found, .. } if key == "S_a" && found == &vec![35, 4]),
        "{e}"
    );
    let data = vec![0u8; 36 * 4 * 8];
    let view =
        safetensors::tensor::TensorView::new(safetensors::Dtype::F64, vec![36, 4], &data).unwrap();
    safetensors::serialize_to_file([("S_a", view)], None, &other).unwrap();
    assert!(
        SafetensorsFeatureStore::open(&other)
            .unwrap_err()
            .to_string()
            .contains("F32")
    );
}

#[test]
fn memory_store() {
    let mut m = MemoryFeatureStore::new(3);
    m.insert_views("S", "a", pano(1.0, 3)).unwrap();
    m.insert_inpainted("S", "5", "a", "b", pano(2.0, 3))
        .unwrap();
    assert!(m.insert_views("S", "c", vec![1.0]).is_err());
    assert_eq!(m.views("S", "a").unwrap()[1], 1.5);
    assert!(m.views("S", "b").is_err());
    assert_eq!(m.inpainted("S", "5", "a", "b").unwrap().unwrap()[0], 2.0);
    assert!(m.inpainted("S", "5", "b", "a").unwrap().is_none());
    assert_eq!(m.keys(), ["S_5_a_b", "S_a"]);
}

#[test]
fn written_files_are_byte_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str| {
        let p = dir.path().join(name);
        write_features(
            &p,
            4,
            FeatureKind::Views,
            [("S_a", pano(1.0, 4)), ("S_b", pano(2.0, 4))],
        )
        .unwrap();
        fs::read(p).unwrap()
    };
    // Several writes: a HashMap-ordered header would differ between some of them.
    let first = write("0.safetensors");
    for i in 1..8 {
        assert_eq!(
            first,
            write(&format!("{i}.safetensors")),
            "write {i} differs"
        );
    }
}

#[test]
fn non_finite_features_are_rejected_naming_key_view_and_column() {
    let dir = tempfile::tempdir().unwrap();
    // The writer refuses them and leaves no file.
    let path = dir.path().join("w.safetensors");
    let mut bad = pano(0.0, 4);
    bad[4 * 2 + 3] = f32::NAN;
    let e = write_features(&path, 4, FeatureKind::Views, [("S_a", bad)]).unwrap_err();
    assert!(
        matches!(&e, FeatureError::NonFinite { key, view: 2, column: 3, .. } if key == "S_a"),
        "{e}"
    );
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    // A file written elsewhere: the key is rejected when it is read, the others still load.
    let other = dir.path().join("other.safetensors");
    let mut values = pano(1.0, 4);
    values[4 * 35] = f32::NEG_INFINITY;
    let infected: Vec<u8> = values.iter().flat_map(|x| x.to_le_bytes()).collect();
    let clean: Vec<u8> = pano(2.0, 4).iter().flat_map(|x| x.to_le_bytes()).collect();
    let dtype = safetensors::Dtype::F32;
    let a = safetensors::tensor::TensorView::new(dtype, vec![36, 4], &infected).unwrap();
    let b = safetensors::tensor::TensorView::new(dtype, vec![36, 4], &clean).unwrap();
    safetensors::serialize_to_file([("S_a", a), ("S_b", b)], None, &other).unwrap();
    let store = SafetensorsFeatureStore::open(&other).unwrap();
    let e = store.views("S", "a").unwrap_err();
    assert!(
        matches!(&e, FeatureError::NonFinite { key, view: 35, column: 0, value, .. }
            if key == "S_a" && *value == f32::NEG_INFINITY),
        "{e}"
    );
    let text = e.to_string();
    assert!(
        text.contains("other.safetensors") && text.contains("\"S_a\""),
        "{text}"
    );
    assert_eq!(&*store.views("S", "b").unwrap(), &pano(2.0, 4)[..]);
}
