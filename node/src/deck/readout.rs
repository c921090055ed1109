//! The camera's turn during a rolling shutter's readout.
//!
//! A rolling shutter exposes a frame's rows one after another, over
//! 8–40 ms on the Pi cameras, while wind turns the camera: the landmarks
//! at the bottom of the frame are seen from a slightly different pose than
//! those at the top, and so is every tire. [`Readout`] carries each pixel
//! to the frame's time (its first row's): with the camera's rotation rate
//! `ω` (camera frame, rad/s) and the row's delay `Δt` after the frame's
//! time, the ray through the pixel seen at its row is `Q(Δt) = exp(ω·Δt)`
//! times the ray at the frame's time (the camera turns about its centre),
//! so the pixel the frame's pose would have seen is `K·Q(Δt)ᵀ·K⁻¹·pixel`.
//! The pose fitted to landmarks carried so is the pose at the frame's time,
//! and a tire's pixel carried so maps through it to where the tire was when
//! its row was exposed.
//!
//! The rate is the rotation between the last two fitted poses over the time
//! between them ([`Readout::rate_between`]); it is that of the middle of
//! their interval, and sway changes it before the next frame's readout:
//! its change since the rate before, twice over, is taken as its error,
//! and the turn that error leaves over a row's delay is added to the
//! covariance of every pixel mapped from that row ([`Readout::turn_sigma_px`]).
//! (Carrying the rate on along that change feeds the fits' own errors back
//! into the next rate, and diverged on the test bridge.) With a global
//! shutter every row is at the frame's time and nothing is carried.

use deckwatch_proto::{CameraConfig, Intrinsics, Sensor};
use nalgebra::{Matrix3, Rotation3, Vector3};

/// A camera's row timing and its current rotation rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readout {
    sensor: Sensor,
    height: u32,
    intrinsics: Intrinsics,
    /// Rotation rate of the camera frame, rad/s (axis × angle per second).
    rate: Vector3<f64>,
    /// How far the rate may be off, rad/s (1σ).
    rate_sigma: f64,
}

impl Readout {
    /// The camera's row timing, not turning.
    pub fn new(camera: &CameraConfig) -> Self {
        Self {
            sensor: camera.sensor,
            height: camera.height,
            intrinsics: camera.intrinsics,
            rate: Vector3::zeros(),
            rate_sigma: 0.0,
        }
    }

    /// The same, turning at `rate` (rad/s, camera frame) known to within
    /// `rate_sigma` (rad/s, 1σ).
    pub fn with_rate(self, rate: Vector3<f64>, rate_sigma: f64) -> Self {
        Self {
            rate,
            rate_sigma: rate_sigma.max(0.0),
            ..self
        }
    }

    /// The error (px, 1σ) of a pixel in (distorted) row `row` carried to the
    /// frame's time, from the rate's: the turn it leaves over the row's
    /// delay, at the focal length.
    pub fn turn_sigma_px(&self, row: f64) -> f64 {
        if self.sensor.is_global() {
            return 0.0;
        }
        let dt = self.sensor.row_offset_ns(row, self.height) as f64 * 1e-9;
        self.rate_sigma * dt * self.intrinsics.fx.max(self.intrinsics.fy)
    }

    /// The rotation rate (rad/s, camera frame) that turns a camera from the
    /// deck→camera rotation `earlier` to `later` in `dt` seconds; zero for
    /// a `dt` that is not positive.
    pub fn rate_between(earlier: &Matrix3<f64>, later: &Matrix3<f64>, dt: f64) -> Vector3<f64> {
        if dt.is_nan() || dt <= 0.0 {
            return Vector3::zeros();
        }
        let turn = Rotation3::from_matrix(&(later * earlier.transpose()));
        turn.scaled_axis() / dt
    }

    /// The rotation from the frame's time to the time of (distorted) row
    /// `row`; `None` when there is none to apply.
    fn turn(&self, row: f64) -> Option<Rotation3<f64>> {
        if self.sensor.is_global() || self.rate == Vector3::zeros() {
            return None;
        }
        let dt = self.sensor.row_offset_ns(row, self.height) as f64 * 1e-9;
        Some(Rotation3::new(self.rate * dt))
    }

    fn rotate(&self, q: &Rotation3<f64>, p: [f64; 2]) -> [f64; 2] {
        let k = &self.intrinsics;
        let ray = Vector3::new((p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy, 1.0);
        let r = q * ray;
        if r.z.abs() < 1e-12 {
            return p;
        }
        [k.fx * r.x / r.z + k.cx, k.fy * r.y / r.z + k.cy]
    }

    /// Undistorted pixel `p`, seen in (distorted) row `row`, as the camera
    /// would have seen it at the frame's time.
    pub fn to_frame_time(&self, p: [f64; 2], row: f64) -> [f64; 2] {
        match self.turn(row) {
            Some(q) => self.rotate(&q.inverse(), p),
            None => p,
        }
    }

    /// The inverse of [`Readout::to_frame_time`]: an undistorted pixel at
    /// the frame's time as row `row` sees it.
    pub fn to_row_time(&self, p: [f64; 2], row: f64) -> [f64; 2] {
        match self.turn(row) {
            Some(q) => self.rotate(&q, p),
            None => p,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckwatch_proto::{Distortion, Landmark};

    fn camera(sensor: Sensor) -> CameraConfig {
        let lm = |i: usize, u: f64, v: f64| Landmark {
            id: format!("L{i}"),
            world: [u / 100.0, v / 100.0, 0.0],
            pixel: [u, v],
        };
        CameraConfig::new(
            "b",
            "c",
            1280,
            720,
            30.0,
            Intrinsics {
                fx: 772.0,
                fy: 772.0,
                cx: 639.5,
                cy: 359.5,
            },
            Distortion::default(),
            None,
            vec![
                lm(0, 10.0, 10.0),
                lm(1, 1200.0, 20.0),
                lm(2, 1100.0, 700.0),
                lm(3, 30.0, 650.0),
            ],
        )
        .with_sensor(sensor)
    }

    #[test]
    fn a_pixel_is_carried_by_the_turn_since_the_frames_time_and_back() {
        // 1°/s of yaw (about the camera's y axis): in 20 ms, 0.35 mrad, 0.27 px.
        let rate = Vector3::new(0.0, 1f64.to_radians(), 0.0);
        let r = Readout::new(&camera(Sensor::rolling(20.0))).with_rate(rate, 0.0);
        let row = 719.0;
        let at_frame = r.to_frame_time([639.5, row], row);
        let dt = 719.0 * 20e-3 / 720.0;
        let expect = 772.0 * (1f64.to_radians() * dt).tan();
        assert!(
            ((639.5 - at_frame[0]) - expect).abs() < 1e-6,
            "{at_frame:?} {expect}"
        );
        assert!((at_frame[1] - row).abs() < 1e-3, "{at_frame:?}");
        let back = r.to_row_time(at_frame, row);
        assert!((back[0] - 639.5).abs() < 1e-9 && (back[1] - row).abs() < 1e-9);
        // The first row is at the frame's time.
        assert_eq!(r.to_frame_time([100.0, 0.0], 0.0), [100.0, 0.0]);
    }

    #[test]
    fn nothing_moves_under_a_global_shutter_or_without_a_turn() {
        let rate = Vector3::new(0.01, 0.02, 0.0);
        let g = Readout::new(&camera(Sensor::GLOBAL)).with_rate(rate, 0.1);
        assert_eq!(g.turn_sigma_px(700.0), 0.0);
        assert_eq!(g.to_frame_time([10.0, 700.0], 700.0), [10.0, 700.0]);
        let still = Readout::new(&camera(Sensor::rolling(20.0)));
        assert_eq!(still.to_frame_time([10.0, 700.0], 700.0), [10.0, 700.0]);
    }

    #[test]
    fn the_rate_is_the_turn_between_two_poses_over_their_interval() {
        let r0 = Rotation3::from_euler_angles(0.3, -0.2, 0.1);
        let w = Vector3::new(0.01, -0.02, 0.005);
        let dt = 1.0 / 30.0;
        let r1 = Rotation3::new(w * dt) * r0;
        let got = Readout::rate_between(r0.matrix(), r1.matrix(), dt);
        assert!((got - w).norm() < 1e-9, "{got}");
        assert_eq!(
            Readout::rate_between(r0.matrix(), r1.matrix(), 0.0),
            Vector3::zeros()
        );
    }
}
