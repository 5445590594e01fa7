//! Times the CPU parts of the visual pipeline on the real entries of `block_edge_list.json`
//! (computed by `obvln-uno`'s step 00 from `$VLN_DATA_DIR`): step 01 (target view and pixel),
//! step 02 (target mask and its warps to the 5 or 8 neighbours), step 06 (the inpainted frame
//! warped to each neighbour and pasted; on a flat grey frame, since no renders exist here, and on
//! the first `--step06 N` entries, default 2,000, extrapolated), and the step-04 selection (one GMM
//! per category over 10 scores per entry, synthetic scores).
//!
//! `VLN_DATA_DIR=../shared/data cargo run -p obvln-uno-visual --example time_real_entries`

use std::collections::HashMap;
use std::time::Instant;

use obvln_env::ScanLayout;
use obvln_uno_visual::image::Rgb;
use obvln_uno_visual::mask::{NeighbourRule, neighbours, target_mask};
use obvln_uno_visual::project::{project_to_neighbour, view_homography, warp_gray};
use obvln_uno_visual::target::target_view;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let step06_entries: usize = std::env::args()
        .skip_while(|a| a != "--step06")
        .nth(1)
        .map(|v| v.parse())
        .transpose()?
        .unwrap_or(2_000);
    let data = obvln_io::real_data_dir().ok_or("set VLN_DATA_DIR to the real data root")?;
    let t = Instant::now();
    let input = obvln_uno::UnoInput::load(&data)?;
    let lists = obvln_uno::block_edge_list(&input);
    println!(
        "step 00 (block_edge_list): {:.2} s",
        t.elapsed().as_secs_f64()
    );

    let t = Instant::now();
    let mut layouts: HashMap<&str, ScanLayout> = HashMap::new();
    let mut targets = Vec::new();
    for (path, edges) in input.paths.iter().zip(&lists) {
        let layout = layouts
            .entry(path.scan.as_str())
            .or_insert_with(|| ScanLayout::from_graph(&path.graph));
        for &(a, b) in edges {
            targets.push(target_view(layout, a, b).ok_or("a path edge is not navigable")?);
        }
    }
    let s01 = t.elapsed().as_secs_f64();
    println!("step 01: {} entries in {s01:.2} s", targets.len());

    let t = Instant::now();
    let mut warps = 0usize;
    let mut masks = Vec::with_capacity(64);
    for (i, tv) in targets.iter().enumerate() {
        let mask = target_mask(tv.point_id, tv.pos);
        for n in neighbours(tv.point_id, NeighbourRule::Step02) {
            let warped = warp_gray(&mask, &view_homography(tv.point_id, n));
            warps += 1;
            if i < 8 {
                masks.push(warped.count_nonzero());
            }
        }
    }
    let s02 = t.elapsed().as_secs_f64();
    println!(
        "step 02: {} target masks + {warps} neighbour warps in {s02:.1} s ({:.2} ms per entry)",
        targets.len(),
        1e3 * s02 / targets.len() as f64
    );

    let t = Instant::now();
    let frame = Rgb {
        width: 640,
        height: 480,
        data: vec![128; 640 * 480 * 3],
    };
    let n06 = step06_entries.min(targets.len());
    for tv in &targets[..n06] {
        let mask = target_mask(tv.point_id, tv.pos);
        for n in neighbours(tv.point_id, NeighbourRule::Step02) {
            let _ = project_to_neighbour(&frame, &mask, &frame, &view_homography(tv.point_id, n));
        }
    }
    let s06 = t.elapsed().as_secs_f64();
    let per = s06 / n06.max(1) as f64;
    println!(
        "step 06: {n06} entries in {s06:.1} s ({:.1} ms per entry; all {}: {:.0} s extrapolated)",
        1e3 * per,
        targets.len(),
        per * targets.len() as f64
    );

    let t = Instant::now();
    let mut kept = 0;
    for category in 0..10u64 {
        // bimodal synthetic scores, deterministic
        let scores: Vec<f64> = (0..targets.len() as u64)
            .map(|i| {
                let h = (i.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ category)
                    .wrapping_mul(0xBF58_476D_1CE4_E5B9);
                let u = (h >> 11) as f64 / (1u64 << 53) as f64;
                if h % 3 == 0 {
                    18.0 + 4.0 * u
                } else {
                    25.0 + 5.0 * u
                }
            })
            .collect();
        kept += obvln_uno_visual::gmm::qualified(&scores).len();
    }
    println!(
        "step 04 selection: 10 GMM fits over {} scores each in {:.2} s ({kept} kept)",
        targets.len(),
        t.elapsed().as_secs_f64()
    );
    println!("first masks' warped sizes: {masks:?}");
    Ok(())
}
