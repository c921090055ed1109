//! The camera config: one TOML file per camera.
//!
//! ```toml
//! format = "deckwatch-camera"
//! version = "1.0"
//! bridge = "ey-sim"          # [A-Za-z0-9_-]+, used in Zenoh key expressions
//! camera = "cam04"           # [A-Za-z0-9_-]+
//! width = 1280               # pixels
//! height = 720
//! fps = 30.0
//!
//! [intrinsics]               # pixels, OpenCV convention (see crate docs)
//! fx = 772.0
//! fy = 772.0
//! cx = 639.5
//! cy = 359.5
//!
//! [distortion]               # Brown–Conrady, OpenCV's order; all default to 0
//! k1 = 0.0
//! k2 = 0.0
//! p1 = 0.0
//! p2 = 0.0
//! k3 = 0.0
//!
//! [sensor]                   # optional (added in 1.1), see [`Sensor`];
//! shutter = "rolling"        # absent: "global", every row at the frame's time
//! readout_ms = 20.0          # or line_period_us: first row to last, ms
//! first_row = "top"          # "bottom" when the sensor reads the image upwards
//!
//! [pose]                     # optional nominal pose, see [`Pose`]
//! position = [10.0, 6.0, 5.0]
//! yaw_deg = -30.0
//! pitch_deg = 30.0
//! roll_deg = 0.0
//!
//! [[landmark]]               # at least 4, on the deck plane
//! id = "L03N.0"
//! world = [14.625, 4.1625, 0.0]   # FE metres
//! pixel = [812.31, 402.77]        # where it is in the first frame
//! ```
//!
//! Unknown keys are errors. [`CameraConfig::validate`] checks the values and
//! names the field of the first problem.

use std::fs;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{ProtoError, Version};

/// The format name written in every camera config.
pub const FORMAT: &str = "deckwatch-camera";
/// The version this build reads (every minor of its major). A config is
/// written with the lowest version that holds it: 1.0 without a
/// `[sensor]` section, so that readers older than 1.1 still read it.
pub const VERSION: Version = Version::new(1, 1);

/// The version of a config without `[sensor]`.
const VERSION_WITHOUT_SENSOR: Version = Version::new(1, 0);

/// Largest number of landmarks accepted (a sanity bound on the file).
pub const MAX_LANDMARKS: usize = 4096;

/// Pinhole intrinsics in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// Brown–Conrady lens distortion with OpenCV's coefficient order and meaning.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Distortion {
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    #[serde(default)]
    pub p1: f64,
    #[serde(default)]
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

impl Distortion {
    /// True when every coefficient is zero (a pinhole camera).
    pub fn is_zero(&self) -> bool {
        self.as_array().iter().all(|&c| c == 0.0)
    }

    pub fn as_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Distorts a normalised image point `(x, y)` = `(X/Z, Y/Z)` in the camera
    /// frame (OpenCV's model).
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (xd, yd)
    }
}

/// How the sensor exposes its rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shutter {
    /// Every row at the frame's instant.
    #[default]
    Global,
    /// Row after row, one line period apart (CMOS sensors such as the Pi
    /// cameras' IMX219, IMX477 and IMX708).
    Rolling,
}

/// Which image row a rolling shutter exposes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FirstRow {
    /// Row 0 first, then downwards: the sensor's own order.
    #[default]
    Top,
    /// The last row first, then upwards: a sensor read out flipped
    /// vertically (a camera mounted upside down and flipped back).
    Bottom,
}

crate::text_enum!(Shutter, "shutter", { Global => "global", Rolling => "rolling" });
crate::text_enum!(FirstRow, "first row", { Top => "top", Bottom => "bottom" });

/// The sensor's row timing: `[sensor]` of the camera config (added in
/// 1.1). Absent, the shutter is global.
///
/// A frame's time (a recorded stream's GPS time; a live camera's, carried
/// from where its driver stamps it) is the middle of its first row's
/// exposure. With a rolling shutter the row at `v` (pixels, the crate's
/// convention) was exposed `r × line period` later, `r` being `v` counted
/// from the first row ([`Sensor::row_offset_ns`]). Set the line period either way:
/// `line_period_us` (µs between consecutive rows) or `readout_ms` (ms
/// from the first row to one past the last: `height × line period`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    #[serde(default)]
    pub shutter: Shutter,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line_period_us: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub readout_ms: Option<f64>,
    #[serde(default)]
    pub first_row: FirstRow,
}

/// A rolling shutter reads a frame in at most this (ms): slower than any
/// sensor (the Pi cameras take 10–40 ms), and the bound a tire's time is
/// checked against ([`crate::message::MAX_ROW_OFFSET_NS`]).
pub const MAX_READOUT_MS: f64 = 1000.0;

impl Sensor {
    /// A global shutter.
    pub const GLOBAL: Self = Self {
        shutter: Shutter::Global,
        line_period_us: None,
        readout_ms: None,
        first_row: FirstRow::Top,
    };

    /// A rolling shutter that reads its frame, first row at the top, in
    /// `readout_ms` milliseconds.
    pub fn rolling(readout_ms: f64) -> Self {
        Self {
            shutter: Shutter::Rolling,
            readout_ms: Some(readout_ms),
            ..Self::GLOBAL
        }
    }

    /// True for a global shutter (what a config without `[sensor]` means).
    pub fn is_global(&self) -> bool {
        self.shutter == Shutter::Global
    }

    /// Nanoseconds between the exposures of consecutive rows of an image
    /// `height` rows high; 0 with a global shutter.
    pub fn line_period_ns(&self, height: u32) -> f64 {
        match (self.shutter, self.line_period_us, self.readout_ms) {
            (Shutter::Global, _, _) => 0.0,
            (Shutter::Rolling, Some(us), _) => us * 1e3,
            (Shutter::Rolling, None, Some(ms)) => ms * 1e6 / f64::from(height.max(1)),
            (Shutter::Rolling, None, None) => 0.0,
        }
    }

    /// How long after the frame's time the row at `v` (pixels; clamped to
    /// the image) was exposed, ns, rounded to the nanosecond: `r × line
    /// period` with `r = v` (first row at the top) or `height − 1 − v`.
    pub fn row_offset_ns(&self, v: f64, height: u32) -> i64 {
        let period = self.line_period_ns(height);
        if period == 0.0 || !v.is_finite() {
            return 0;
        }
        let last = f64::from(height.max(1) - 1);
        let v = v.clamp(0.0, last);
        let r = match self.first_row {
            FirstRow::Top => v,
            FirstRow::Bottom => last - v,
        };
        (r * period).round() as i64
    }

    /// The time from the first row to one past the last, ns.
    pub fn readout_ns(&self, height: u32) -> f64 {
        self.line_period_ns(height) * f64::from(height)
    }

    /// Checks the timing for an image `height` rows high; the error is the
    /// field (`sensor.…`) and what is wrong with it.
    pub fn check(&self, height: u32) -> Result<(), (&'static str, String)> {
        let (field, value) = match (self.shutter, self.line_period_us, self.readout_ms) {
            (_, Some(_), Some(_)) => {
                return Err((
                    "sensor.readout_ms",
                    "give line_period_us or readout_ms, not both".into(),
                ))
            }
            (Shutter::Global, None, None) => return Ok(()),
            (Shutter::Global, ..) => return Err((
                "sensor.shutter",
                "a global shutter has no line period: set shutter = \"rolling\" or drop the timing"
                    .into(),
            )),
            (Shutter::Rolling, None, None) => {
                return Err((
                    "sensor.readout_ms",
                    "a rolling shutter needs readout_ms or line_period_us".into(),
                ))
            }
            (Shutter::Rolling, Some(us), None) => ("sensor.line_period_us", us),
            (Shutter::Rolling, None, Some(ms)) => ("sensor.readout_ms", ms),
        };
        let readout_ms = self.readout_ns(height) * 1e-6;
        if !(value.is_finite() && value > 0.0 && readout_ms <= MAX_READOUT_MS) {
            return Err((
                field,
                format!(
                    "{value} is not a positive time whose readout of {height} rows ({readout_ms} ms) is at most {MAX_READOUT_MS} ms"
                ),
            ));
        }
        Ok(())
    }
}

/// A camera pose in the world frame.
///
/// The camera looks along `yaw_deg` in the deck plane (0 = east along +X,
/// positive turns towards +Y, north), tilted down by `pitch_deg` (positive
/// looks down), then rolled by `roll_deg` about its optical axis (positive
/// turns the image's x axis towards its y axis, i.e. clockwise as seen on
/// the image). `position` is the camera centre in FE metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub position: [f64; 3],
    pub yaw_deg: f64,
    pub pitch_deg: f64,
    #[serde(default)]
    pub roll_deg: f64,
}

impl Pose {
    /// The rotation whose columns are the camera's x (right), y (down) and z
    /// (forward) axes in world coordinates: `p_world = R · p_cam + position`.
    pub fn world_from_camera(&self) -> [[f64; 3]; 3] {
        let (sy, cy) = self.yaw_deg.to_radians().sin_cos();
        let (sp, cp) = self.pitch_deg.to_radians().sin_cos();
        let (sr, cr) = self.roll_deg.to_radians().sin_cos();
        let f = [cp * cy, cp * sy, -sp];
        let r = [sy, -cy, 0.0];
        // down = forward × right
        let d = [
            f[1] * r[2] - f[2] * r[1],
            f[2] * r[0] - f[0] * r[2],
            f[0] * r[1] - f[1] * r[0],
        ];
        let x: [f64; 3] = std::array::from_fn(|i| r[i] * cr + d[i] * sr);
        let y: [f64; 3] = std::array::from_fn(|i| d[i] * cr - r[i] * sr);
        [[x[0], y[0], f[0]], [x[1], y[1], f[1]], [x[2], y[2], f[2]]]
    }
}

/// A fixed point on the deck plane with known FE coordinates, and where it
/// appears in the first frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Landmark {
    pub id: String,
    /// FE metres.
    pub world: [f64; 3],
    /// Pixel `(u, v)` in the first frame.
    pub pixel: [f64; 2],
}

/// One camera's configuration. See the module docs for the file layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub camera: String,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub intrinsics: Intrinsics,
    #[serde(default, skip_serializing_if = "Distortion::is_zero")]
    pub distortion: Distortion,
    #[serde(default, skip_serializing_if = "Sensor::is_global")]
    pub sensor: Sensor,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Pose>,
    #[serde(rename = "landmark", default)]
    pub landmarks: Vec<Landmark>,
}

impl CameraConfig {
    /// A config with the given content and a global shutter
    /// ([`CameraConfig::with_sensor`] sets another).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        bridge: &str,
        camera: &str,
        width: u32,
        height: u32,
        fps: f64,
        intrinsics: Intrinsics,
        distortion: Distortion,
        pose: Option<Pose>,
        landmarks: Vec<Landmark>,
    ) -> Self {
        Self {
            format: FORMAT.to_string(),
            version: VERSION_WITHOUT_SENSOR.to_string(),
            bridge: bridge.to_string(),
            camera: camera.to_string(),
            width,
            height,
            fps,
            intrinsics,
            distortion,
            sensor: Sensor::GLOBAL,
            pose,
            landmarks,
        }
    }

    /// The config with `sensor`'s row timing, and the version that holds it.
    pub fn with_sensor(mut self, sensor: Sensor) -> Self {
        self.sensor = sensor;
        self.version = if sensor.is_global() {
            VERSION_WITHOUT_SENSOR
        } else {
            VERSION
        }
        .to_string();
        self
    }

    /// Reads and validates a camera config file.
    pub fn load(path: &Path) -> Result<Self, ProtoError> {
        let text = fs::read_to_string(path).map_err(|e| ProtoError::io(path, e))?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates TOML text; `path` is used in error messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self, ProtoError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ProtoError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    /// The TOML text of this config.
    pub fn to_toml(&self) -> String {
        // Serialising plain numbers and strings cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Validates and writes the config.
    pub fn save(&self, path: &Path) -> Result<(), ProtoError> {
        self.validate(path)?;
        fs::write(path, self.to_toml()).map_err(|e| ProtoError::io(path, e))
    }

    /// Checks every value; the error names the first bad field.
    pub fn validate(&self, path: &Path) -> Result<(), ProtoError> {
        let bad = |field: &str, msg: String| Err(ProtoError::invalid(path, field, msg));
        Version::check(path, FORMAT, &self.format, &self.version, VERSION)?;
        check_id(path, "bridge", &self.bridge)?;
        check_id(path, "camera", &self.camera)?;
        if self.width == 0 || self.height == 0 {
            return bad(
                "width",
                format!("image size {}x{} is empty", self.width, self.height),
            );
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return bad("fps", format!("{} is not a positive frame rate", self.fps));
        }
        let k = &self.intrinsics;
        for (name, v) in [("fx", k.fx), ("fy", k.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(
                    &format!("intrinsics.{name}"),
                    format!("{v} is not a positive focal length"),
                );
            }
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        if !(k.cx.is_finite() && (-0.5..=w - 0.5).contains(&k.cx)) {
            return bad(
                "intrinsics.cx",
                format!("{} is outside the image (width {w})", k.cx),
            );
        }
        if !(k.cy.is_finite() && (-0.5..=h - 0.5).contains(&k.cy)) {
            return bad(
                "intrinsics.cy",
                format!("{} is outside the image (height {h})", k.cy),
            );
        }
        self.sensor
            .check(self.height)
            .map_err(|(field, msg)| ProtoError::invalid(path, field, msg))?;
        let names = ["k1", "k2", "p1", "p2", "k3"];
        for (name, v) in names.iter().zip(self.distortion.as_array()) {
            if !v.is_finite() {
                return bad(&format!("distortion.{name}"), format!("{v} is not finite"));
            }
        }
        if let Some(p) = &self.pose {
            for (i, v) in p.position.iter().enumerate() {
                if !v.is_finite() {
                    return bad(&format!("pose.position[{i}]"), format!("{v} is not finite"));
                }
            }
            for (name, v) in [
                ("yaw_deg", p.yaw_deg),
                ("pitch_deg", p.pitch_deg),
                ("roll_deg", p.roll_deg),
            ] {
                if !v.is_finite() {
                    return bad(&format!("pose.{name}"), format!("{v} is not finite"));
                }
            }
        }
        self.validate_landmarks(path)
    }

    fn validate_landmarks(&self, path: &Path) -> Result<(), ProtoError> {
        let bad = |field: String, msg: String| Err(ProtoError::invalid(path, field, msg));
        let n = self.landmarks.len();
        if n < 4 {
            return bad(
                "landmark".into(),
                format!("{n} landmarks given; a homography needs at least 4"),
            );
        }
        if n > MAX_LANDMARKS {
            return bad(
                "landmark".into(),
                format!("{n} landmarks; at most {MAX_LANDMARKS}"),
            );
        }
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let z0 = self.landmarks[0].world[2];
        let mut seen = std::collections::HashSet::new();
        for (i, l) in self.landmarks.iter().enumerate() {
            if l.id.trim().is_empty() {
                return bad(format!("landmark[{i}].id"), "is empty".into());
            }
            if !seen.insert(l.id.as_str()) {
                return bad(
                    format!("landmark[{i}].id"),
                    format!("\"{}\" is used twice", l.id),
                );
            }
            for (j, v) in l.world.iter().enumerate() {
                if !v.is_finite() {
                    return bad(
                        format!("landmark[{i}].world[{j}]"),
                        format!("{v} is not finite"),
                    );
                }
            }
            for (j, v) in l.pixel.iter().enumerate() {
                if !v.is_finite() {
                    return bad(
                        format!("landmark[{i}].pixel[{j}]"),
                        format!("{v} is not finite"),
                    );
                }
            }
            let [u, v] = l.pixel;
            if !((-0.5..=w - 0.5).contains(&u) && (-0.5..=h - 0.5).contains(&v)) {
                return bad(
                    format!("landmark[{i}].pixel"),
                    format!("({u}, {v}) is outside the {w}x{h} image"),
                );
            }
            if (l.world[2] - z0).abs() > COPLANAR_TOLERANCE_M {
                return bad(
                    format!("landmark[{i}].world[2]"),
                    format!(
                        "Z = {} but landmark[0] has Z = {z0}: landmarks must lie on one deck plane (within {COPLANAR_TOLERANCE_M} m)",
                        l.world[2]
                    ),
                );
            }
        }
        let world: Vec<[f64; 2]> = self
            .landmarks
            .iter()
            .map(|l| [l.world[0], l.world[1]])
            .collect();
        let pixel: Vec<[f64; 2]> = self.landmarks.iter().map(|l| l.pixel).collect();
        for (space, pts) in [("world", &world), ("pixel", &pixel)] {
            if general_position_quad(pts).is_none() {
                return bad(
                    format!("landmark[*].{space}"),
                    "no 4 landmarks are in general position (every choice of 4 has 3 on a line): the homography is undetermined".into(),
                );
            }
        }
        Ok(())
    }
}

/// Landmarks must share one plane to within this many metres.
pub const COPLANAR_TOLERANCE_M: f64 = 0.01;

/// A point is "on a line" through two others when its distance to the line is
/// below this fraction of the point set's extent.
pub const COLLINEAR_RELATIVE_TOLERANCE: f64 = 1e-3;

fn check_id(path: &Path, field: &str, id: &str) -> Result<(), ProtoError> {
    if crate::config::is_id(id) {
        Ok(())
    } else {
        Err(ProtoError::invalid(
            path,
            field,
            format!("\"{id}\" must be 1–64 characters of A–Z, a–z, 0–9, '_' or '-' (it is part of Zenoh key expressions)"),
        ))
    }
}

/// Finds four points of which no three are collinear (to within
/// [`COLLINEAR_RELATIVE_TOLERANCE`] of the set's extent), as indices.
///
/// A homography needs four such correspondences. Landmarks usually stand in
/// rows along lane markings, so many triples are collinear by design; what
/// matters is that some quadruple is not. The search takes the two points
/// farthest apart, then tries third points in order of their distance from
/// that line and, for each, the fourth point farthest from all three lines.
pub fn general_position_quad(pts: &[[f64; 2]]) -> Option<[usize; 4]> {
    let n = pts.len();
    if n < 4 {
        return None;
    }
    let dist = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    // Distance of p from the line through a and b.
    let line_dist = |a: [f64; 2], b: [f64; 2], p: [f64; 2]| {
        let len = dist(a, b);
        if len == 0.0 {
            return dist(a, p);
        }
        ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])).abs() / len
    };
    let far_from = |i: usize| {
        (0..n)
            .max_by(|&x, &y| dist(pts[i], pts[x]).total_cmp(&dist(pts[i], pts[y])))
            .unwrap_or(0)
    };
    let b = far_from(0);
    let a = far_from(b);
    let extent = dist(pts[a], pts[b]);
    if extent == 0.0 {
        return None;
    }
    let tol = COLLINEAR_RELATIVE_TOLERANCE * extent;
    let mut thirds: Vec<usize> = (0..n).filter(|&i| i != a && i != b).collect();
    thirds.sort_by(|&x, &y| {
        line_dist(pts[a], pts[b], pts[y]).total_cmp(&line_dist(pts[a], pts[b], pts[x]))
    });
    for &c in &thirds {
        if line_dist(pts[a], pts[b], pts[c]) <= tol {
            break;
        }
        let worst = |d: usize| {
            line_dist(pts[a], pts[b], pts[d])
                .min(line_dist(pts[a], pts[c], pts[d]))
                .min(line_dist(pts[b], pts[c], pts[d]))
        };
        let best = (0..n)
            .filter(|&d| d != a && d != b && d != c)
            .max_by(|&x, &y| worst(x).total_cmp(&worst(y)));
        if let Some(d) = best {
            if worst(d) > tol {
                return Some([a, b, c, d]);
            }
        }
    }
    // The greedy search always keeps the farthest pair; a set such as two
    // crossing rows meeting at that pair's end defeats it. Small sets are
    // searched exhaustively.
    if n > BRUTE_FORCE_MAX {
        return None;
    }
    let ok = |i: usize, j: usize, k: usize| {
        line_dist(pts[i], pts[j], pts[k]) > tol
            && line_dist(pts[i], pts[k], pts[j]) > tol
            && line_dist(pts[j], pts[k], pts[i]) > tol
    };
    for i in 0..n {
        for j in i + 1..n {
            for k in j + 1..n {
                if !ok(i, j, k) {
                    continue;
                }
                for l in k + 1..n {
                    if ok(i, j, l) && ok(i, k, l) && ok(j, k, l) {
                        return Some([i, j, k, l]);
                    }
                }
            }
        }
    }
    None
}

/// Up to this many points, [`general_position_quad`] falls back to an
/// exhaustive search when its greedy search fails.
const BRUTE_FORCE_MAX: usize = 64;
