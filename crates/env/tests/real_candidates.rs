//! Candidates on the 90 real scans (needs VLN_DATA_DIR): the sweep port and the closed form agree,
//! and the counts are those the released connectivity files give (10,567 included viewpoints,
//! 42,936 candidates).

use std::collections::BTreeMap;

use obvln_env::candidates::{ScanLayout, closed_form_candidates, sweep_candidates};

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn sweep_and_closed_form_agree_on_all_real_viewpoints() {
    let root = obvln_io::require_real_data("sweep_and_closed_form_agree_on_all_real_viewpoints");
    let graphs = obvln_graph::load_all(&root.join("connectivity")).unwrap();
    assert_eq!(graphs.len(), 90);
    let mut hist: BTreeMap<usize, usize> = BTreeMap::new();
    let mut rows = [0usize; 3];
    let (mut included, mut total, mut shared_view_nodes) = (0, 0, 0);
    let mut max_angle_err = 0f64;
    let mut max_theta_err = 0f64;
    for (scan, g) in &graphs {
        let layout = ScanLayout::from_graph(g);
        for i in 0..layout.len() {
            if !layout.included[i] {
                continue;
            }
            included += 1;
            let a = sweep_candidates(&layout, i);
            let b = closed_form_candidates(&layout, i);
            assert_eq!(a.len(), b.len(), "{scan} {}", layout.ids[i]);
            // every neighbour appears exactly once
            assert_eq!(
                a.len(),
                layout.adjacency[i].len(),
                "{scan} {}",
                layout.ids[i]
            );
            *hist.entry(a.len()).or_default() += 1;
            total += a.len();
            let mut views: Vec<usize> = a.iter().map(|c| c.point_id).collect();
            views.sort_unstable();
            views.dedup();
            if views.len() < a.len() {
                shared_view_nodes += 1;
            }
            for (x, y) in a.iter().zip(&b) {
                assert_eq!(
                    x.viewpoint, y.viewpoint,
                    "{scan} {}: order differs",
                    layout.ids[i]
                );
                assert_eq!(
                    x.point_id, y.point_id,
                    "{scan} {} -> {}",
                    layout.ids[i], layout.ids[x.viewpoint]
                );
                assert_eq!(
                    x.idx, y.idx,
                    "{scan} {} -> {}",
                    layout.ids[i], layout.ids[x.viewpoint]
                );
                rows[x.point_id / 12] += 1;
                max_angle_err = max_angle_err
                    .max((x.normalized_heading - y.normalized_heading).abs())
                    .max((x.normalized_elevation - y.normalized_elevation).abs())
                    .max((x.rel_heading - y.rel_heading).abs());
                // the normalized heading is the compass heading θ (mod 2π) of the f32 displacement
                let (th, ph) = obvln_graph::heading_elevation_f32(
                    g.position_f32(i),
                    g.position_f32(x.viewpoint),
                );
                let dh = obvln_env::angles::wrap_angle(x.normalized_heading - th).abs();
                max_theta_err = max_theta_err
                    .max(dh)
                    .max((x.normalized_elevation - ph).abs());
            }
        }
    }
    eprintln!("max |sweep − closed form| angle difference: {max_angle_err:e} rad");
    eprintln!("max |normalized angle − θ, φ (f32 poses)|: {max_theta_err:e} rad");
    assert!(max_angle_err < 5e-7, "{max_angle_err}");
    assert!(max_theta_err < 5e-7, "{max_theta_err}");
    assert_eq!(included, 10_567);
    assert_eq!(total, 42_936);
    let expected: BTreeMap<usize, usize> = [
        (0, 8),
        (1, 501),
        (2, 1934),
        (3, 2302),
        (4, 2119),
        (5, 1499),
        (6, 991),
        (7, 552),
        (8, 342),
        (9, 169),
        (10, 72),
        (11, 44),
        (12, 23),
        (13, 11),
    ]
    .into_iter()
    .collect();
    assert_eq!(hist, expected);
    assert_eq!(rows, [1_128, 40_680, 1_128]);
    assert_eq!(shared_view_nodes, 3_210);
}

#[test]
#[ignore = "needs VLN_DATA_DIR: the real Matterport3D + R2R data (cargo test -- --include-ignored)"]
fn relangles_file_for_all_real_scans() {
    let root = obvln_io::require_real_data("relangles_file_for_all_real_scans");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scanvp_candview_relangles.json");
    let stats =
        obvln_env::relangles::write_relangles(&root.join("connectivity"), &out, None).unwrap();
    assert_eq!(
        (stats.scans, stats.keys, stats.candidates),
        (90, 10_567, 42_936)
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let m = v.as_object().unwrap();
    assert_eq!(m.len(), 10_567);
    assert_eq!(
        m.values()
            .filter(|x| x.as_object().unwrap().is_empty())
            .count(),
        8
    );
    // every entry: integer view, offsets within the view's ±40° / ±(elevation) window, dist = hypot
    for x in m.values().flat_map(|x| x.as_object().unwrap().values()) {
        let a = x.as_array().unwrap();
        assert_eq!(a.len(), 4);
        assert!(a[0].as_u64().unwrap() < 36);
        let (d, h, e) = (
            a[1].as_f64().unwrap(),
            a[2].as_f64().unwrap(),
            a[3].as_f64().unwrap(),
        );
        assert!(h.abs() <= 15.0001f64.to_radians(), "{h}");
        assert!((d - h.hypot(e)).abs() < 1e-12);
    }
}
