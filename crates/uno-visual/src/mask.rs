//! Step 02: the target mask (a right trapezoid from the bottom centre of the target view up to
//! the target pixel) and the neighbouring views a mask is projected to
//! (<https://github.com/honghd16/ObstructedVLN/blob/93a593c/R2R-UNO/step02_generate_mask.py>,
//! `create_parallelogram_mask`, `get_mask`, `get_surrounding_indices`; step 06's copy of the
//! neighbour rule in `step06_project_views.py`).

use crate::image::Gray;
use crate::{HEIGHT, WIDTH};

/// Mask width at the top and at the bottom (`width=200`).
pub const MASK_WIDTH: i64 = 200;

/// The four vertices `[TL, TR, BR, BL]` of the target mask of view `point_id` with target pixel
/// `pos = (u, v)`: row bias −100 / 0 / +100 by elevation row, `v + bias < 0` → bias 0, a top at
/// or below the last row → row 479, the bottom edge centred (x 220..420), and the side towards the
/// target made vertical (`if TL.x < 220 … elif TR.x > 420`).
pub fn trapezoid(point_id: usize, pos: [i64; 2]) -> [[i64; 2]; 4] {
    let (w, h) = (WIDTH as i64, HEIGHT as i64);
    let mut bias = match point_id / 12 {
        0 => -100,
        1 => 0,
        _ => 100,
    };
    let [u, v] = pos;
    if v + bias < 0 {
        bias = 0;
    }
    let top = if v + bias < h { v + bias } else { h - 1 };
    let half = MASK_WIDTH / 2;
    let tl = [u - half, top];
    let tr = [u + half, top];
    let bottom = [w / 2, h - 1];
    let mut bl = [bottom[0] - half, bottom[1]];
    let mut br = [bottom[0] + half, bottom[1]];
    if tl[0] < bl[0] {
        bl[0] = tl[0];
    } else if tr[0] > br[0] {
        br[0] = tr[0];
    }
    [tl, tr, br, bl]
}

/// The 480 × 640 target mask (0 / 255), `cv2.fillPoly` of [`trapezoid`].
pub fn target_mask(point_id: usize, pos: [i64; 2]) -> Gray {
    let mut mask = Gray::new(WIDTH, HEIGHT);
    crate::fill::fill_poly(&mut mask, &trapezoid(point_id, pos), 255);
    mask
}

/// Which copy of `get_surrounding_indices`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NeighbourRule {
    /// step 02 (and the fixed pipeline): top-left of column 0 is `p + 23`.
    Step02,
    /// step 06 as released: top-left of column 0 is `p + 24` (view 36 for p = 12: the released
    /// step 06 crashes there; view 24 for p = 0, whose mask step 02 never wrote).
    Step06,
}

/// The neighbouring views of view `p` in the reference order: left, right, top (+30°), bottom,
/// bottom-left, bottom-right, top-left, top-right (the diagonals where the row exists): 8 for the
/// middle row, 5 for the others.
pub fn neighbours(p: usize, rule: NeighbourRule) -> Vec<usize> {
    let (row, col) = (p / 12, p % 12);
    let mut out = Vec::with_capacity(8);
    out.push(if col > 0 { p - 1 } else { p + 11 });
    out.push(if col < 11 { p + 1 } else { p - 11 });
    if row < 2 {
        out.push(p + 12);
    }
    if row > 0 {
        out.push(p - 12);
        out.push(if col > 0 { p - 13 } else { p - 1 });
        out.push(if col < 11 { p - 11 } else { p - 23 });
    }
    if row < 2 {
        out.push(match (col, rule) {
            (0, NeighbourRule::Step02) => p + 23,
            (0, NeighbourRule::Step06) => p + 24,
            _ => p + 11,
        });
        out.push(if col < 11 { p + 13 } else { p + 1 });
    }
    out
}
