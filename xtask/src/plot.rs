//! Font-free PNG plots (plotters bitmap backend, no text: the project ships no font, and a
//! system font would be a system dependency). Colours follow the order of the runs/series.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;
use train::SetMetrics;

const COLORS: [RGBColor; 6] = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{}: {e}", path.display())
}

/// SR (val_unseen, else the first split) against the number of blocked edges 0..3, one line per
/// run (the paper's zero-shot figure). x: 0 = R2R, 1..3 = Block-x; y: 0..100 %.
pub fn sr_vs_blocks(path: &Path, rows: &[(String, BTreeMap<String, SetMetrics>)]) -> Result<()> {
    let root = BitMapBackend::new(path, (640, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(30)
        .build_cartesian_2d(-0.2f64..3.2f64, 0f64..100f64)
        .map_err(err(path))?;
    // light grid every 10 % and one vertical line per block count (no text)
    for y in (0..=10).map(|k| k as f64 * 10.0) {
        chart
            .draw_series(LineSeries::new(
                [(-0.2, y), (3.2, y)],
                RGBColor(220, 220, 220),
            ))
            .map_err(err(path))?;
    }
    for x in 0..=3 {
        chart
            .draw_series(LineSeries::new(
                [(x as f64, 0.0), (x as f64, 100.0)],
                RGBColor(200, 200, 200),
            ))
            .map_err(err(path))?;
    }
    for (r, (_, res)) in rows.iter().enumerate() {
        let Some(split) = crate::eval::main_split(res) else {
            continue;
        };
        let pts: Vec<(f64, f64)> = ["r2r", "block1", "block2", "block3"]
            .iter()
            .enumerate()
            .filter_map(|(x, set)| res.get(&format!("{split}/{set}")).map(|m| (x as f64, m.sr)))
            .collect();
        let c = COLORS[r % COLORS.len()];
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))
            .map_err(err(path))?;
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
            .map_err(err(path))?;
    }
    root.present().map_err(err(path))?;
    Ok(())
}

/// Training curves from `metrics.jsonl`: top panel the training loss per logged iteration,
/// bottom panel the eval SR of every `split/set` (0..100 %), x = iteration.
pub fn training_curves(path: &Path, metrics: &Path) -> Result<()> {
    let text =
        std::fs::read_to_string(metrics).with_context(|| format!("{}", metrics.display()))?;
    let mut loss = Vec::new();
    let mut sr: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        let Some(it) = v["iter"].as_f64() else {
            continue;
        };
        if let Some(l) = v["loss"].as_f64() {
            loss.push((it, l));
        }
        if let Some(ev) = v["eval"].as_object() {
            for (k, m) in ev {
                if let Some(s) = m["SR"].as_f64() {
                    sr.entry(k.clone()).or_default().push((it, s));
                }
            }
        }
    }
    let max_it = loss
        .iter()
        .chain(sr.values().flatten())
        .map(|p| p.0)
        .fold(1.0, f64::max);
    let max_loss = loss.iter().map(|p| p.1).fold(1e-6, f64::max);
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let (top, bottom) = root.split_vertically(400);
    let mut c1 = ChartBuilder::on(&top)
        .margin(25)
        .build_cartesian_2d(0f64..max_it, 0f64..max_loss * 1.05)
        .map_err(err(path))?;
    c1.draw_series(LineSeries::new(loss, BLACK.stroke_width(2)))
        .map_err(err(path))?;
    let mut c2 = ChartBuilder::on(&bottom)
        .margin(25)
        .build_cartesian_2d(0f64..max_it, 0f64..100f64)
        .map_err(err(path))?;
    for y in (0..=10).map(|k| k as f64 * 10.0) {
        c2.draw_series(LineSeries::new(
            [(0.0, y), (max_it, y)],
            RGBColor(220, 220, 220),
        ))
        .map_err(err(path))?;
    }
    for (i, (_, pts)) in sr.into_iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        c2.draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map_err(err(path))?;
    }
    root.present().map_err(err(path))?;
    Ok(())
}
