//! `cargo bench -p obvln-metrics`: one episode's metrics (DUET-sized: 16-node trajectory, 7-node gt)
//! and a 2,349-episode aggregate (val_unseen size), distances from a dense index table.

use criterion::{Criterion, criterion_group, criterion_main};
use obvln_metrics::{Aggregate, episode_metrics};

fn bench(c: &mut Criterion) {
    // 64 nodes on a line with some jitter: d(i, j) = |x_i - x_j|.
    let xs: Vec<f64> = (0..64)
        .map(|i| i as f64 * 1.7 + (i % 3) as f64 * 0.21)
        .collect();
    let table: Vec<f64> = (0..64 * 64)
        .map(|k| (xs[k / 64] - xs[k % 64]).abs())
        .collect();
    let d = |a: &usize, b: &usize| table[a * 64 + b];
    let gt: Vec<usize> = (0..7).collect();
    let pred: Vec<usize> = [0, 1, 2, 3, 2, 3, 4, 5, 6, 7, 8, 7, 6, 5, 6, 6].to_vec();
    c.bench_function("episode_metrics 16x7", |b| {
        b.iter(|| episode_metrics(&pred, &gt, &d).unwrap())
    });
    c.bench_function("2349 episodes + aggregate", |b| {
        b.iter(|| {
            let eps: Vec<_> = (0..2349)
                .map(|_| episode_metrics(&pred, &gt, &d).unwrap())
                .collect();
            Aggregate::from_episodes(&eps).unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
