//! Traffic scenarios: thesis Table 5.1 as presets `t01`…`t13`, and TOML
//! files for anything else.
//!
//! ```toml
//! name = "two-cars"
//! description = "a car overtaking a dump truck"
//! # duration_s = 8.0            # default: until every vehicle has left the bridge
//!
//! [[vehicle]]
//! class = "dump_truck"          # dump_truck | box_truck | car
//! direction = "E"               # E (+X) or W (−X)
//! speed_kmh = 48.0              # along X
//! lane = "S"                    # C (centre line), N or S
//! # lane_offset_m = 0.0         # added to the lane's Y
//! # start_time_s = 0.0          # when it appears
//! # start_x_m = 0.0             # front bumper X then; default: the entrance it drives in at
//!
//! [vehicle.lane_change]         # optional
//! to = "N"
//! at_x_m = 61.0                 # footprint centre crosses halfway here (default mid-bridge)
//! length_m = 30.0               # over this distance along X (default 30)
//! ```
//!
//! Kinematics are exact and closed-form: a vehicle's footprint centre moves
//! along X at constant speed; its Y follows the lane, and across a lane
//! change a half-cosine from the old lane to the new; its heading is the
//! tangent of that path. A preset starts with the front bumper at the
//! entrance and ends with the last frame in which the rear bumper is still
//! on the bridge, so it has `floor((122 + L) / (v / fps)) + 1` frames.

use std::path::Path;

use serde::Deserialize;

use deckwatch_proto::VehicleClass;

use crate::bridge::{CAMERA_FPS, DECK_LENGTH, LANE_N_Y, LANE_S_Y};
use crate::vehicle::{VehiclePose, VehicleSpec};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Direction {
    E,
    W,
}

impl Direction {
    pub fn sign(self) -> f64 {
        match self {
            Self::E => 1.0,
            Self::W => -1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Lane {
    C,
    N,
    S,
}

impl Lane {
    pub fn y(self) -> f64 {
        match self {
            Self::C => 0.0,
            Self::N => LANE_N_Y,
            Self::S => LANE_S_Y,
        }
    }
}

const fn default_mid_bridge() -> f64 {
    DECK_LENGTH / 2.0
}

const fn default_lane_change_length() -> f64 {
    30.0
}

#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneChange {
    pub to: Lane,
    #[serde(default = "default_mid_bridge")]
    pub at_x_m: f64,
    #[serde(default = "default_lane_change_length")]
    pub length_m: f64,
}

fn class_from_str<'de, D: serde::Deserializer<'de>>(d: D) -> Result<VehicleClass, D::Error> {
    let s = String::deserialize(d)?;
    s.parse().map_err(serde::de::Error::custom)
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleScript {
    #[serde(deserialize_with = "class_from_str")]
    pub class: VehicleClass,
    pub direction: Direction,
    pub speed_kmh: f64,
    pub lane: Lane,
    #[serde(default)]
    pub lane_offset_m: f64,
    #[serde(default)]
    pub start_time_s: f64,
    #[serde(default)]
    pub start_x_m: Option<f64>,
    #[serde(default)]
    pub lane_change: Option<LaneChange>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub duration_s: Option<f64>,
    #[serde(rename = "vehicle", default)]
    pub vehicles: Vec<VehicleScript>,
}

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error(
        "unknown scenario \"{0}\": run `deckwatch-sim list` for the presets, or give a .toml file"
    )]
    Unknown(String),
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

/// Thesis Table 5.1: (name, direction(s), speed(s) km/h, lane(s), lane change to).
const TABLE_5_1: [(&str, &str); 13] = [
    ("t01", "W 8 km/h, centre line"),
    ("t02", "W 16 km/h, centre line"),
    ("t03", "W 32 km/h, centre line"),
    ("t04", "W 48 km/h, centre line"),
    ("t05", "W 64 km/h, centre line"),
    ("t06", "W 80 km/h, centre line"),
    ("t07", "E 80 km/h, centre line"),
    (
        "t08",
        "two trucks, E 8 km/h in the S lane and W 8 km/h in the N lane",
    ),
    (
        "t09",
        "two trucks, E 16 km/h in the S lane and W 16 km/h in the N lane",
    ),
    (
        "t10",
        "two trucks, E 32 km/h in the S lane and W 32 km/h in the N lane",
    ),
    (
        "t11",
        "two trucks, E 64 km/h in the S lane and W 64 km/h in the N lane",
    ),
    ("t12", "W 16 km/h, N lane changing to S at mid-bridge"),
    ("t13", "E 32 km/h, N lane changing to S at mid-bridge"),
];

fn truck(
    direction: Direction,
    speed_kmh: f64,
    lane: Lane,
    lane_change: Option<Lane>,
) -> VehicleScript {
    VehicleScript {
        class: VehicleClass::DumpTruck,
        direction,
        speed_kmh,
        lane,
        lane_offset_m: 0.0,
        start_time_s: 0.0,
        start_x_m: None,
        lane_change: lane_change.map(|to| LaneChange {
            to,
            at_x_m: default_mid_bridge(),
            length_m: default_lane_change_length(),
        }),
    }
}

impl Scenario {
    /// Names and one-line descriptions of the presets.
    pub fn presets() -> impl Iterator<Item = (&'static str, &'static str)> {
        TABLE_5_1.into_iter()
    }

    pub fn preset(name: &str) -> Option<Self> {
        use Direction::{E, W};
        let vehicles = match name {
            "t01" => vec![truck(W, 8.0, Lane::C, None)],
            "t02" => vec![truck(W, 16.0, Lane::C, None)],
            "t03" => vec![truck(W, 32.0, Lane::C, None)],
            "t04" => vec![truck(W, 48.0, Lane::C, None)],
            "t05" => vec![truck(W, 64.0, Lane::C, None)],
            "t06" => vec![truck(W, 80.0, Lane::C, None)],
            "t07" => vec![truck(E, 80.0, Lane::C, None)],
            "t08" | "t09" | "t10" | "t11" => {
                let v = match name {
                    "t08" => 8.0,
                    "t09" => 16.0,
                    "t10" => 32.0,
                    _ => 64.0,
                };
                vec![truck(E, v, Lane::S, None), truck(W, v, Lane::N, None)]
            }
            "t12" => vec![truck(W, 16.0, Lane::N, Some(Lane::S))],
            "t13" => vec![truck(E, 32.0, Lane::N, Some(Lane::S))],
            _ => return None,
        };
        let description = TABLE_5_1
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, d)| d.to_string());
        Some(Self {
            name: name.to_string(),
            description: description.unwrap_or_default(),
            duration_s: None,
            vehicles,
        })
    }

    /// A preset name, or a path to a scenario TOML file.
    pub fn resolve(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some(s) = Self::preset(name_or_path) {
            return Ok(s);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "toml") || path.exists() {
            return Self::load(path);
        }
        Err(ScenarioError::Unknown(name_or_path.to_string()))
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let file_err = |message: String| ScenarioError::File {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file_err(e.to_string()))?;
        let s: Self = toml::from_str(&text).map_err(|e| file_err(e.to_string()))?;
        s.validate().map_err(file_err)?;
        Ok(s)
    }

    /// Checks the values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.vehicles.is_empty() {
            return Err("no [[vehicle]]: a scenario needs at least one".into());
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
                return Err(format!("duration_s = {d}: must be in (0, 3600]"));
            }
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            let f = |name: &str| format!("vehicle[{i}].{name}");
            if !(v.speed_kmh.is_finite() && v.speed_kmh > 0.0 && v.speed_kmh <= 200.0) {
                return Err(format!(
                    "{} = {}: must be in (0, 200]",
                    f("speed_kmh"),
                    v.speed_kmh
                ));
            }
            if !(v.start_time_s.is_finite() && v.start_time_s >= 0.0) {
                return Err(format!(
                    "{} = {}: must be ≥ 0",
                    f("start_time_s"),
                    v.start_time_s
                ));
            }
            if !(v.lane_offset_m.is_finite() && v.lane_offset_m.abs() <= 3.0) {
                return Err(format!(
                    "{} = {}: must be within ±3 m",
                    f("lane_offset_m"),
                    v.lane_offset_m
                ));
            }
            if let Some(x) = v.start_x_m {
                if !x.is_finite() || !(-50.0..=DECK_LENGTH + 50.0).contains(&x) {
                    return Err(format!(
                        "{} = {x}: must be within the road (−50…172 m)",
                        f("start_x_m")
                    ));
                }
            }
            if let Some(lc) = &v.lane_change {
                if !(lc.length_m.is_finite() && lc.length_m > 1.0) {
                    return Err(format!(
                        "{} = {}: must be > 1 m",
                        f("lane_change.length_m"),
                        lc.length_m
                    ));
                }
                if !lc.at_x_m.is_finite() {
                    return Err(format!("{} is not finite", f("lane_change.at_x_m")));
                }
            }
        }
        Ok(())
    }

    /// The vehicles' motions.
    pub fn motions(&self) -> Vec<Motion> {
        self.vehicles.iter().map(Motion::new).collect()
    }

    /// Scenario length in seconds: the given duration, or until the last
    /// vehicle's rear bumper leaves the bridge.
    pub fn duration(&self) -> f64 {
        self.duration_s.unwrap_or_else(|| {
            self.motions()
                .iter()
                .map(|m| m.end_time())
                .fold(0.0, f64::max)
        })
    }

    /// Frames at 30 fps: frame `k` is at `k / fps`, up to and including the
    /// duration.
    pub fn frame_count(&self) -> u64 {
        (self.duration() * CAMERA_FPS + 1e-9).floor() as u64 + 1
    }
}

/// The closed-form motion of one scripted vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    pub script: VehicleScript,
    pub spec: VehicleSpec,
    /// m/s along X.
    pub speed: f64,
    /// Footprint-centre X at `start_time_s`.
    pub x0: f64,
}

impl Motion {
    pub fn new(script: &VehicleScript) -> Self {
        let spec = VehicleSpec::for_class(script.class);
        let dir = script.direction.sign();
        let front = script.start_x_m.unwrap_or(match script.direction {
            Direction::E => 0.0,
            Direction::W => DECK_LENGTH,
        });
        Self {
            script: script.clone(),
            speed: script.speed_kmh / 3.6,
            x0: front - dir * spec.length / 2.0,
            spec,
        }
    }

    /// The time at which the rear bumper leaves the far end of the bridge.
    pub fn end_time(&self) -> f64 {
        let dir = self.script.direction.sign();
        let rear0 = self.x0 - dir * self.spec.length / 2.0;
        let target = match self.script.direction {
            Direction::E => DECK_LENGTH,
            Direction::W => 0.0,
        };
        self.script.start_time_s + ((target - rear0) * dir).max(0.0) / self.speed
    }

    /// Lateral position as a function of the centre's X, and its slope dY/dX.
    fn lateral(&self, x: f64) -> (f64, f64) {
        let y0 = self.script.lane.y() + self.script.lane_offset_m;
        let Some(lc) = &self.script.lane_change else {
            return (y0, 0.0);
        };
        let y1 = lc.to.y() + self.script.lane_offset_m;
        let dir = self.script.direction.sign();
        // Progress through the manoeuvre, 0 → 1, in the direction of travel.
        let s = (dir * (x - lc.at_x_m)) / lc.length_m + 0.5;
        if s <= 0.0 {
            (y0, 0.0)
        } else if s >= 1.0 {
            (y1, 0.0)
        } else {
            let pi = std::f64::consts::PI;
            let y = y0 + (y1 - y0) * 0.5 * (1.0 - (pi * s).cos());
            let dyds = (y1 - y0) * 0.5 * pi * (pi * s).sin();
            (y, dyds * dir / lc.length_m)
        }
    }

    /// Pose at scenario time `t`, or `None` if the vehicle has not appeared
    /// yet or has left the bridge (the end of its run).
    pub fn pose(&self, t: f64) -> Option<VehiclePose> {
        let dt = t - self.script.start_time_s;
        if dt < -1e-12 || t > self.end_time() + 1e-9 {
            return None;
        }
        Some(self.pose_unbounded(dt.max(0.0)))
    }

    /// Pose `dt` seconds after the start, without presence limits.
    pub fn pose_unbounded(&self, dt: f64) -> VehiclePose {
        let dir = self.script.direction.sign();
        let x = self.x0 + dir * self.speed * dt;
        let (y, slope) = self.lateral(x);
        let heading = (dir * slope).atan2(dir);
        VehiclePose {
            x,
            y,
            heading,
            rolled: self.path_length(x),
        }
    }

    /// Arc length of the path from the start to centre X `x` (Simpson's rule
    /// across the lane change, exact elsewhere): the tires roll by this.
    fn path_length(&self, x: f64) -> f64 {
        let straight = (x - self.x0).abs();
        if self.script.lane_change.is_none() {
            return straight;
        }
        let n = 64;
        let h = (x - self.x0) / n as f64;
        let g = |xx: f64| (1.0 + self.lateral(xx).1.powi(2)).sqrt();
        let mut sum = g(self.x0) + g(x);
        for i in 1..n {
            sum += g(self.x0 + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        (sum * h / 3.0).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_presets_exist_and_validate() {
        for (name, _) in Scenario::presets() {
            let s = Scenario::preset(name).unwrap();
            s.validate().unwrap();
        }
        assert!(Scenario::preset("t14").is_none());
        assert!(matches!(
            Scenario::resolve("t99"),
            Err(ScenarioError::Unknown(_))
        ));
    }

    #[test]
    fn scenario_file_parses_and_reports_bad_fields() {
        let text = r#"
name = "x"
[[vehicle]]
class = "car"
direction = "W"
speed_kmh = 50
lane = "N"
[vehicle.lane_change]
to = "S"
"#;
        let s: Scenario = toml::from_str(text).unwrap();
        s.validate().unwrap();
        assert_eq!(s.vehicles[0].lane_change.unwrap().at_x_m, 61.0);
        let bad: Scenario =
            toml::from_str(&text.replace("speed_kmh = 50", "speed_kmh = -5")).unwrap();
        assert!(bad.validate().unwrap_err().contains("vehicle[0].speed_kmh"));
        assert!(
            toml::from_str::<Scenario>(&text.replace("class = \"car\"", "class = \"bus\""))
                .is_err()
        );
        assert!(toml::from_str::<Scenario>(
            &text.replace("lane = \"N\"", "lane = \"N\"\ncolour = 1")
        )
        .is_err());
    }
}
