//! A scenario seen by the camera rig: per-camera timing and sway, the
//! vehicles at any instant, exact ground truth, and the camera configs
//! (with first-frame landmark pixels) that a node is given.

use deckwatch_proto::{CameraConfig, Landmark, Pose, Sensor, TruthRecord};

use crate::bridge::{
    self, camera_mount, camera_name, landmark_bars, CameraMount, BRIDGE_ID, CAMERA_FPS,
};
use crate::camera::{project, CameraModel, CameraPose, Sway};
use crate::math::Vec3;
use crate::mesh::VehicleInstance;
use crate::rng::Rng;
use crate::scenario::{Motion, Scenario};
use crate::vehicle::{contact_points, VehiclePose};

/// GPS (UTC) time of scenario time 0: 2026-06-01T12:00:00Z.
pub const GPS_EPOCH_NS: i64 = 1_780_315_200 * 1_000_000_000;

/// Default sway amplitude (degrees): about 5 px of landmark motion at
/// 1280×720 with a 50° field of view (1 px ≈ 0.065°).
pub const DEFAULT_SWAY_DEG: f64 = 0.35;

/// Default readout of a rolling shutter (ms, first row to last): the Pi
/// Camera Module 2's IMX219 in the 1920×1080 mode libcamera picks for a
/// 1280×720 stream, 1080 rows × 3448 px a line at 182.4 Mpx/s (the
/// kernel driver's `IMX219_PPL_DEFAULT` and `IMX219_PIXEL_RATE`), which
/// the ISP scales to 720 rows. The HQ Camera's IMX477 (2028×1080 mode)
/// reads in 16.38 ms, the Camera Module 3's IMX708 (1536×864) in 7.96 ms.
pub const DEFAULT_READOUT_MS: f64 = 20.42;

/// Landmarks in a generated camera config stand this far inside the image.
pub const CONFIG_MARGIN_PX: f64 = 8.0;
/// …and their bars are at least this wide across in the image.
pub const CONFIG_MIN_BAR_WIDTH_PX: f64 = 1.5;

/// One camera of the rig with everything seeded about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub mount: CameraMount,
    pub model: CameraModel,
    pub nominal: Pose,
    pub sway: Sway,
    /// Exposure time of frame 0 after scenario time 0 (cameras are not
    /// frame-synchronous): in `[0, 1/fps)`.
    pub phase_s: f64,
    /// The camera's own capture clock at scenario time 0.
    pub capture_epoch_ns: i64,
    /// Capture clock rate error against GPS, parts per million.
    pub drift_ppm: f64,
    /// Row timing: global (the default) or a rolling shutter.
    pub sensor: Sensor,
}

impl Rig {
    pub fn new(id: u32, seed: u64, sway_deg: f64, width: u32, height: u32) -> Option<Self> {
        let mount = camera_mount(id)?;
        let model = CameraModel::from_vfov(width, height, bridge::CAMERA_VFOV_DEG);
        let nominal = Pose {
            position: [mount.position.x, mount.position.y, mount.position.z],
            yaw_deg: mount.yaw_deg,
            pitch_deg: mount.pitch_deg,
            roll_deg: 0.0,
        };
        let mut rng = Rng::new("camera-clock", seed, u64::from(id));
        let sway = if sway_deg > 0.0 {
            Sway::new(seed, id, sway_deg)
        } else {
            Sway::none()
        };
        Some(Self {
            mount,
            model,
            nominal,
            sway,
            phase_s: rng.range(0.0, 1.0 / CAMERA_FPS),
            capture_epoch_ns: (rng.range(100.0, 10_000.0) * 1e9) as i64,
            drift_ppm: rng.range(-20.0, 20.0),
            sensor: Sensor::GLOBAL,
        })
    }

    /// The rig with `sensor`'s row timing.
    pub fn with_sensor(mut self, sensor: Sensor) -> Self {
        self.sensor = sensor;
        self
    }

    /// How long after its frame's time the row at `v` (pixels) is exposed,
    /// in seconds: exactly what the node computes from the camera config,
    /// whole nanoseconds.
    pub fn row_offset_s(&self, v: f64) -> f64 {
        self.sensor.row_offset_ns(v, self.model.height) as f64 * 1e-9
    }

    pub fn name(&self) -> String {
        camera_name(self.mount.id)
    }

    /// Scenario time of frame `k`'s exposure (of its first row, under a
    /// rolling shutter).
    pub fn frame_time(&self, k: u64) -> f64 {
        self.phase_s + k as f64 / CAMERA_FPS
    }

    pub fn gps_ns(&self, k: u64) -> i64 {
        GPS_EPOCH_NS + (self.frame_time(k) * 1e9).round() as i64
    }

    pub fn capture_ns(&self, k: u64) -> i64 {
        self.capture_epoch_ns
            + (self.frame_time(k) * 1e9 * (1.0 + self.drift_ppm * 1e-6)).round() as i64
    }

    /// The swayed pose at scenario time `t`.
    pub fn pose_at(&self, t: f64) -> Pose {
        self.sway.apply(&self.nominal, t)
    }

    /// Pixel of a world point when the camera has pose `pose`.
    pub fn pixel(&self, pose: &Pose, p: Vec3) -> (Option<(f64, f64)>, f64) {
        project(&self.model, &CameraPose::from_pose(pose), p)
    }

    /// Landmark corners that are in the image (with a margin of `margin`
    /// pixels) for the given pose, whole bars only.
    pub fn landmarks_in_view(&self, pose: &Pose, margin: f64) -> Vec<Landmark> {
        self.landmarks_where(pose, margin, 0.0)
    }

    /// Whole bars at least `margin` pixels inside the image whose shorter
    /// side spans at least `min_width_px` pixels, as their four corners.
    pub fn landmarks_where(&self, pose: &Pose, margin: f64, min_width_px: f64) -> Vec<Landmark> {
        let mut out = Vec::new();
        let (w, h) = (f64::from(self.model.width), f64::from(self.model.height));
        for bar in landmark_bars() {
            let corners = bar.corners();
            let px: Vec<Option<(f64, f64)>> =
                corners.iter().map(|&c| self.pixel(pose, c).0).collect();
            let inside = px.iter().all(|p| {
                p.is_some_and(|(u, v)| {
                    u >= margin && v >= margin && u <= w - 1.0 - margin && v <= h - 1.0 - margin
                })
            });
            if !inside {
                continue;
            }
            let q: Vec<(f64, f64)> = px.iter().flatten().copied().collect();
            let d =
                |a: (f64, f64), b: (f64, f64)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
            // Corners 0→3 and 1→2 are the bar's short sides.
            if d(q[0], q[3]).min(d(q[1], q[2])) < min_width_px {
                continue;
            }
            for (i, (c, p)) in corners.iter().zip(px).enumerate() {
                if let Some((u, v)) = p {
                    out.push(Landmark {
                        id: format!("{}.{i}", bar.name()),
                        world: [c.x, c.y, c.z],
                        pixel: [u, v],
                    });
                }
            }
        }
        out
    }

    /// Bars at least [`CONFIG_MARGIN_PX`] inside and [`CONFIG_MIN_BAR_WIDTH_PX`]
    /// wide — or, at low resolutions where fewer than six bars are that wide,
    /// the six widest.
    fn config_landmarks(&self, pose: &Pose) -> Vec<Landmark> {
        let all = self.landmarks_where(pose, CONFIG_MARGIN_PX, 0.0);
        let width = |bar: &[Landmark]| {
            let d = |a: &Landmark, b: &Landmark| {
                ((a.pixel[0] - b.pixel[0]).powi(2) + (a.pixel[1] - b.pixel[1]).powi(2)).sqrt()
            };
            d(&bar[0], &bar[3]).min(d(&bar[1], &bar[2]))
        };
        let mut widths: Vec<f64> = all.chunks_exact(4).map(width).collect();
        widths.sort_by(|a, b| b.total_cmp(a));
        let sixth = widths.get(5).copied().unwrap_or(0.0);
        let min = CONFIG_MIN_BAR_WIDTH_PX.min(sixth);
        all.chunks_exact(4)
            .filter(|bar| width(bar) >= min)
            .flatten()
            .cloned()
            .collect()
    }

    /// The camera config a node is given: intrinsics, nominal pose, and the
    /// landmarks with their pixels in the first frame — the bars a field
    /// engineer would mark: at least [`CONFIG_MARGIN_PX`] inside the image
    /// (so that sway keeps them in) and at least [`CONFIG_MIN_BAR_WIDTH_PX`]
    /// wide across (narrower ones, far away, cannot be tracked to a
    /// fraction of a pixel).
    pub fn camera_config(&self) -> CameraConfig {
        let first = self.pose_at(self.frame_time(0));
        CameraConfig::new(
            BRIDGE_ID,
            &self.name(),
            self.model.width,
            self.model.height,
            CAMERA_FPS,
            self.model.intrinsics,
            self.model.distortion,
            Some(self.nominal),
            self.config_landmarks(&first),
        )
        .with_sensor(self.sensor)
    }
}

/// The scenario's vehicles at scenario time `t`, with their indices in the
/// scenario (the ground-truth vehicle number is index + 1).
pub fn vehicles_at(motions: &[Motion], t: f64) -> Vec<(usize, VehiclePose)> {
    motions
        .iter()
        .enumerate()
        .filter_map(|(i, m)| m.pose(t).map(|p| (i, p)))
        .collect()
}

/// Renderer instances for the vehicles present at `t`.
pub fn instances<'a>(
    motions: &'a [Motion],
    present: &[(usize, VehiclePose)],
) -> Vec<VehicleInstance<'a>> {
    present
        .iter()
        .map(|&(i, pose)| VehicleInstance {
            spec: &motions[i].spec,
            pose,
            paint: motions[i].spec.default_paint(),
        })
        .collect()
}

/// Ground truth on the scenario clock: frame `k` at `k / fps`.
pub fn truth(scenario: &Scenario) -> Vec<TruthRecord> {
    let motions = scenario.motions();
    let mut out = Vec::new();
    for k in 0..scenario.frame_count() {
        let t = k as f64 / CAMERA_FPS;
        for (i, pose) in vehicles_at(&motions, t) {
            for c in contact_points(&motions[i].spec, &pose) {
                out.push(TruthRecord {
                    frame: k,
                    time_ns: GPS_EPOCH_NS + (t * 1e9).round() as i64,
                    vehicle: i as u32 + 1,
                    class: motions[i].spec.class,
                    axle: c.axle,
                    side: c.side,
                    x: c.point.x,
                    y: c.point.y,
                });
            }
        }
    }
    out
}
