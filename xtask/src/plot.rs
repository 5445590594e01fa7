//! PNG plots (plotters bitmap backend). Text uses the DejaVu Sans Mono font shipped in
//! `xtask/assets` (licence next to it), so no system font is needed. Colours follow the order
//! of the runs/series.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Once;

use anyhow::{Context, Result};
use plotters::prelude::*;
use plotters::style::FontStyle;
use train::eval::main_split;
use train::{EvalSet, ResultKey, Results};

const COLORS: [RGBColor; 6] = [BLACK, RED, BLUE, GREEN, MAGENTA, CYAN];
const FONT: &str = "sans-serif";
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSansMono.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // the bytes are a valid TrueType font (checked by the test below)
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES);
    });
}

/// A tick label without the float formatter's trailing `.0`: whole numbers as integers
/// (`100`, not `100.0`, which the monospace font spaces out as "100. 0"), others with at most
/// three decimals, trailing zeros dropped (`0.25`, `1.5`).
pub fn tick_label(v: &f64) -> String {
    let r = v.round();
    if (v - r).abs() < 1e-9 * v.abs().max(1.0) {
        return format!("{}", r as i64);
    }
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// Exponential moving average with TensorBoard's debiasing (`smoothing` = weight of the past,
/// 0 = the raw curve): `m_t = w·m_{t−1} + (1 − w)·x_t`, shown as `m_t / (1 − w^t)`.
pub fn ema(points: &[(f64, f64)], smoothing: f64) -> Vec<(f64, f64)> {
    let mut m = 0.0;
    let mut debias = 1.0;
    points
        .iter()
        .map(|&(x, y)| {
            m = smoothing * m + (1.0 - smoothing) * y;
            debias *= smoothing;
            (x, if debias < 1.0 { m / (1.0 - debias) } else { y })
        })
        .collect()
}

/// The smoothing of the loss curve in [`training_curves`].
const LOSS_SMOOTHING: f64 = 0.8;

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{}: {e}", path.display())
}

/// SR (val_unseen, else the first split) against the number of blocked edges 0..3, one line per
/// run (the paper's zero-shot figure). x: 0 = R2R, 1..3 = Block-x; y: 0..100 %.
pub fn sr_vs_blocks(path: &Path, rows: &[(String, Results)]) -> Result<()> {
    atomic_png(path, |tmp| draw_sr_vs_blocks(tmp, rows))
}

/// Draws into a temporary `.png` beside `path`, then renames it there: a reader never sees a
/// half-written plot.
fn atomic_png(path: &Path, draw: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp.png", std::process::id()));
    let res = draw(&tmp)
        .and_then(|()| std::fs::rename(&tmp, path).with_context(|| format!("{}", path.display())));
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res
}

fn draw_sr_vs_blocks(path: &Path, rows: &[(String, Results)]) -> Result<()> {
    register_font();
    let root = BitMapBackend::new(path, (720, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let split = rows
        .iter()
        .find_map(|(_, r)| main_split(r))
        .unwrap_or_default();
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .caption(format!("SR vs blocked edges ({split})"), (FONT, 22))
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.2f64..3.2f64, 0f64..100f64)
        .map_err(err(path))?;
    chart
        .configure_mesh()
        .x_labels(4)
        // the number of blocked edges (the monospace font spaces out "Block-1" as "Block- 1")
        .x_label_formatter(&|x| match x.round() as i64 {
            0 => "0 (R2R)".into(),
            k @ 1..=3 => k.to_string(),
            _ => String::new(),
        })
        .y_label_formatter(&tick_label)
        .x_desc("blocked edges per episode")
        .y_desc("SR (%)")
        .label_style((FONT, 15))
        .draw()
        .map_err(err(path))?;
    for (r, (label, res)) in rows.iter().enumerate() {
        let Some(split) = main_split(res) else {
            continue;
        };
        let sets = [
            EvalSet::R2r,
            EvalSet::Block(1),
            EvalSet::Block(2),
            EvalSet::Block(3),
        ];
        let pts: Vec<(f64, f64)> = sets
            .into_iter()
            .enumerate()
            .filter_map(|(x, set)| {
                res.get(&ResultKey::new(split, set))
                    .map(|m| (x as f64, m.sr))
            })
            .collect();
        let c = COLORS[r % COLORS.len()];
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))
            .map_err(err(path))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled())))
            .map_err(err(path))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, 15))
        .draw()
        .map_err(err(path))?;
    root.present().map_err(err(path))?;
    Ok(())
}

/// Training curves from `metrics.jsonl`: top panel the training loss per logged iteration
/// (faint) and its [`ema`] (solid), bottom panel the eval SR of every `split/set` (0..100 %),
/// a marker at each evaluation; x = iteration.
pub fn training_curves(path: &Path, metrics: &Path) -> Result<()> {
    atomic_png(path, |tmp| draw_training_curves(tmp, metrics))
}

fn draw_training_curves(path: &Path, metrics: &Path) -> Result<()> {
    register_font();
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
    let name = metrics
        .parent()
        .and_then(|p| p.file_name())
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let root = BitMapBackend::new(path, (800, 860)).into_drawing_area();
    root.fill(&WHITE).map_err(err(path))?;
    let (top, bottom) = root.split_vertically(420);
    let mut c1 = ChartBuilder::on(&top)
        .margin(20)
        .caption(format!("{name}: training loss"), (FONT, 20))
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..max_it, 0f64..max_loss * 1.05)
        .map_err(err(path))?;
    c1.configure_mesh()
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .x_desc("iteration")
        .y_desc("loss")
        .label_style((FONT, 14))
        .draw()
        .map_err(err(path))?;
    let smoothed = ema(&loss, LOSS_SMOOTHING);
    c1.draw_series(LineSeries::new(loss, BLACK.mix(0.25).stroke_width(1)))
        .map_err(err(path))?
        .label("raw")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.25)));
    c1.draw_series(LineSeries::new(smoothed, BLACK.stroke_width(2)))
        .map_err(err(path))?
        .label("smoothed (EMA)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    c1.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, 13))
        .draw()
        .map_err(err(path))?;
    let mut c2 = ChartBuilder::on(&bottom)
        .margin(20)
        .caption(format!("{name}: eval SR"), (FONT, 20))
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..max_it, 0f64..100f64)
        .map_err(err(path))?;
    c2.configure_mesh()
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .x_desc("iteration")
        .y_desc("SR (%)")
        .label_style((FONT, 14))
        .draw()
        .map_err(err(path))?;
    let has_sr = !sr.is_empty();
    for (i, (label, pts)) in sr.into_iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        c2.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(err(path))?
            .label(label)
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (20, 0)], c.stroke_width(2))
                    + Circle::new((10, 0), 4, c.filled())
            });
        c2.draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(err(path))?;
    }
    if has_sr {
        c2.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font((FONT, 13))
            .draw()
            .map_err(err(path))?;
    }
    root.present().map_err(err(path))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_font_is_valid() {
        assert!(plotters::style::register_font("test-font", FontStyle::Normal, FONT_BYTES).is_ok());
    }

    #[test]
    fn tick_labels_have_no_trailing_zero() {
        let cases = [
            (100.0, "100"),
            (0.0, "0"),
            (-0.0, "0"),
            (20.0, "20"),
            (2.5, "2.5"),
            (0.25, "0.25"),
            (0.1 + 0.2, "0.3"),
            (1.0 / 3.0, "0.333"),
            (-1.5, "-1.5"),
            (1e-12, "0"),
        ];
        for (v, want) in cases {
            assert_eq!(tick_label(&v), want, "{v}");
        }
    }

    #[test]
    fn ema_is_debiased() {
        // w = 0.5: m1 = 0.5·4 = 2 → 2/(1−0.5) = 4; m2 = 0.5·2 + 0.5·2 = 2 → 2/(1−0.25) = 8/3;
        // m3 = 0.5·2 + 0.5·8 = 5 → 5/(1−0.125) = 40/7
        let pts = [(1.0, 4.0), (2.0, 2.0), (3.0, 8.0)];
        let s = ema(&pts, 0.5);
        let want = [4.0, 8.0 / 3.0, 40.0 / 7.0];
        for ((x, y), (p, w)) in s.iter().zip(pts.iter().zip(want)) {
            assert_eq!(*x, p.0);
            assert!((y - w).abs() < 1e-12, "{y} vs {w}");
        }
        assert_eq!(ema(&pts, 0.0), pts.to_vec());
    }

    #[test]
    fn plots_are_written_as_png() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("run").join("metrics.jsonl");
        std::fs::create_dir_all(m.parent().unwrap()).unwrap();
        std::fs::write(
            &m,
            "{\"iter\":10,\"loss\":3.0}\n{\"iter\":20,\"loss\":2.0}\n\
             {\"iter\":20,\"eval\":{\"val_unseen/r2r\":{\"SR\":40.0}}}\n",
        )
        .unwrap();
        let png = dir.path().join("curves.png");
        training_curves(&png, &m).unwrap();
        let mut res = Results::new();
        for (k, sr) in [("val_unseen/r2r", 40.0), ("val_unseen/block1", 20.0)] {
            res.insert(
                k.parse().unwrap(),
                train::SetMetrics {
                    tl: 1.0,
                    ne: 1.0,
                    sr,
                    spl: sr,
                    osr: sr,
                    ndtw: sr,
                    episodes: 1,
                },
            );
        }
        let png2 = dir.path().join("sr.png");
        sr_vs_blocks(&png2, &[("a".to_string(), res)]).unwrap();
        for p in [&png, &png2] {
            let bytes = std::fs::read(p).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", p.display());
        }
    }
}
