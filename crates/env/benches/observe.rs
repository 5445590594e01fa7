//! Speed of the candidate caches (all real scans) and of batched observations.
//! `VLN_DATA_DIR=../shared/data cargo bench -p obvln-env` (skips without real data).

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use obvln_data::features::{FeatureError, FeatureStore, NUM_VIEWS, ViewFeatures};
use obvln_env::{EnvConfig, Episode, NavEnv, World};

/// Every panorama gets the same 36 × 768 zeros (no I/O: measures the environment itself).
struct ConstStore(ViewFeatures);

impl FeatureStore for ConstStore {
    fn dim(&self) -> usize {
        768
    }
    fn views(&self, _: &str, _: &str) -> Result<ViewFeatures, FeatureError> {
        Ok(self.0.clone())
    }
}

fn bench(c: &mut Criterion) {
    let Some(root) = obvln_io::real_data_or_skip("obvln-env benches") else {
        return;
    };
    let conn = root.join("connectivity");
    let graphs = obvln_graph::load_all(&conn).unwrap();
    c.bench_function("candidate caches, 90 scans", |b| {
        b.iter(|| World::from_graphs(&graphs))
    });
    let world = Arc::new(World::from_graphs(&graphs));
    let store = Arc::new(ConstStore(vec![0f32; NUM_VIEWS * 768].into()));
    // 64 episodes: the first 64 graph nodes with a blocked first edge, spread over scans
    let mut eps = Vec::new();
    'outer: for (scan, g) in &graphs {
        for i in 0..g.len() {
            if let Some(&(j, _)) = g.neighbors(i).first() {
                eps.push(Episode {
                    instr_id: format!("{}_0", eps.len()),
                    scan: scan.clone(),
                    path_id: "0".into(),
                    heading: 1.0,
                    path: vec![g.id(i).to_string()],
                    endpoint: g.id(j).to_string(),
                    blocked: vec![[g.id(i).to_string(), g.id(j).to_string()]],
                    ..Episode::default()
                });
                if eps.len() == 64 {
                    break 'outer;
                }
                break;
            }
        }
    }
    let mut env = NavEnv::new(world, store, None, EnvConfig::default());
    env.reset(eps).unwrap();
    c.bench_function("observations, batch 64 (blocked, seen nodes)", |b| {
        b.iter(|| env.observations().unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
