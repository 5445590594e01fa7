//! Wall-clock benchmark of R2R-UNO generation on real data (`cargo xtask bench uno`).

use std::path::Path;
use std::time::Instant;

use crate::{Fidelity, UnoError, UnoInput};

/// Timings in seconds of each run, per stage.
#[derive(Debug, Clone, Default)]
pub struct BenchReport {
    pub fidelity: Fidelity,
    pub threads: usize,
    pub entries: [usize; 3],
    pub load: Vec<f64>,
    pub step00: Vec<f64>,
    pub blocks: [Vec<f64>; 3],
    pub blocks_total: Vec<f64>,
    pub serialize: Vec<f64>,
    /// Process CPU seconds (user + system, all threads) of Blocks 1–3 generation per run, where
    /// `/proc/self/stat` is readable (10 ms resolution).
    pub blocks_cpu: Vec<f64>,
}

/// User + system CPU seconds of this process so far (Linux), all threads.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name: state is field 3; utime 14, stime 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Runs load → step00 → Blocks 1–3 → serialization (in memory) `runs` times.
pub fn bench(data_dir: &Path, runs: usize, fidelity: Fidelity) -> Result<BenchReport, UnoError> {
    let mut r = BenchReport {
        fidelity,
        threads: rayon::current_num_threads(),
        ..Default::default()
    };
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let input = UnoInput::load(data_dir)?;
        r.load.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let lists = crate::block_edge_list(&input);
        r.step00.push(t.elapsed().as_secs_f64());
        let cpu0 = process_cpu_seconds();
        let t_all = Instant::now();
        let mut sets = Vec::new();
        for n in 1..=3 {
            let t = Instant::now();
            let set = crate::generate(&input, n, fidelity)?;
            r.blocks[n - 1].push(t.elapsed().as_secs_f64());
            r.entries[n - 1] = set.num_entries();
            sets.push(set);
        }
        r.blocks_total.push(t_all.elapsed().as_secs_f64());
        if let (Some(a), Some(b)) = (cpu0, process_cpu_seconds()) {
            r.blocks_cpu.push(b - a);
        }
        let t = Instant::now();
        let mut bytes = crate::edge_list_json_bytes(&input, &lists).len();
        for set in &sets {
            bytes += crate::block_json_bytes(&input, set).len();
        }
        r.serialize.push(t.elapsed().as_secs_f64());
        std::hint::black_box(bytes);
    }
    Ok(r)
}

fn min_median(v: &[f64]) -> (f64, f64) {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "bench uno ({:?} fidelity, {} rayon threads, {} runs): min / median wall seconds",
            self.fidelity,
            self.threads,
            self.load.len()
        )?;
        let mut row = |name: String, v: &[f64]| {
            let (min, med) = min_median(v);
            writeln!(f, "  {name:<36} {min:>8.4} / {med:>8.4}")
        };
        row("load connectivity + R2R".into(), &self.load)?;
        row("step00 block_edge_list".into(), &self.step00)?;
        for n in 0..3 {
            row(
                format!("Block-{} ({} entries)", n + 1, self.entries[n]),
                &self.blocks[n],
            )?;
        }
        row("Blocks 1-3 generation".into(), &self.blocks_total)?;
        if !self.blocks_cpu.is_empty() {
            row("  (CPU-seconds, all threads)".into(), &self.blocks_cpu)?;
        }
        row(
            "JSON serialization (4 files, memory)".into(),
            &self.serialize,
        )?;
        let total: Vec<f64> = (0..self.load.len())
            .map(|i| self.load[i] + self.step00[i] + self.blocks_total[i] + self.serialize[i])
            .collect();
        row("everything (no disk writes)".into(), &total)
    }
}
