//! Steps 01–06 and the features end to end on the synthetic world with synthetic panoramas, the
//! synthetic inpainter and scorer, and a small image encoder (4 × 4 grey thumbnails: 16 floats per
//! view, the small world's feature width): the output store is what the environment reads, a rerun
//! redoes nothing and writes the same bytes, a lost entry is redone alone.

use std::path::Path;

use obvln_data::features::{InpaintStore, SafetensorsFeatureStore};
use obvln_uno_visual::image::Rgb;
use obvln_uno_visual::pipeline::{FeatureExtractor, PipelineConfig, SyntheticViews, entries, run};
use obvln_uno_visual::select::{MaskOverlapScorer, SyntheticInpainter};
use obvln_uno_visual::{Fidelity, VisualError};

struct Thumbnails;

impl FeatureExtractor for Thumbnails {
    fn dim(&self) -> usize {
        16
    }
    fn extract(&mut self, views: &[Rgb]) -> Result<Vec<f32>, VisualError> {
        let mut out = Vec::with_capacity(36 * 16);
        for v in views {
            for by in 0..4 {
                for bx in 0..4 {
                    let (mut sum, mut n) = (0.0f64, 0.0f64);
                    for y in (by * 120..(by + 1) * 120).step_by(4) {
                        for x in (bx * 160..(bx + 1) * 160).step_by(4) {
                            let p = v.pixel(x, y);
                            sum += (p[0] as f64 + p[1] as f64 + p[2] as f64) / 765.0;
                            n += 1.0;
                        }
                    }
                    out.push((sum / n) as f32);
                }
            }
        }
        Ok(out)
    }
}

fn run_once(
    root: &Path,
    out: &Path,
    fidelity: Fidelity,
    limit: usize,
) -> obvln_uno_visual::pipeline::PipelineReport {
    let graphs = obvln_graph::load_all(&root.join("connectivity")).unwrap();
    let all = entries(
        &root.join("R2R-UNO/block_edge_list.json"),
        &graphs,
        fidelity,
    )
    .unwrap();
    let cfg = PipelineConfig {
        fidelity,
        seed: 3,
        out: out.to_path_buf(),
        progress: false,
    };
    run(
        &all[..limit.min(all.len())],
        &mut SyntheticViews::new(1),
        &mut SyntheticInpainter { seed: 2 },
        &mut MaskOverlapScorer,
        &mut Thumbnails,
        &cfg,
    )
    .unwrap()
}

#[test]
fn synthetic_panoramas_end_to_end_resumable_and_read_by_the_store() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("world");
    obvln_synth::generate(&obvln_synth::SynthConfig::small(5), &root).unwrap();
    let out = tmp.path().join("visual");
    let first = run_once(&root, &out, Fidelity::Fixed, 4);
    assert_eq!(
        (first.entries, first.scored_now, first.projected_now),
        (4, 4, 4)
    );
    for f in [
        "edge_info.json",
        "inpaint_score.json",
        "qualified_candidates.json",
        "final_list.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let scores: serde_json::Map<String, serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("inpaint_score.json")).unwrap()).unwrap();
    assert_eq!(scores.len(), 40);
    let store_file = out.join("inpaint_features.safetensors");
    let bytes = std::fs::read(&store_file).unwrap();
    let store = SafetensorsFeatureStore::open(&store_file).unwrap();
    assert_eq!(store.len(), 4);
    assert_eq!(InpaintStore::dim(&store), 16);
    // fixed fidelity writes both directions of an edge: the environment's two lookups
    let graphs = obvln_graph::load_all(&root.join("connectivity")).unwrap();
    let all = entries(
        &root.join("R2R-UNO/block_edge_list.json"),
        &graphs,
        Fidelity::Fixed,
    )
    .unwrap();
    let (a, b) = (&all[0].key, &all[1].key);
    assert_eq!((&a.here, &a.other), (&b.other, &b.here));
    for k in [a, b] {
        let v = store
            .inpainted(&k.scan, &k.path_id, &k.here, &k.other)
            .unwrap()
            .unwrap();
        assert_eq!(v.len(), 36 * 16);
    }
    // the target view changed (an object was pasted), a view far from it did not
    let views = SyntheticViews::new(1);
    let mut views = views;
    let mut plain = Thumbnails;
    let original: Vec<Rgb> = (0..36)
        .map(|ix| {
            obvln_uno_visual::pipeline::ViewSource::view(&mut views, &a.scan, &a.here, ix).unwrap()
        })
        .collect();
    let plain = plain.extract(&original).unwrap();
    let edited = store
        .inpainted(&a.scan, &a.path_id, &a.here, &a.other)
        .unwrap()
        .unwrap();
    let p = all[0].target.point_id;
    let far = (p % 12 + 6) % 12 + 12;
    assert_ne!(&edited[p * 16..(p + 1) * 16], &plain[p * 16..(p + 1) * 16]);
    assert_eq!(
        &edited[far * 16..(far + 1) * 16],
        &plain[far * 16..(far + 1) * 16]
    );

    // a rerun finds every entry done and writes the same store
    let again = run_once(&root, &out, Fidelity::Fixed, 4);
    assert_eq!((again.scored_now, again.projected_now), (0, 0));
    assert_eq!(std::fs::read(&store_file).unwrap(), bytes);
    // an entry lost mid-run is redone alone, to the same bytes
    let lost = out
        .join("entries")
        .join(format!("{}.features.f32", b.feature_key()));
    std::fs::remove_file(&lost).unwrap();
    let redo = run_once(&root, &out, Fidelity::Fixed, 4);
    assert_eq!((redo.scored_now, redo.projected_now), (0, 1));
    assert_eq!(std::fs::read(&store_file).unwrap(), bytes);
}
