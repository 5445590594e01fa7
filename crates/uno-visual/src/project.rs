//! Steps 02 (neighbour masks) and 06 (projection of the inpainted view to its neighbours)
//! without feature matching: the 36 views of a panorama share one camera centre, so the map
//! from view p's pixels to view n's is the rotation homography `H = K · R_n · R_pᵀ · K⁻¹`.
//! The reference estimates it with SIFT + ratio test + RANSAC on the original views
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/R2R-UNO/step06_project_views.py>,
//! `find_transform`, `apply_transform`, `combine_images_with_mask`); the warp, the threshold
//! (> 1), the 5 × 5 erosion and the paste follow it.

use crate::image::{Gray, Rgb};
use crate::{HEIGHT, WIDTH};

/// A 3 × 3 homography, row-major, mapping homogeneous pixel coordinates.
pub type Homography = [[f64; 3]; 3];

/// Heading (clockwise from +y) and elevation of view `ix` (MatterSim's discretisation).
pub fn view_angles(ix: usize) -> (f64, f64) {
    (
        (ix % 12) as f64 * 30f64.to_radians(),
        ((ix / 12) as f64 - 1.0) * 30f64.to_radians(),
    )
}

/// World-to-camera rotation of a view (rows: right, down, forward; world z up, heading 0 = +y).
pub fn rotation(heading: f64, elevation: f64) -> [[f64; 3]; 3] {
    let (sh, ch) = heading.sin_cos();
    let (se, ce) = elevation.sin_cos();
    [
        [ch, -sh, 0.0],
        [sh * se, ch * se, -ce],
        [sh * ce, ch * ce, se],
    ]
}

/// The pinhole camera of the views: vfov 60°, principal point at the image centre (pixel centres
/// at integer coordinates, as OpenCV's warp uses them).
pub fn intrinsics() -> [[f64; 3]; 3] {
    let f = (HEIGHT as f64 / 2.0) / 30f64.to_radians().tan();
    [
        [f, 0.0, (WIDTH as f64 - 1.0) / 2.0],
        [0.0, f, (HEIGHT as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut t = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            t[i][j] = a[j][i];
        }
    }
    t
}

/// Inverse of a 3 × 3 matrix (adjugate / determinant); `None` when singular.
pub fn invert(m: &Homography) -> Option<Homography> {
    let c = |r: usize, s: usize| {
        let (r1, r2) = ((r + 1) % 3, (r + 2) % 3);
        let (s1, s2) = ((s + 1) % 3, (s + 2) % 3);
        m[r1][s1] * m[r2][s2] - m[r1][s2] * m[r2][s1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    if det.abs() < 1e-300 {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = c(j, i) / det;
        }
    }
    Some(inv)
}

/// The homography from view `from`'s pixels to view `to`'s (both views of one panorama).
pub fn view_homography(from: usize, to: usize) -> Homography {
    let k = intrinsics();
    let k_inv = invert(&k).expect("K is invertible");
    let (hf, ef) = view_angles(from);
    let (ht, et) = view_angles(to);
    let r = mul(&rotation(ht, et), &transpose(&rotation(hf, ef)));
    mul(&mul(&k, &r), &k_inv)
}

/// `H · (x, y, 1)` dehomogenised; `None` behind the camera (w ≤ 0).
pub fn apply(h: &Homography, x: f64, y: f64) -> Option<(f64, f64)> {
    let w = h[2][0] * x + h[2][1] * y + h[2][2];
    if w <= 1e-12 {
        return None;
    }
    Some((
        (h[0][0] * x + h[0][1] * y + h[0][2]) / w,
        (h[1][0] * x + h[1][1] * y + h[1][2]) / w,
    ))
}

/// Bilinear sample of channel data (`channels` per pixel) at `(x, y)`, zero outside the image
/// (`BORDER_CONSTANT` 0: edge pixels blend with black, as `cv2.warpPerspective`).
fn sample(data: &[u8], w: usize, h: usize, channels: usize, x: f64, y: f64, out: &mut [u8]) {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let px = |xi: i64, yi: i64, c: usize| -> f64 {
        if xi < 0 || yi < 0 || xi >= w as i64 || yi >= h as i64 {
            0.0
        } else {
            data[(yi as usize * w + xi as usize) * channels + c] as f64
        }
    };
    for (c, o) in out.iter_mut().enumerate().take(channels) {
        let v = px(x0, y0, c) * (1.0 - fx) * (1.0 - fy)
            + px(x0 + 1, y0, c) * fx * (1.0 - fy)
            + px(x0, y0 + 1, c) * (1.0 - fx) * fy
            + px(x0 + 1, y0 + 1, c) * fx * fy;
        *o = v.round().clamp(0.0, 255.0) as u8;
    }
}

/// The destination pixels that can receive a non-zero value from the source box
/// `[x0, x1] × [y0, y1]` (inclusive): the mapped corners' bounding box, widened by a pixel for the
/// bilinear footprint; the whole image when a corner maps behind the camera.
fn dst_window(
    hom: &Homography,
    (x0, x1, y0, y1): (usize, usize, usize, usize),
    w: usize,
    h: usize,
) -> (usize, usize, usize, usize) {
    let corners = [
        (x0 as f64 - 1.0, y0 as f64 - 1.0),
        (x1 as f64 + 1.0, y0 as f64 - 1.0),
        (x0 as f64 - 1.0, y1 as f64 + 1.0),
        (x1 as f64 + 1.0, y1 as f64 + 1.0),
    ];
    let (mut lx, mut hx, mut ly, mut hy) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in corners {
        let Some((u, v)) = apply(hom, x, y) else {
            return (0, w - 1, 0, h - 1);
        };
        (lx, hx, ly, hy) = (lx.min(u), hx.max(u), ly.min(v), hy.max(v));
    }
    let clip = |v: f64, n: usize| v.clamp(0.0, (n - 1) as f64) as usize;
    (
        clip(lx.floor() - 1.0, w),
        clip(hx.ceil() + 1.0, w),
        clip(ly.floor() - 1.0, h),
        clip(hy.ceil() + 1.0, h),
    )
}

fn warp_channels(
    data: &[u8],
    w: usize,
    h: usize,
    channels: usize,
    hom: &Homography,
    window: (usize, usize, usize, usize),
) -> Vec<u8> {
    let mut out = vec![0u8; w * h * channels];
    let Some(inv) = invert(hom) else {
        return out;
    };
    let (wx0, wx1, wy0, wy1) = window;
    let mut px = [0u8; 3];
    for y in wy0..=wy1 {
        for x in wx0..=wx1 {
            let Some((sx, sy)) = apply(&inv, x as f64, y as f64) else {
                continue;
            };
            if sx <= -1.0 || sy <= -1.0 || sx >= w as f64 || sy >= h as f64 {
                continue;
            }
            sample(data, w, h, channels, sx, sy, &mut px);
            let o = (y * w + x) * channels;
            out[o..o + channels].copy_from_slice(&px[..channels]);
        }
    }
    out
}

/// `cv2.warpPerspective(mask, H, (640, 480))`: dst(x, y) = src(H⁻¹ (x, y)), bilinear, border 0.
/// Only the destination window that the mask's non-zero box can reach is computed (the rest is 0
/// either way), which makes a mask warp several times cheaper than a full-frame one.
pub fn warp_gray(src: &Gray, hom: &Homography) -> Gray {
    let (w, h) = (src.width, src.height);
    let spans = src.spans();
    let data = match (spans.first(), spans.last()) {
        (Some(first), Some(last)) => {
            let x0 = spans.iter().map(|s| s[1]).min().unwrap_or(0);
            let x1 = spans.iter().map(|s| s[2]).max().unwrap_or(0);
            let window = dst_window(hom, (x0, x1, first[0], last[0]), w, h);
            warp_channels(&src.data, w, h, 1, hom, window)
        }
        _ => vec![0; w * h],
    };
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// [`warp_gray`] for an RGB view (the whole frame).
pub fn warp_rgb(src: &Rgb, hom: &Homography) -> Rgb {
    let (w, h) = (src.width, src.height);
    Rgb {
        width: w,
        height: h,
        data: warp_channels(&src.data, w, h, 3, hom, (0, w - 1, 0, h - 1)),
    }
}

/// `threshold(grey, 1, 255, THRESH_BINARY)` then `erode(ones(5, 5), iterations=1)`; pixels
/// outside the image do not erode (OpenCV's default border for erosion).
pub fn paste_region(warped_mask: &Gray) -> Gray {
    let (w, h) = (warped_mask.width, warped_mask.height);
    let binary: Vec<bool> = warped_mask.data.iter().map(|&v| v > 1).collect();
    let mut out = Gray::new(w, h);
    // only pixels inside the box of the set ones can survive the erosion
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    for y in 0..h {
        if let Some(first) = binary[y * w..(y + 1) * w].iter().position(|&b| b) {
            let last = binary[y * w..(y + 1) * w]
                .iter()
                .rposition(|&b| b)
                .unwrap_or(first);
            (x0, x1, y0, y1) = (x0.min(first), x1.max(last), y0.min(y), y1.max(y));
        }
    }
    if y0 == usize::MAX {
        return out;
    }
    // separable erosion, radius 2: rows then columns
    let mut rows = vec![false; w * h];
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (a, b) = (x.saturating_sub(2), (x + 2).min(w - 1));
            rows[y * w + x] = (a..=b).all(|i| binary[y * w + i]);
        }
    }
    for y in y0..=y1 {
        let (a, b) = (y.saturating_sub(2), (y + 2).min(h - 1));
        for x in x0..=x1 {
            if (a..=b).all(|j| rows[j * w + x]) {
                out.set(x, y, 255);
            }
        }
    }
    out
}

/// `combine_images_with_mask`: the warped inpainting inside [`paste_region`] of the warped mask,
/// the original neighbour view elsewhere.
pub fn composite(warped_inpaint: &Rgb, warped_mask: &Gray, original: &Rgb) -> Rgb {
    let region = paste_region(warped_mask);
    let mut out = original.clone();
    for (i, &m) in region.data.iter().enumerate() {
        if m != 0 {
            out.data[i * 3..i * 3 + 3].copy_from_slice(&warped_inpaint.data[i * 3..i * 3 + 3]);
        }
    }
    out
}

/// Step 06 for one neighbour: `combine_images_with_mask(warp(mask), warp(inpainted), neighbour)`
/// with `H` = `view_homography(target view, neighbour view)`. Equal to [`composite`] of the
/// full-frame warps, but the inpainted frame is only resampled inside the paste region.
pub fn project_to_neighbour(
    inpainted: &Rgb,
    target_mask: &Gray,
    neighbour: &Rgb,
    hom: &Homography,
) -> Rgb {
    let region = paste_region(&warp_gray(target_mask, hom));
    let mut out = neighbour.clone();
    let Some(inv) = invert(hom) else {
        return out;
    };
    let (w, h) = (inpainted.width, inpainted.height);
    for y in 0..region.height {
        for x in 0..region.width {
            if region.get(x, y) == 0 {
                continue;
            }
            let mut px = [0u8; 3];
            if let Some((sx, sy)) = apply(&inv, x as f64, y as f64)
                && sx > -1.0
                && sy > -1.0
                && sx < w as f64
                && sy < h as f64
            {
                sample(&inpainted.data, w, h, 3, sx, sy, &mut px);
            }
            out.put(x, y, px);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_view_centres_and_composes() {
        // the centre of view 13 (heading 30°) seen from view 12 (heading 0) lies 30° to the
        // right: x = cx + f·tan 30° on the centre row
        let h = view_homography(12, 13);
        let k = intrinsics();
        let (x, y) = apply(&invert(&h).unwrap(), k[0][2], k[1][2]).unwrap();
        assert!(
            (x - (k[0][2] + k[0][0] * 30f64.to_radians().tan())).abs() < 1e-9,
            "{x}"
        );
        assert!((y - k[1][2]).abs() < 1e-9, "{y}");
        // 12 → 13 → 14 equals 12 → 14
        let (a, b) = (view_homography(13, 14), view_homography(12, 14));
        let via = mul(&a, &h);
        let p = apply(&via, 100.0, 50.0).unwrap();
        let q = apply(&b, 100.0, 50.0).unwrap();
        assert!((p.0 - q.0).abs() < 1e-9 && (p.1 - q.1).abs() < 1e-9);
        // looking up (view 24 from 12): the centre of view 24 is 30° above, i.e. above the centre
        let (_, y) = apply(&invert(&view_homography(12, 24)).unwrap(), k[0][2], k[1][2]).unwrap();
        assert!(y < k[1][2] - 200.0, "{y}");
    }

    #[test]
    fn windowed_mask_warp_equals_the_full_frame_warp() {
        // right, up (the bottom mask is out of sight there), down, and rows 0 / 2
        let mut seen = 0;
        for (p, to) in [(17, 18), (17, 29), (17, 5), (3, 2), (27, 15)] {
            let mask = crate::mask::target_mask(p, [300, 260]);
            let h = view_homography(p, to);
            let full = warp_channels(
                &mask.data,
                WIDTH,
                HEIGHT,
                1,
                &h,
                (0, WIDTH - 1, 0, HEIGHT - 1),
            );
            let windowed = warp_gray(&mask, &h);
            assert_eq!(windowed.data, full, "{p} -> {to}");
            seen += usize::from(windowed.count_nonzero() > 0);
        }
        assert_eq!(seen, 4);
    }

    #[test]
    fn projecting_one_neighbour_equals_the_full_frame_composite() {
        let scene = crate::render::WaveScene::new(9);
        let inpainted = crate::render::render_view(&scene, 17);
        let neighbour = crate::render::render_view(&crate::render::WaveScene::new(10), 18);
        let mask = crate::mask::target_mask(17, [380, 250]);
        for to in [18, 5, 29, 16] {
            let h = view_homography(17, to);
            let full = composite(&warp_rgb(&inpainted, &h), &warp_gray(&mask, &h), &neighbour);
            assert_eq!(
                project_to_neighbour(&inpainted, &mask, &neighbour, &h),
                full,
                "{to}"
            );
        }
    }

    #[test]
    fn paste_region_erodes_two_pixels_and_not_at_the_border() {
        let mut m = Gray::new(20, 10);
        for y in 0..10 {
            for x in 5..15 {
                m.set(x, y, 200);
            }
        }
        m.set(9, 5, 1); // a hole at the threshold value (not > 1)
        let r = paste_region(&m);
        // columns 5..15 shrink to 7..13; rows touching the border stay
        for y in 0..10 {
            for x in 0..20 {
                let near_hole = (7..=11).contains(&x) && (3..=7).contains(&y);
                let want = (7..13).contains(&x) && !near_hole;
                assert_eq!(r.get(x, y) != 0, want, "({x}, {y})");
            }
        }
    }
}
