//! Rendering the 36 MatterSim views (640 × 480, vfov 60°) of a 360° scene given as a colour per
//! viewing direction: the synthetic panoramas the pipeline runs on here, and the ground truth of
//! the projection test (two views of one scene are related by [`crate::project::view_homography`]).

use crate::image::Rgb;
use crate::project::{intrinsics, invert, rotation, view_angles};
use crate::{HEIGHT, WIDTH};

/// A 360° scene around one camera centre.
pub trait Scene {
    /// Colour seen along the unit direction `dir` (world: x east, y north, z up).
    fn color(&self, dir: [f64; 3]) -> [u8; 3];
}

/// The world direction of pixel `(x, y)` of view `ix` (unit length).
pub fn pixel_direction(ix: usize, x: f64, y: f64) -> [f64; 3] {
    let k_inv = invert(&intrinsics()).expect("K is invertible");
    let (h, e) = view_angles(ix);
    let r = rotation(h, e);
    let cam = [
        k_inv[0][0] * x + k_inv[0][1] * y + k_inv[0][2],
        k_inv[1][0] * x + k_inv[1][1] * y + k_inv[1][2],
        1.0,
    ];
    // world = Rᵀ · cam
    let mut d = [0.0; 3];
    for (j, dj) in d.iter_mut().enumerate() {
        *dj = (0..3).map(|i| r[i][j] * cam[i]).sum();
    }
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [d[0] / n, d[1] / n, d[2] / n]
}

/// View `ix` of `scene`, one sample per pixel centre.
pub fn render_view(scene: &dyn Scene, ix: usize) -> Rgb {
    let mut img = Rgb::new(WIDTH, HEIGHT);
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            img.put(x, y, scene.color(pixel_direction(ix, x as f64, y as f64)));
        }
    }
    img
}

/// A smooth procedural room: a floor / wall / ceiling gradient with seeded low-frequency waves
/// (deterministic from `seed`; smooth, so bilinear resampling error stays small).
#[derive(Debug, Clone)]
pub struct WaveScene {
    waves: Vec<([f64; 3], f64, [f64; 3])>,
}

impl WaveScene {
    pub fn new(seed: u64) -> Self {
        // SplitMix64: a tiny deterministic generator for the wave parameters
        let mut s = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut next = move || {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let waves = (0..6)
            .map(|_| {
                let dir = [next() * 2.0 - 1.0, next() * 2.0 - 1.0, next() * 2.0 - 1.0];
                let freq = 2.0 + 6.0 * next();
                let amp = [next(), next(), next()].map(|a| 20.0 + 20.0 * a);
                (dir, freq, amp)
            })
            .collect();
        WaveScene { waves }
    }
}

impl Scene for WaveScene {
    fn color(&self, d: [f64; 3]) -> [u8; 3] {
        let base = 110.0 + 60.0 * d[2];
        let mut c = [base, base * 0.9 + 10.0, base * 0.8 + 20.0];
        for (dir, freq, amp) in &self.waves {
            let phase = (d[0] * dir[0] + d[1] * dir[1] + d[2] * dir[2]) * freq;
            for (ch, a) in c.iter_mut().zip(amp) {
                *ch += a * phase.sin();
            }
        }
        c.map(|v| v.round().clamp(0.0, 255.0) as u8)
    }
}
