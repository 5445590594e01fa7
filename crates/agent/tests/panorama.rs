//! DUET's panorama tokens and their padded batch on the environment's hand-made scan (see
//! `obvln-env`'s `tests/common::write_toy`); expected values derived by hand from its poses.

#[path = "../../env/tests/common/mod.rs"]
mod common;

use std::f64::consts::PI;
use std::sync::Arc;

use common::*;
use obvln_agent::duet::panorama::{PanoramaBatch, panorama_tokens};
use obvln_env::{EnvConfig, NavEnv};

#[test]
fn tokens_are_candidates_then_the_unused_views() {
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, EnvConfig::default());
    // heading 1.0 rad → view 14; candidates B, E, C, G, D at views 12, 13, 15, 15, 6
    let obs = env.reset(vec![episode("A", 1.0, "F", &[])]).unwrap();
    let toks = panorama_tokens(&obs[0]);
    // tokens: 5 candidates, then the 32 views not in {6, 12, 13, 15}
    assert_eq!(toks.len(), 37);
    assert_eq!(
        toks.iter().take(5).map(|t| t.view).collect::<Vec<_>>(),
        [12, 13, 15, 15, 6]
    );
    assert!(toks[..5].iter().all(|t| t.nav_type == 1) && toks[5..].iter().all(|t| t.nav_type == 0));
    let rest: Vec<usize> = toks[5..].iter().map(|t| t.view).collect();
    let want: Vec<usize> = (0..36).filter(|v| ![6, 12, 13, 15].contains(v)).collect();
    assert_eq!(rest, want);
    assert_eq!(toks[5].loc_fts()[4..], [1.0, 1.0, 1.0]);
    assert!(close4(toks[2].angle, af(30.0 * DEG, 0.0)));
    let batch = PanoramaBatch::from_observations(&obs);
    assert_eq!((batch.batch, batch.max_len, batch.feature_dim), (1, 37, 2));
    assert_eq!(&batch.img_fts[..4], &[0.0, 12.0, 0.0, 13.0]);
}

#[test]
fn candidate_tokens_take_the_inpainted_feature_of_their_view() {
    let mut store = MemInpaint::default();
    store.map.insert("toy_7_A_C".to_string(), tagged(50.0));
    let (_d, world) = toy_world();
    let inpaint: Arc<dyn obvln_data::features::InpaintStore> = Arc::new(store);
    let mut env = NavEnv::new(world, toy_features(), Some(inpaint), EnvConfig::default());
    let obs = env
        .reset(vec![episode("A", 0.0, "C", &[["A", "C"]])])
        .unwrap();
    assert!(obs[0].inpainted);
    let b = PanoramaBatch::from_observations(&obs);
    assert_eq!(&b.img_fts[..2], &[50.0, 12.0]);
}

#[test]
fn blocked_candidates_lose_their_token() {
    let cfg = EnvConfig {
        seen_nodes: false,
        ..EnvConfig::default()
    };
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, cfg);
    let obs = env
        .reset(vec![episode("A", 1.0, "C", &[["A", "C"]])])
        .unwrap();
    // G keeps view 15 as a candidate token; C's token is gone
    let toks = panorama_tokens(&obs[0]);
    assert_eq!(toks.len(), 4 + 36 - 4);
}

#[test]
fn seen_nodes_follow_the_candidates_with_their_view_centre_angle() {
    let eval = EnvConfig {
        training: false,
        ..EnvConfig::default()
    };
    let (_d, world) = toy_world();
    let mut env = NavEnv::new(world, toy_features(), None, eval);
    // C blocked: seen from A at view 15 (90°, 0), relative to the base view 14 (60°)
    let obs = env
        .reset(vec![episode("A", 1.0, "C", &[["A", "C"]])])
        .unwrap();
    let s30 = 30.0 * DEG;
    // tokens: candidates, the seen node (nav type 1, its view), then views not used by either
    let toks = panorama_tokens(&obs[0]);
    assert_eq!(
        toks.iter()
            .take(5)
            .map(|t| (t.view, t.nav_type))
            .collect::<Vec<_>>(),
        [(12, 1), (13, 1), (15, 1), (6, 1), (15, 1)]
    );
    assert_eq!(toks.len(), 5 + 32);
    assert!(close4(toks[4].angle, af(s30, 0.0)));
}

/// On every included viewpoint of a real scan (facing view 17 = 150°, elevation 0): candidate
/// tokens first, then the views no candidate uses, ascending, with their angle relative to view
/// 17 derived here from the view grid.
#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn real_scan_tokens_are_candidates_then_unused_views() {
    let root = obvln_io::require_real_data("real_scan_tokens_are_candidates_then_unused_views");
    let scan = "17DRP5sb8fy";
    let world =
        Arc::new(obvln_env::World::load_scans(&root.join("connectivity"), &[scan]).unwrap());
    let graph = world.scene(scan).unwrap().graph.clone();
    let mut store = MemStore::default();
    // included viewpoints (excluded ones are not reachable by an agent)
    let ids: Vec<String> = (0..graph.len())
        .filter(|&i| graph.is_included(i))
        .map(|i| graph.id(i).to_string())
        .collect();
    for id in &ids {
        store.map.insert(format!("{scan}_{id}"), tagged(0.0));
    }
    let mut env = NavEnv::new(world, Arc::new(store), None, EnvConfig::default());
    let d30 = PI / 6.0;
    for id in &ids {
        let ep = obvln_env::Episode {
            instr_id: "x_0".into(),
            scan: scan.into(),
            path_id: "x".into(),
            heading: 2.5, // → view 17
            path: vec![id.clone()],
            endpoint: id.clone(),
            ..obvln_env::Episode::default()
        };
        let o = env.reset(vec![ep]).unwrap().remove(0);
        assert_eq!(o.view_index, 17);
        let used: std::collections::BTreeSet<usize> =
            o.candidates.iter().map(|c| c.point_id).collect();
        let toks = panorama_tokens(&o);
        assert_eq!(toks.len(), o.candidates.len() + 36 - used.len());
        let cand_views: Vec<usize> = toks[..o.candidates.len()].iter().map(|t| t.view).collect();
        let want_views: Vec<usize> = o.candidates.iter().map(|c| c.point_id).collect();
        assert_eq!(cand_views, want_views);
        let plain: Vec<usize> = toks[o.candidates.len()..].iter().map(|t| t.view).collect();
        assert_eq!(
            plain,
            (0..36).filter(|v| !used.contains(v)).collect::<Vec<_>>()
        );
        for t in &toks[o.candidates.len()..] {
            let (h, e) = (
                (t.view % 12) as f64 * d30 - 5.0 * d30,
                (t.view / 12) as f64 * d30 - d30,
            );
            assert!(close4(t.angle, af(h, e)), "view {}", t.view);
            assert_eq!(t.nav_type, 0);
        }
    }
}
