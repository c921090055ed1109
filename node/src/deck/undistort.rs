//! Brown–Conrady undistortion of points, as OpenCV's `undistortPoints`:
//! the fixed-point iteration `x ← (x_d − tangential(x)) / radial(x)` in
//! normalised coordinates.

use deckwatch_proto::{Distortion, Intrinsics};

/// OpenCV's `undistortPoints` runs 5 iterations by default; 20 converge to
/// far below a micro-pixel for the distortion of real lenses.
pub const DEFAULT_ITERATIONS: usize = 20;

/// The ideal (pinhole) pixel of a distorted pixel, with the same
/// intrinsics, after `iterations` of OpenCV's iteration.
pub fn undistort_pixel(
    k: &Intrinsics,
    d: &Distortion,
    u: f64,
    v: f64,
    iterations: usize,
) -> (f64, f64) {
    let (x, y) = undistort_normalised(k, d, u, v, iterations);
    (x * k.fx + k.cx, y * k.fy + k.cy)
}

/// Normalised camera coordinates `(X/Z, Y/Z)` of a distorted pixel.
pub fn undistort_normalised(
    k: &Intrinsics,
    d: &Distortion,
    u: f64,
    v: f64,
    iterations: usize,
) -> (f64, f64) {
    let x0 = (u - k.cx) / k.fx;
    let y0 = (v - k.cy) / k.fy;
    if d.is_zero() {
        return (x0, y0);
    }
    let (mut x, mut y) = (x0, y0);
    for _ in 0..iterations {
        let r2 = x * x + y * y;
        let icdist = 1.0 / (1.0 + ((d.k3 * r2 + d.k2) * r2 + d.k1) * r2);
        if icdist < 0.0 {
            // Beyond the lens model's fold: OpenCV gives up and keeps the input.
            return (x0, y0);
        }
        let dx = 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x);
        let dy = d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y;
        x = (x0 - dx) * icdist;
        y = (y0 - dy) * icdist;
    }
    (x, y)
}

/// Jacobian of undistortion at a distorted pixel, ∂(ideal pixel)/∂(pixel),
/// from the inverse of the distortion's Jacobian at the undistorted point.
pub fn undistort_jacobian(k: &Intrinsics, d: &Distortion, u: f64, v: f64) -> [[f64; 2]; 2] {
    if d.is_zero() {
        return [[1.0, 0.0], [0.0, 1.0]];
    }
    let (x, y) = undistort_normalised(k, d, u, v, DEFAULT_ITERATIONS);
    let h = 1e-7;
    let f = |x: f64, y: f64| d.distort(x, y);
    let (ax, ay) = f(x + h, y);
    let (bx, by) = f(x - h, y);
    let (cx, cy) = f(x, y + h);
    let (ex, ey) = f(x, y - h);
    // Distortion Jacobian in normalised coordinates.
    let j = [
        [(ax - bx) / (2.0 * h), (cx - ex) / (2.0 * h)],
        [(ay - by) / (2.0 * h), (cy - ey) / (2.0 * h)],
    ];
    let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
    let inv = [
        [j[1][1] / det, -j[0][1] / det],
        [-j[1][0] / det, j[0][0] / det],
    ];
    // Pixel scaling: ideal = K · inv · K⁻¹.
    let (sx, sy) = (k.fx, k.fy);
    [
        [inv[0][0], inv[0][1] * sx / sy],
        [inv[1][0] * sy / sx, inv[1][1]],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undoes_distortion() {
        let k = Intrinsics {
            fx: 800.0,
            fy: 790.0,
            cx: 640.0,
            cy: 360.0,
        };
        let d = Distortion {
            k1: -0.28,
            k2: 0.09,
            p1: 0.001,
            p2: -0.0005,
            k3: -0.01,
        };
        for &(x, y) in &[(0.1, -0.2), (-0.6, 0.35), (0.0, 0.0)] {
            let (xd, yd) = d.distort(x, y);
            let (u, v) = (xd * k.fx + k.cx, yd * k.fy + k.cy);
            let (ux, uy) = undistort_normalised(&k, &d, u, v, 100);
            assert!(
                (ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10,
                "{ux} {uy}"
            );
        }
        let j = undistort_jacobian(&k, &Distortion::default(), 1.0, 2.0);
        assert_eq!(j, [[1.0, 0.0], [0.0, 1.0]]);
    }
}
