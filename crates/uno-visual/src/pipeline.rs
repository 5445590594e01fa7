//! Steps 01–06 and the features, end to end, for the entries of `block_edge_list.json`, resumable
//! per entry (every per-entry result is its own atomically written file; a rerun skips what is
//! there, so a crash or Ctrl-C loses no finished entry).
//!
//! Output directory (reference names where the scripts have them): `edge_info.json` (step 01),
//! `masks/<scan>/<path>/<vpA>/<vpB>/<pointId>.png` (step 02's target masks, the input a user's own
//! inpainting needs), `inpaint_score.json` and `qualified_candidates.json` (step 04, keys
//! `<scan>/<path>/<vpA>/<vpB>/<pointId>_<obj>.jpg`), `final_list.json` (step 05),
//! `inpaint_features.safetensors` (the features, our store, keys `{scan}_{path}_{vpA}_{vpB}`), and
//! the per-entry state under `entries/`.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use obvln_env::ScanLayout;
use obvln_graph::ScanGraph;

use crate::image::Rgb;
use crate::mask::{NeighbourRule, neighbours, target_mask};
use crate::project::{project_to_neighbour, view_homography};
use crate::render::{WaveScene, render_view};
use crate::select::{EntryKey, Inpainter, OBJECTS, Scorer, candidate_name, choose, top3};
use crate::target::{TargetView, target_view};
use crate::{Fidelity, VisualError};

/// Where the 36 original views of a viewpoint come from.
pub trait ViewSource {
    fn view(&mut self, scan: &str, viewpoint: &str, ix: usize) -> Result<Rgb, VisualError>;
}

/// MatterSim renders in the layout the scripts read: `<dir>/<scan>/<vp>/<ix>.jpg`.
#[derive(Debug, Clone)]
pub struct DirectoryViews {
    pub dir: PathBuf,
}

impl ViewSource for DirectoryViews {
    fn view(&mut self, scan: &str, viewpoint: &str, ix: usize) -> Result<Rgb, VisualError> {
        crate::io::read_rgb(
            &self
                .dir
                .join(scan)
                .join(viewpoint)
                .join(format!("{ix}.jpg")),
        )
    }
}

/// Synthetic 360° scenes, one per viewpoint (seeded by the scan, the viewpoint and `seed`),
/// rendered to the 36 views; the last viewpoint's views are cached.
#[derive(Debug, Clone, Default)]
pub struct SyntheticViews {
    pub seed: u64,
    cache: Option<(String, String, Vec<Rgb>)>,
}

impl SyntheticViews {
    pub fn new(seed: u64) -> Self {
        SyntheticViews { seed, cache: None }
    }
}

impl ViewSource for SyntheticViews {
    fn view(&mut self, scan: &str, viewpoint: &str, ix: usize) -> Result<Rgb, VisualError> {
        let hit = matches!(&self.cache, Some((s, v, _)) if s == scan && v == viewpoint);
        if !hit {
            let key = EntryKey {
                scan: scan.into(),
                path_id: String::new(),
                here: viewpoint.into(),
                other: String::new(),
            };
            let scene = WaveScene::new(key.seed(self.seed));
            let views = (0..36).map(|i| render_view(&scene, i)).collect();
            self.cache = Some((scan.into(), viewpoint.into(), views));
        }
        let views = &self.cache.as_ref().expect("filled above").2;
        Ok(views[ix].clone())
    }
}

/// The image encoder of the features: 36 views → 36 × `dim` floats.
pub trait FeatureExtractor {
    fn dim(&self) -> usize;
    fn extract(&mut self, views: &[Rgb]) -> Result<Vec<f32>, VisualError>;
}

/// One unit of work with its step-01 record.
#[derive(Debug, Clone)]
pub struct Entry {
    pub key: EntryKey,
    pub target: TargetView,
}

/// The entries of `block_edge_list.json` in its order (scans, then path ids as strings, then
/// path order); `fixed` fidelity adds the reverse direction of every edge (the environment asks
/// for both). Each gets its step-01 target view.
pub fn entries(
    block_edge_list: &Path,
    graphs: &BTreeMap<String, Arc<ScanGraph>>,
    fidelity: Fidelity,
) -> Result<Vec<Entry>, VisualError> {
    let list = obvln_data::annotations::load_redundant_edges(block_edge_list).map_err(|e| {
        VisualError::Data {
            file: block_edge_list.to_path_buf(),
            problem: e.to_string(),
        }
    })?;
    let bad = |problem: String| VisualError::Data {
        file: block_edge_list.to_path_buf(),
        problem,
    };
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (scan, paths) in &list {
        let graph = graphs
            .get(scan)
            .ok_or_else(|| bad(format!("scan {scan:?} has no connectivity graph")))?;
        let layout = ScanLayout::from_graph(graph);
        for (path_id, edges) in paths {
            for [a, b] in edges {
                let mut dirs = vec![(a, b)];
                if fidelity == Fidelity::Fixed {
                    dirs.push((b, a));
                }
                for (here, other) in dirs {
                    let key = EntryKey {
                        scan: scan.clone(),
                        path_id: path_id.clone(),
                        here: here.clone(),
                        other: other.clone(),
                    };
                    if !seen.insert(key.clone()) {
                        continue;
                    }
                    let (i, j) = (graph.index(here), graph.index(other));
                    let (Some(i), Some(j)) = (i, j) else {
                        return Err(bad(format!(
                            "{scan}/{path_id}: edge {here}-{other} names an unknown viewpoint"
                        )));
                    };
                    let target = target_view(&layout, i, j).ok_or_else(|| {
                        bad(format!(
                            "{scan}/{path_id}: {other} is not a navigable neighbour of {here}"
                        ))
                    })?;
                    out.push(Entry { key, target });
                }
            }
        }
    }
    Ok(out)
}

/// The run's settings.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    pub fidelity: Fidelity,
    pub seed: u64,
    pub out: PathBuf,
    pub progress: bool,
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PipelineReport {
    pub entries: usize,
    /// Entries scored / projected in this run (the others were already done).
    pub scored_now: usize,
    pub projected_now: usize,
    /// Entries none of whose candidates qualified (step 05's top-3 fallback).
    pub fallbacks: usize,
    /// Neighbours the released step 06 cannot process (`p + 24` gives view 36, or a view without
    /// a step-02 mask), skipped in `reference` fidelity.
    pub skipped_neighbours: usize,
}

fn entry_file(out: &Path, key: &EntryKey, what: &str) -> PathBuf {
    out.join("entries")
        .join(format!("{}.{what}", key.feature_key()))
}

fn candidate_key(e: &Entry, object: &str) -> String {
    format!(
        "{}/{}",
        e.key.rel_dir().display(),
        candidate_name(e.target.point_id, object)
    )
}

/// Runs steps 01–06 and the features over `entries`.
pub fn run(
    entries: &[Entry],
    views: &mut dyn ViewSource,
    inpainter: &mut dyn Inpainter,
    scorer: &mut dyn Scorer,
    extractor: &mut dyn FeatureExtractor,
    cfg: &PipelineConfig,
) -> Result<PipelineReport, VisualError> {
    let out = &cfg.out;
    let mut report = PipelineReport {
        entries: entries.len(),
        ..Default::default()
    };
    // step 01: edge_info.json {path_id: {"vpA_vpB": record}}
    let mut edge_info: serde_json::Map<String, serde_json::Value> = serde_json::Map::new();
    for e in entries {
        let per_path = edge_info
            .entry(e.key.path_id.clone())
            .or_insert_with(|| serde_json::Value::Object(Default::default()));
        if let serde_json::Value::Object(m) = per_path {
            m.insert(
                format!("{}_{}", e.key.here, e.key.other),
                serde_json::to_value(&e.target).map_err(|err| VisualError::Data {
                    file: out.join("edge_info.json"),
                    problem: err.to_string(),
                })?,
            );
        }
    }
    obvln_io::atomic_write_json(&out.join("edge_info.json"), &edge_info, Some(4))?;

    // steps 02–04 per entry: mask, ten candidates, their scores
    let pb = bar(cfg, entries.len(), "score");
    let mut scores: Vec<[f64; 10]> = Vec::with_capacity(entries.len());
    for e in entries {
        let file = entry_file(out, &e.key, "scores.json");
        let s: [f64; 10] = if file.is_file() {
            obvln_io::read_json(&file)?
        } else {
            let mask = target_mask(e.target.point_id, e.target.pos);
            let mask_file = out
                .join("masks")
                .join(e.key.rel_dir())
                .join(format!("{}.png", e.target.point_id));
            crate::io::write_gray(&mask_file, &mask)?;
            let view = views.view(&e.key.scan, &e.key.here, e.target.point_id)?;
            let mut s = [0.0; 10];
            for (o, object) in OBJECTS.iter().enumerate() {
                let cand = inpainter.inpaint(&e.key, e.target.point_id, &view, &mask, object)?;
                s[o] = scorer.score(&e.key, e.target.point_id, &cand, &mask, object)?;
            }
            obvln_io::atomic_write_json(&file, &s, None)?;
            report.scored_now += 1;
            s
        };
        scores.push(s);
        pb.inc(1);
    }
    pb.finish_and_clear();
    let mut all_scores = serde_json::Map::new();
    for (e, s) in entries.iter().zip(&scores) {
        for (o, object) in OBJECTS.iter().enumerate() {
            all_scores.insert(candidate_key(e, object), s[o].into());
        }
    }
    obvln_io::atomic_write_json(&out.join("inpaint_score.json"), &all_scores, Some(4))?;

    // step 04: one GMM per category over all entries
    let mut qualified = vec![[false; 10]; entries.len()];
    for o in 0..OBJECTS.len() {
        let column: Vec<f64> = scores.iter().map(|s| s[o]).collect();
        for i in crate::gmm::qualified(&column) {
            qualified[i][o] = true;
        }
    }
    let mut kept = serde_json::Map::new();
    for (i, e) in entries.iter().enumerate() {
        for (o, object) in OBJECTS.iter().enumerate() {
            if qualified[i][o] {
                kept.insert(candidate_key(e, object), scores[i][o].into());
            }
        }
    }
    obvln_io::atomic_write_json(&out.join("qualified_candidates.json"), &kept, Some(4))?;

    // step 05 choice, step 06 projection, features
    let rule = match cfg.fidelity {
        Fidelity::Reference => NeighbourRule::Step06,
        Fidelity::Fixed => NeighbourRule::Step02,
    };
    let mut stream = cfg.seed;
    let mut final_list = serde_json::Map::new();
    let pb = bar(cfg, entries.len(), "project");
    for (i, e) in entries.iter().enumerate() {
        let mut candidates: Vec<usize> = (0..10).filter(|&o| qualified[i][o]).collect();
        if candidates.is_empty() {
            report.fallbacks += 1;
            candidates = top3(&scores[i]);
        }
        let chosen = choose(&candidates, cfg.fidelity, &e.key, cfg.seed, &mut stream);
        let name = candidate_name(e.target.point_id, OBJECTS[chosen]);
        final_list.insert(
            format!("all_inpaint_results/{}", e.key.rel_dir().display()),
            name.into(),
        );
        let file = entry_file(out, &e.key, "features.f32");
        let step02 = neighbours(e.target.point_id, NeighbourRule::Step02);
        let targets: Vec<usize> = neighbours(e.target.point_id, rule)
            .into_iter()
            .filter(|n| *n < 36 && step02.contains(n))
            .collect();
        report.skipped_neighbours += neighbours(e.target.point_id, rule).len() - targets.len();
        if !file.is_file() {
            let mut all: Vec<Rgb> = (0..36)
                .map(|ix| views.view(&e.key.scan, &e.key.here, ix))
                .collect::<Result<_, _>>()?;
            let p = e.target.point_id;
            let mask = target_mask(p, e.target.pos);
            let inpainted = inpainter.inpaint(&e.key, p, &all[p], &mask, OBJECTS[chosen])?;
            for &n in &targets {
                all[n] = project_to_neighbour(&inpainted, &mask, &all[n], &view_homography(p, n));
            }
            all[p] = inpainted;
            let features = extractor.extract(&all)?;
            if features.len() != 36 * extractor.dim() {
                return Err(VisualError::Data {
                    file: file.clone(),
                    problem: format!(
                        "the extractor gave {} floats, expected 36 × {}",
                        features.len(),
                        extractor.dim()
                    ),
                });
            }
            let bytes: Vec<u8> = features.iter().flat_map(|x| x.to_le_bytes()).collect();
            obvln_io::atomic_write_bytes(&file, &bytes)?;
            report.projected_now += 1;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    obvln_io::atomic_write_json(&out.join("final_list.json"), &final_list, Some(4))?;

    // the feature store, from the per-entry files
    let dim = extractor.dim();
    let mut order: HashMap<String, &EntryKey> = HashMap::new();
    for e in entries {
        order.insert(e.key.feature_key(), &e.key);
    }
    let mut keys: Vec<String> = order.keys().cloned().collect();
    keys.sort();
    let store = out.join("inpaint_features.safetensors");
    obvln_data::features::write_features_with(
        &store,
        dim,
        obvln_data::features::FeatureKind::Inpaint,
        &keys,
        |_, k, buf| {
            let f = entry_file(out, order[k], "features.f32");
            let bytes = std::fs::read(&f).map_err(|e| obvln_io::IoError::io(&f, e))?;
            if bytes.len() != buf.len() * 4 {
                return Err(obvln_data::features::FeatureError::Invalid {
                    file: f.display().to_string(),
                    problem: format!("{} bytes, expected {}", bytes.len(), buf.len() * 4),
                });
            }
            for (x, c) in buf.iter_mut().zip(bytes.chunks_exact(4)) {
                *x = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
            Ok(())
        },
    )
    .map_err(|e| VisualError::Data {
        file: store.clone(),
        problem: e.to_string(),
    })?;
    Ok(report)
}

fn bar(cfg: &PipelineConfig, len: usize, what: &str) -> indicatif::ProgressBar {
    if cfg.progress {
        obvln_io::progress_bar(len as u64, what)
    } else {
        indicatif::ProgressBar::hidden()
    }
}
