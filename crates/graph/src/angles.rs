//! MatterSim heading / elevation conventions (`Simulator::populateNavigable` of
//! <https://github.com/peteanderson80/Matterport3DSimulator/blob/589d091/src/lib/MatterSim.cpp>).

use std::f64::consts::PI;

/// Absolute heading and elevation of the displacement `to - from`, MatterSim convention: heading 0
/// faces +y and grows towards +x, `heading = atan2(dx, dy) mod 2π` (Python `%` semantics, in
/// `[0, 2π)`), `elevation = atan2(dz, hypot(dx, dy))`.
pub fn heading_elevation(from: [f64; 3], to: [f64; 3]) -> (f64, f64) {
    let (dx, dy, dz) = (to[0] - from[0], to[1] - from[1], to[2] - from[2]);
    (py_mod(dx.atan2(dy), 2.0 * PI), dz.atan2(dx.hypot(dy)))
}

/// [`heading_elevation`] on float32 positions (as MatterSim stores them): the displacement is taken
/// in f32, the angles in f64.
pub fn heading_elevation_f32(from: [f32; 3], to: [f32; 3]) -> (f64, f64) {
    let d = [
        (to[0] - from[0]) as f64,
        (to[1] - from[1]) as f64,
        (to[2] - from[2]) as f64,
    ];
    heading_elevation([0.0; 3], d)
}

/// Python's float `x % m` for `m > 0`: result in `[0, m)`, `-0.0 % m == 0.0`.
pub fn py_mod(x: f64, m: f64) -> f64 {
    let r = x % m;
    if r == 0.0 {
        0.0
    } else if r < 0.0 {
        r + m
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn cardinal_directions() {
        let o = [1.0, 2.0, 3.0];
        let (h, e) = heading_elevation(o, [1.0, 5.0, 3.0]); // +y
        assert!(close(h, 0.0) && close(e, 0.0));
        let (h, _) = heading_elevation(o, [4.0, 2.0, 3.0]); // +x: turn right 90°
        assert!(close(h, PI / 2.0));
        let (h, _) = heading_elevation(o, [1.0, -1.0, 3.0]); // -y
        assert!(close(h, PI));
        let (h, _) = heading_elevation(o, [-2.0, 2.0, 3.0]); // -x: 270°
        assert!(close(h, 1.5 * PI));
        let (h, e) = heading_elevation(o, [2.0, 3.0, 3.0 + 2f64.sqrt()]); // 45° right, 45° up
        assert!(close(h, PI / 4.0) && close(e, PI / 4.0));
        let (_, e) = heading_elevation(o, [1.0, 3.0, 2.0]);
        assert!(close(e, -PI / 4.0));
        let (h, e) = heading_elevation_f32([0.0; 3], [0.0, 0.0, -1.0]); // straight down
        assert!(close(h, 0.0) && close(e, -PI / 2.0));
    }

    #[test]
    fn python_modulo() {
        assert_eq!(py_mod(-0.0, 2.0 * PI).to_bits(), 0.0f64.to_bits());
        assert!(close(py_mod(-PI / 2.0, 2.0 * PI), 1.5 * PI));
        assert!(close(py_mod(7.0, 2.0 * PI), 7.0 - 2.0 * PI));
    }
}
