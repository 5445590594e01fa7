//! `cv2.fillPoly` for one polygon with `lineType = LINE_8`, `shift = 0` on a one-channel `u8`
//! image, ported from OpenCV's `modules/imgproc/src/drawing.cpp` (`fillPoly` →
//! `CollectPolyEdges` + `FillEdgeCollection`, the 8-connected `Line` of every edge through
//! `LineIterator` and `clipLine`; <https://github.com/opencv/opencv/blob/4.6.0/modules/imgproc/src/drawing.cpp>).
//! Edges are 16.16 fixed point from the vertex, stepped by a truncated slope; each scanline fills
//! from the ceiling of the left edge's x to the floor of the right one's; the outline is drawn
//! with Bresenham lines clipped to the image (so where an edge leaves the image the clipped line
//! and the fill can miss a pixel between them: OpenCV 4.3–4.6 do, 5.x does not).
//! The 79 cases of `tests/fixtures/masks.json` (OpenCV 4.6.0) match pixel for pixel.

use crate::image::Gray;

const XY_SHIFT: u32 = 16;
const XY_ONE: i64 = 1 << XY_SHIFT;

#[derive(Debug, Clone, Copy)]
struct PolyEdge {
    y0: i64,
    y1: i64,
    x: i64,
    dx: i64,
}

/// Fills polygon `points` (any vertex count ≥ 1, any coordinates) with `value`, as
/// `cv2.fillPoly(img, [np.array(points)], value)` does.
pub fn fill_poly(img: &mut Gray, points: &[[i64; 2]], value: u8) {
    if points.is_empty() {
        return;
    }
    let mut edges = Vec::with_capacity(points.len());
    let mut pt0 = points[points.len() - 1];
    pt0[0] <<= XY_SHIFT;
    for &p in points {
        let pt1 = [p[0] << XY_SHIFT, p[1]];
        let t0 = [(pt0[0] + (XY_ONE >> 1)) >> XY_SHIFT, pt0[1]];
        let t1 = [(pt1[0] + (XY_ONE >> 1)) >> XY_SHIFT, pt1[1]];
        line8(img, t0, t1, value);
        if pt0[1] != pt1[1] {
            let (y0, y1, x) = if pt0[1] < pt1[1] {
                (pt0[1], pt1[1], pt0[0])
            } else {
                (pt1[1], pt0[1], pt1[0])
            };
            // C++ integer division truncates toward zero, as Rust's does
            let dx = (pt1[0] - pt0[0]) / (pt1[1] - pt0[1]);
            edges.push(PolyEdge { y0, y1, x, dx });
        }
        pt0 = pt1;
    }
    fill_edges(img, edges, value);
}

/// `FillEdgeCollection` (non-antialiased).
fn fill_edges(img: &mut Gray, mut edges: Vec<PolyEdge>, value: u8) {
    let (width, height) = (img.width as i64, img.height as i64);
    if edges.len() < 2 {
        return;
    }
    let (mut y_min, mut y_max) = (i64::MAX, i64::MIN);
    let (mut x_min, mut x_max) = (i64::MAX, i64::MIN);
    for e in &edges {
        let x1 = e.x + (e.y1 - e.y0) * e.dx;
        y_min = y_min.min(e.y0);
        y_max = y_max.max(e.y1);
        x_min = x_min.min(e.x).min(x1);
        x_max = x_max.max(e.x).max(x1);
    }
    if y_max < 0 || y_min >= height || x_max < 0 || x_min >= width << XY_SHIFT {
        return;
    }
    // CmpEdges: by y0, then x, then dx
    edges.sort_by_key(|e| (e.y0, e.x, e.dx));
    let y_max = y_max.min(height);
    let mut next = 0usize;
    let mut active: Vec<PolyEdge> = Vec::new();
    let mut y = edges[0].y0;
    while y < y_max {
        // exclude edges whose lower end is this row
        active.retain(|e| e.y1 != y);
        // insert the edges that start here before the first active edge that is not left of
        // them, the walk going on after the last insertion (the reference's one pass)
        let mut from = 0;
        while next < edges.len() && edges[next].y0 == y {
            let e = edges[next];
            let at = from
                + active[from..]
                    .iter()
                    .position(|a| a.x >= e.x)
                    .unwrap_or(active.len() - from);
            active.insert(at, e);
            from = at + 1;
            next += 1;
        }
        let clip = y < 0;
        for pair in active.chunks_exact_mut(2) {
            let (a, b) = (pair[0], pair[1]);
            if !clip {
                let (x1, x2) = if a.x > b.x {
                    ((b.x + XY_ONE - 1) >> XY_SHIFT, a.x >> XY_SHIFT)
                } else {
                    ((a.x + XY_ONE - 1) >> XY_SHIFT, b.x >> XY_SHIFT)
                };
                if x1 < width && x2 >= 0 {
                    let (x1, x2) = (x1.max(0), x2.min(width - 1));
                    img.hline(y as usize, x1 as usize, x2 as usize, value);
                }
            }
            pair[0].x += pair[0].dx;
            pair[1].x += pair[1].dx;
        }
        // the reference's bubble sort (strict >): a stable sort by x
        active.sort_by_key(|e| e.x);
        if active.is_empty() && next >= edges.len() {
            break;
        }
        y += 1;
    }
}

/// `clipLine(Size, pt1, pt2)`: clips the segment to `[0, w) × [0, h)`; false when nothing is left.
fn clip_line(w: i64, h: i64, p1: &mut [i64; 2], p2: &mut [i64; 2]) -> bool {
    let (right, bottom) = (w - 1, h - 1);
    if w <= 0 || h <= 0 {
        return false;
    }
    let code = |p: &[i64; 2]| -> i32 {
        (p[0] < 0) as i32
            + (p[0] > right) as i32 * 2
            + (p[1] < 0) as i32 * 4
            + (p[1] > bottom) as i32 * 8
    };
    let (mut c1, mut c2) = (code(p1), code(p2));
    if (c1 & c2) == 0 && (c1 | c2) != 0 {
        if c1 & 12 != 0 {
            let a = if c1 < 8 { 0 } else { bottom };
            p1[0] += ((a - p1[1]) as f64 * (p2[0] - p1[0]) as f64 / (p2[1] - p1[1]) as f64) as i64;
            p1[1] = a;
            c1 = (p1[0] < 0) as i32 + (p1[0] > right) as i32 * 2;
        }
        if c2 & 12 != 0 {
            let a = if c2 < 8 { 0 } else { bottom };
            p2[0] += ((a - p2[1]) as f64 * (p2[0] - p1[0]) as f64 / (p2[1] - p1[1]) as f64) as i64;
            p2[1] = a;
            c2 = (p2[0] < 0) as i32 + (p2[0] > right) as i32 * 2;
        }
        if (c1 & c2) == 0 && (c1 | c2) != 0 {
            if c1 != 0 {
                let a = if c1 == 1 { 0 } else { right };
                p1[1] +=
                    ((a - p1[0]) as f64 * (p2[1] - p1[1]) as f64 / (p2[0] - p1[0]) as f64) as i64;
                p1[0] = a;
                c1 = 0;
            }
            if c2 != 0 {
                let a = if c2 == 1 { 0 } else { right };
                p2[1] +=
                    ((a - p2[0]) as f64 * (p2[1] - p1[1]) as f64 / (p2[0] - p1[0]) as f64) as i64;
                p2[0] = a;
                c2 = 0;
            }
        }
    }
    (c1 | c2) == 0
}

/// `Line(img, pt1, pt2, color, 8)`: `LineIterator(img, pt1, pt2, 8, leftToRight = true)`.
fn line8(img: &mut Gray, p1: [i64; 2], p2: [i64; 2], value: u8) {
    let (w, h) = (img.width as i64, img.height as i64);
    let (mut p1, mut p2) = (p1, p2);
    let outside = |p: &[i64; 2]| p[0] < 0 || p[0] >= w || p[1] < 0 || p[1] >= h;
    if (outside(&p1) || outside(&p2)) && !clip_line(w, h, &mut p1, &mut p2) {
        return;
    }
    let (mut dx, mut dy) = (p2[0] - p1[0], p2[1] - p1[1]);
    if dx < 0 {
        dx = -dx;
        dy = -dy;
        std::mem::swap(&mut p1, &mut p2);
    }
    // left to right after the swap: x always steps +1
    let (step_x, mut step_y) = (1i64, 1i64);
    if dy < 0 {
        dy = -dy;
        step_y = -1;
    }
    let vertical = dy > dx;
    if vertical {
        std::mem::swap(&mut dx, &mut dy);
    }
    let mut err = dx - (dy + dy);
    let plus_delta = dx + dx;
    let minus_delta = -(dy + dy);
    let count = dx + 1;
    let mut p = p1;
    for i in 0..count {
        if i > 0 {
            let secondary = err < 0;
            err += minus_delta + if secondary { plus_delta } else { 0 };
            if vertical {
                p[1] += step_y;
                if secondary {
                    p[0] += step_x;
                }
            } else {
                p[0] += step_x;
                if secondary {
                    p[1] += step_y;
                }
            }
        }
        img.set(p[0] as usize, p[1] as usize, value);
    }
}
