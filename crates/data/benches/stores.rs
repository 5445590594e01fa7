//! `cargo bench -p obvln-data`: reading panoramas from the memory-mapped safetensors store
//! (500 keys × [36, 768] f32, uncached and cached), writing that store, and BERT-encoding an
//! R2R instruction (with VLN_DATA_DIR only).

use criterion::{Criterion, criterion_group, criterion_main};
use obvln_data::features::{
    FeatureKind, FeatureStore, SafetensorsFeatureStore, write_features_with,
};
use obvln_data::tokenizer::{BertTokenizer, DUET_MAX_INSTR_LEN};

const KEYS: usize = 500;
const DIM: usize = 768;

fn bench(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("views.safetensors");
    let keys: Vec<String> = (0..KEYS)
        .map(|i| format!("scan{}_vp{i:04}", i % 7))
        .collect();
    let fill = |i: usize, _: &str, buf: &mut [f32]| {
        for (j, x) in buf.iter_mut().enumerate() {
            *x = (i * 31 + j) as f32 * 1e-3;
        }
        Ok(())
    };
    c.bench_function("write 500 x [36,768] store", |b| {
        b.iter(|| write_features_with(&path, DIM, FeatureKind::Views, &keys, fill).unwrap())
    });
    let store = SafetensorsFeatureStore::open(&path).unwrap();
    let mut i = 0usize;
    c.bench_function("views() uncached [36,768]", |b| {
        b.iter(|| {
            i = (i + 7919) % KEYS;
            store
                .views(&format!("scan{}", i % 7), &format!("vp{i:04}"))
                .unwrap()
        })
    });
    let cached = SafetensorsFeatureStore::open(&path).unwrap().with_cache();
    c.bench_function("views() cached [36,768]", |b| {
        b.iter(|| {
            i = (i + 7919) % KEYS;
            cached
                .views(&format!("scan{}", i % 7), &format!("vp{i:04}"))
                .unwrap()
        })
    });
    if let Some(data) = obvln_io::real_data_dir() {
        let tok = BertTokenizer::from_data_dir(&data).unwrap();
        let text = "Walk past the kitchen counter and turn left into the hallway. Stop in front of the \
                    bathroom door next to the painting.";
        c.bench_function("bert encode_instruction (22 words)", |b| {
            b.iter(|| tok.encode_instruction(text, DUET_MAX_INSTR_LEN).unwrap())
        });
    } else {
        eprintln!("SKIPPED tokenizer bench: set VLN_DATA_DIR");
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
