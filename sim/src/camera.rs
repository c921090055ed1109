//! Cameras: pinhole model with Brown–Conrady distortion, poses, and the
//! wind sway that makes landmark tracking necessary.

use deckwatch_proto::{Distortion, Intrinsics, Pose};

use crate::math::{v3, Mat3, Vec3};
use crate::rng::Rng;

/// Intrinsics, distortion and image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    pub distortion: Distortion,
}

impl CameraModel {
    /// A centred pinhole camera with square pixels and the given vertical
    /// field of view (OpenCV pixel convention: centre at `(W-1)/2, (H-1)/2`).
    pub fn from_vfov(width: u32, height: u32, vfov_deg: f64) -> Self {
        let f = f64::from(height) / 2.0 / (vfov_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            intrinsics: Intrinsics {
                fx: f,
                fy: f,
                cx: (f64::from(width) - 1.0) / 2.0,
                cy: (f64::from(height) - 1.0) / 2.0,
            },
            distortion: Distortion::default(),
        }
    }

    /// Pixel of a point given in the camera frame; `None` at or behind the
    /// camera centre.
    pub fn project_cam(&self, p: Vec3) -> Option<(f64, f64)> {
        if p.z <= 1e-9 {
            return None;
        }
        let (x, y) = self.distortion.distort(p.x / p.z, p.y / p.z);
        let k = &self.intrinsics;
        Some((k.fx * x + k.cx, k.fy * y + k.cy))
    }

    /// True when a pixel lies inside the image.
    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5
            && v >= -0.5
            && u <= f64::from(self.width) - 0.5
            && v <= f64::from(self.height) - 0.5
    }
}

/// Where a camera is and how it is turned at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    pub position: Vec3,
    /// Columns: camera x, y, z axes in world coordinates.
    pub world_from_cam: Mat3,
}

impl CameraPose {
    pub fn from_pose(p: &Pose) -> Self {
        Self {
            position: v3(p.position[0], p.position[1], p.position[2]),
            world_from_cam: Mat3(p.world_from_camera()),
        }
    }

    pub fn to_cam(&self, p: Vec3) -> Vec3 {
        self.world_from_cam.transpose().mul_vec(p - self.position)
    }

    pub fn forward(&self) -> Vec3 {
        self.world_from_cam.col(2)
    }
}

/// Projects a world point: pixel (with distortion) and depth along the
/// optical axis; the pixel is `None` behind the camera.
pub fn project(model: &CameraModel, pose: &CameraPose, p: Vec3) -> (Option<(f64, f64)>, f64) {
    let c = pose.to_cam(p);
    (model.project_cam(c), c.z)
}

/// Wind sway: a camera's yaw, pitch and roll wander as a sum of three
/// sinusoids per axis with seeded frequencies (0.15–1.2 Hz, the band of a
/// pole or tripod in gusts) and phases. `amplitude_deg` bounds the yaw and
/// pitch excursion; roll wanders half as far. Being a closed form in time,
/// the sway is exact at every camera's own frame times.
#[derive(Debug, Clone, PartialEq)]
pub struct Sway {
    /// Per axis (yaw, pitch, roll): (amplitude deg, frequency Hz, phase rad).
    terms: [[(f64, f64, f64); 3]; 3],
}

impl Sway {
    pub fn new(seed: u64, camera: u32, amplitude_deg: f64) -> Self {
        let mut rng = Rng::new("sway", seed, u64::from(camera));
        let terms = std::array::from_fn(|axis| {
            let scale = if axis == 2 { 0.5 } else { 1.0 };
            let w: [f64; 3] = std::array::from_fn(|_| rng.range(0.5, 1.0));
            let sum: f64 = w.iter().sum();
            std::array::from_fn(|i| {
                let f = rng.range(0.15, 1.2);
                let ph = rng.range(0.0, std::f64::consts::TAU);
                (amplitude_deg * scale * w[i] / sum, f, ph)
            })
        });
        Self { terms }
    }

    pub fn none() -> Self {
        Self {
            terms: [[(0.0, 0.0, 0.0); 3]; 3],
        }
    }

    /// (yaw, pitch, roll) offsets in degrees at time `t` seconds.
    pub fn offset(&self, t: f64) -> [f64; 3] {
        self.terms.map(|axis| {
            axis.iter()
                .map(|&(a, f, ph)| a * (std::f64::consts::TAU * f * t + ph).sin())
                .sum()
        })
    }

    /// The pose of a camera mounted at `nominal`, at time `t`.
    pub fn apply(&self, nominal: &Pose, t: f64) -> Pose {
        let [dy, dp, dr] = self.offset(t);
        Pose {
            position: nominal.position,
            yaw_deg: nominal.yaw_deg + dy,
            pitch_deg: nominal.pitch_deg + dp,
            roll_deg: nominal.roll_deg + dr,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projects_optical_axis_to_principal_point() {
        let m = CameraModel::from_vfov(1280, 720, 50.0);
        let pose = CameraPose::from_pose(&Pose {
            position: [0.0, 0.0, 5.0],
            yaw_deg: 0.0,
            pitch_deg: 30.0,
            roll_deg: 0.0,
        });
        let ground = v3(5.0 / 30f64.to_radians().tan(), 0.0, 0.0);
        let (px, depth) = project(&m, &pose, ground);
        let (u, v) = px.unwrap();
        assert!(
            (u - 639.5).abs() < 1e-9 && (v - 359.5).abs() < 1e-9,
            "{u} {v}"
        );
        assert!((depth - 10.0).abs() < 1e-9);
        // A point behind the camera has no pixel.
        assert!(project(&m, &pose, v3(-5.0, 0.0, 0.0)).0.is_none());
        // The image's top edge is 25° above the axis.
        let f = m.intrinsics.fy;
        assert!((f - 360.0 / 25f64.to_radians().tan()).abs() < 1e-9);
    }

    #[test]
    fn sway_is_bounded_and_seeded() {
        let s = Sway::new(7, 4, 0.3);
        let max = (0..3000)
            .map(|i| s.offset(i as f64 / 30.0)[0].abs())
            .fold(0.0, f64::max);
        assert!(max <= 0.3 + 1e-12 && max > 0.1, "{max}");
        assert_eq!(s, Sway::new(7, 4, 0.3));
        assert_ne!(s, Sway::new(7, 5, 0.3));
        assert_eq!(Sway::none().offset(1.0), [0.0; 3]);
    }
}
