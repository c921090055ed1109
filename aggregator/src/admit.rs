//! What a camera message must be before the chain believes it: the checks
//! that need nothing but the message, its key and the configuration
//! (`[admit]`). The checks against time — the aggregator's clock
//! ([`Admission::check_clock`]) and the other cameras' watermarks
//! ([`crate::align`]) — come after.
//!
//! A message is refused whole, with a [`Cause`], when:
//!
//! - it is larger than `max_message_bytes` (`oversize`);
//! - it is not a tires message of a major version this build reads
//!   (`malformed`, `version`);
//! - its key is not `deckwatch/<bridge>/cam/<camera>/tires` of this bridge
//!   (`key`), or names a camera not in `aggregator.cameras`
//!   (`unknown_camera`), or its body names another bridge or camera than
//!   its key (`mismatch`): the key is what access control proved;
//! - a string is not a short name of the safe alphabet (`text`): ids are
//!   [`is_id`], class names [`is_class`];
//! - a number is beyond what is physical (`bounds`): deck points off the
//!   configured deck by more than `margin_m`, a covariance not symmetric
//!   positive definite or with a σ above `max_sigma_m`, confidences outside
//!   0–1, a GPS time outside 2000–2100, more than [`MAX_VEHICLES`]
//!   vehicles or [`MAX_TIRES`] tires of one.
//!
//! Pure and deterministic: the same bytes give the same verdict, so a
//! journal replayed refuses what the live run refused.

use std::collections::BTreeSet;

use deckwatch_proto::config::is_id;
use deckwatch_proto::message::{TiresMessage, VehicleObservation, WorldPoint, MAX_ROW_OFFSET_NS};
use deckwatch_proto::ProtoError;
use serde::{Deserialize, Serialize};

/// Settings of the checks; `[admit]` in the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdmitParams {
    /// The largest message read, bytes (default 1 MB; a frame's message
    /// is a few kB).
    pub max_message_bytes: usize,
    /// The deck's extent along X and Y, FE metres `[min, max]`
    /// (default ±5 km: set the bridge's own).
    pub deck_x_m: [f64; 2],
    pub deck_y_m: [f64; 2],
    /// How far off the deck a point may still lie (m, default 10).
    pub margin_m: f64,
    /// The largest σ of a deck point (m, default 10).
    pub max_sigma_m: f64,
    /// How far ahead of the aggregator's own clock (UTC, GPS-disciplined)
    /// a message's GPS time may be (ns; `max_lead_s`, default 10 s).
    #[serde(rename = "max_lead_s", with = "deckwatch_proto::config::seconds")]
    pub max_lead_ns: i64,
}

impl Default for AdmitParams {
    fn default() -> Self {
        Self {
            max_message_bytes: 1_000_000,
            deck_x_m: [-5000.0, 5000.0],
            deck_y_m: [-5000.0, 5000.0],
            margin_m: 10.0,
            max_sigma_m: 10.0,
            max_lead_ns: 10_000_000_000,
        }
    }
}

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cause {
    Oversize,
    Malformed,
    Version,
    Key,
    UnknownCamera,
    Mismatch,
    Text,
    Bounds,
    FarFuture,
    FarPast,
    QueueFull,
    Late,
}

deckwatch_proto::text_enum!(Cause, "refusal cause", {
    Oversize => "oversize",
    Malformed => "malformed",
    Version => "version",
    Key => "key",
    UnknownCamera => "unknown_camera",
    Mismatch => "mismatch",
    Text => "text",
    Bounds => "bounds",
    FarFuture => "far_future",
    FarPast => "far_past",
    QueueFull => "queue_full",
    Late => "late",
});

/// The camera a refusal is counted under when the key names none of the
/// configured cameras (so that made-up names cannot grow the counts).
pub const OTHER_CAMERA: &str = "(other)";

/// A refused message: the camera it is counted under (a configured camera
/// or [`OTHER_CAMERA`]), why, and what was wrong, for the log.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub camera: String,
    pub cause: Cause,
    pub detail: String,
}

/// Vehicles one message may hold.
pub const MAX_VEHICLES: usize = 256;
/// Tires one vehicle may hold.
pub const MAX_TIRES: usize = 64;
/// Class names: at most this long.
pub const MAX_CLASS_LEN: usize = 32;
/// GPS times, UTC ns: 2000-01-01 to 2100-01-01.
pub const GPS_RANGE_NS: [i64; 2] = [946_684_800_000_000_000, 4_102_444_800_000_000_000];
/// The largest pixel coordinate magnitude (an image is some thousands
/// wide; boxes may reach a little beyond it).
pub const MAX_PIXEL: f64 = 1e5;
/// The largest stage time of a frame, ms.
pub const MAX_STAGE_MS: f64 = 1e7;
/// The largest GPS uncertainty, ns (1 s: beyond it a time is not GPS).
pub const MAX_GPS_SIGMA_NS: u64 = 1_000_000_000;

/// A detector's class name: 1–[`MAX_CLASS_LEN`] characters of a–z, 0–9
/// and `_` (it is written into CSV tables and file names).
pub fn is_class(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= MAX_CLASS_LEN
        && s.bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
}

/// The checks of one bridge's configuration.
#[derive(Debug, Clone)]
pub struct Admission {
    bridge: String,
    cameras: BTreeSet<String>,
    params: AdmitParams,
}

impl Admission {
    pub fn new(bridge: &str, cameras: &[String], params: AdmitParams) -> Self {
        Self {
            bridge: bridge.into(),
            cameras: cameras.iter().cloned().collect(),
            params,
        }
    }

    pub fn params(&self) -> &AdmitParams {
        &self.params
    }

    /// The configured camera a key or name counts under.
    pub fn counted_as(&self, camera: &str) -> String {
        if self.cameras.contains(camera) {
            camera.into()
        } else {
            OTHER_CAMERA.into()
        }
    }

    /// The message in `bytes`, if it may be believed. `key` is the Zenoh
    /// key it arrived on; `None` for a recorded message (the offline
    /// merge: its key was checked when it was received), when `origin`
    /// (a file and line) names it in errors.
    pub fn check(
        &self,
        key: Option<&str>,
        origin: &str,
        bytes: &[u8],
    ) -> Result<TiresMessage, Refusal> {
        let key_camera = match key {
            Some(k) => Some(self.key_camera(k)?),
            None => None,
        };
        let counted = key_camera.clone().unwrap_or_else(|| OTHER_CAMERA.into());
        let refuse = |camera: &str, cause, detail: String| Refusal {
            camera: camera.into(),
            cause,
            detail,
        };
        if bytes.len() > self.params.max_message_bytes {
            return Err(refuse(
                &counted,
                Cause::Oversize,
                format!(
                    "{origin}: {} bytes, over the {} allowed",
                    bytes.len(),
                    self.params.max_message_bytes
                ),
            ));
        }
        let m = TiresMessage::decode(key.unwrap_or(origin), bytes).map_err(|e| {
            let cause = match e {
                ProtoError::Version { .. } => Cause::Version,
                _ => Cause::Malformed,
            };
            refuse(&counted, cause, e.to_string())
        })?;
        let counted = key_camera.unwrap_or_else(|| self.counted_as(&m.camera));
        let at = |detail: String| format!("{origin}: frame {}: {detail}", m.frame);
        for (what, id) in [("bridge", &m.bridge), ("camera", &m.camera)] {
            if !is_id(id) {
                return Err(refuse(
                    &counted,
                    Cause::Text,
                    at(format!("`{what}` is not a name of 1–64 of A–Z a–z 0–9 _ -")),
                ));
            }
        }
        if m.bridge != self.bridge || (key.is_some() && m.camera != counted) {
            return Err(refuse(
                &counted,
                Cause::Mismatch,
                at(format!(
                    "the body says bridge \"{}\" camera \"{}\"",
                    m.bridge, m.camera
                )),
            ));
        }
        if key.is_none() && !self.cameras.contains(&m.camera) {
            return Err(refuse(
                OTHER_CAMERA,
                Cause::UnknownCamera,
                at(format!("camera \"{}\" is not configured", m.camera)),
            ));
        }
        if let Some(v) = m.vehicles.iter().find(|v| !is_class(&v.class)) {
            return Err(refuse(
                &counted,
                Cause::Text,
                at(format!(
                    "track {}: the class is not 1–{MAX_CLASS_LEN} of a–z 0–9 _",
                    v.track
                )),
            ));
        }
        if let Err(detail) = self.bounds(&m) {
            return Err(refuse(&counted, Cause::Bounds, at(detail)));
        }
        Ok(m)
    }

    /// Refuses a message whose GPS time is more than `max_lead_s` ahead of
    /// the aggregator's clock `utc_ns`.
    pub fn check_clock(&self, m: &TiresMessage, utc_ns: i64) -> Result<(), Refusal> {
        let lead = m.gps_ns.saturating_sub(utc_ns);
        if lead > self.params.max_lead_ns {
            return Err(Refusal {
                camera: self.counted_as(&m.camera),
                cause: Cause::FarFuture,
                detail: format!(
                    "camera {} frame {}: {:.1} s ahead of this clock",
                    m.camera,
                    m.frame,
                    lead as f64 * 1e-9
                ),
            });
        }
        Ok(())
    }

    /// The camera of `key`, which must be this bridge's `…/cam/<camera>/tires`
    /// with a configured camera.
    fn key_camera(&self, key: &str) -> Result<String, Refusal> {
        let parts: Vec<&str> = key.split('/').collect();
        let shown: String = key.chars().take(80).collect();
        let refuse = |cause, detail: String| Refusal {
            camera: OTHER_CAMERA.into(),
            cause,
            detail,
        };
        match parts.as_slice() {
            ["deckwatch", bridge, "cam", camera, "tires"] if *bridge == self.bridge => {
                if self.cameras.contains(*camera) {
                    Ok((*camera).to_string())
                } else {
                    Err(refuse(
                        Cause::UnknownCamera,
                        format!("key {shown:?}: the camera is not configured"),
                    ))
                }
            }
            _ => Err(refuse(
                Cause::Key,
                format!(
                    "key {shown:?} is not deckwatch/{}/cam/<camera>/tires",
                    self.bridge
                ),
            )),
        }
    }

    /// Every number of `m` within what is physical; the error says which.
    fn bounds(&self, m: &TiresMessage) -> Result<(), String> {
        if !(GPS_RANGE_NS[0]..=GPS_RANGE_NS[1]).contains(&m.gps_ns) {
            return Err(format!("gps_ns {} is not in 2000–2100", m.gps_ns));
        }
        if m.gps_sigma_ns > MAX_GPS_SIGMA_NS {
            return Err(format!("gps_sigma_ns {} is over 1 s", m.gps_sigma_ns));
        }
        if let Some(r) = m.mapping.rms_px {
            if !(0.0..=MAX_PIXEL).contains(&r) {
                return Err(format!("mapping.rms_px {r} is not in 0–{MAX_PIXEL}"));
            }
        }
        let t = &m.timings_ms;
        let stages = [
            t.mapping,
            t.preprocess,
            t.vehicle_model,
            t.nms,
            t.tracking,
            t.tire_model,
            t.masks,
            t.contact,
            t.world,
        ];
        if stages.iter().any(|s| !(0.0..=MAX_STAGE_MS).contains(s)) {
            return Err("a stage time in timings_ms is not in 0–1e7 ms".into());
        }
        if m.vehicles.len() > MAX_VEHICLES {
            return Err(format!(
                "{} vehicles, over {MAX_VEHICLES}",
                m.vehicles.len()
            ));
        }
        m.vehicles
            .iter()
            .try_for_each(|v| self.vehicle(v, m.gps_ns))
    }

    /// Vehicle `v` of a message whose frame was stamped `gps_ns`.
    fn vehicle(&self, v: &VehicleObservation, gps_ns: i64) -> Result<(), String> {
        let at = |what: String| format!("track {}: {what}", v.track);
        if v.tires.len() > MAX_TIRES {
            return Err(at(format!("{} tires, over {MAX_TIRES}", v.tires.len())));
        }
        if !(0.0..=1.0).contains(&v.confidence) {
            return Err(at(format!("confidence {} is not in 0–1", v.confidence)));
        }
        if v.bbox
            .iter()
            .any(|c| c.is_nan() || f64::from(c.abs()) > MAX_PIXEL)
        {
            return Err(at(format!("bbox {:?} is not within ±{MAX_PIXEL}", v.bbox)));
        }
        for t in &v.tires {
            let at = |what: String| at(format!("tire {}: {what}", t.tire));
            if !(0.0..=1.0).contains(&t.confidence) {
                return Err(at(format!("confidence {} is not in 0–1", t.confidence)));
            }
            if t.pixel.iter().any(|c| c.is_nan() || c.abs() > MAX_PIXEL) {
                return Err(at(format!(
                    "pixel {:?} is not within ±{MAX_PIXEL}",
                    t.pixel
                )));
            }
            if let Some(time) = t.time_ns {
                let offset = i128::from(time) - i128::from(gps_ns);
                if !(0..=i128::from(MAX_ROW_OFFSET_NS)).contains(&offset) {
                    return Err(at(format!(
                        "time_ns {time} is not within {MAX_ROW_OFFSET_NS} ns after the frame's gps_ns {gps_ns}"
                    )));
                }
            }
            if let Some(w) = &t.world {
                self.world(w).map_err(at)?;
            }
        }
        Ok(())
    }

    fn world(&self, w: &WorldPoint) -> Result<(), String> {
        let p = &self.params;
        let within = |v: f64, r: [f64; 2]| v >= r[0] - p.margin_m && v <= r[1] + p.margin_m;
        if !within(w.x, p.deck_x_m) || !within(w.y, p.deck_y_m) {
            return Err(format!(
                "deck point ({}, {}) is off the deck by more than {} m",
                w.x, w.y, p.margin_m
            ));
        }
        let [[a, b], [c, d]] = w.cov;
        let max_var = p.max_sigma_m * p.max_sigma_m;
        let ok = a > 0.0
            && d > 0.0
            && a <= max_var
            && d <= max_var
            && (b - c).abs() <= 1e-6 * (a * d).sqrt()
            && a * d - b * c > 0.0;
        if !ok {
            return Err(format!(
                "covariance {:?} is not symmetric positive definite with σ ≤ {} m",
                w.cov, p.max_sigma_m
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckwatch_proto::message::{MappingInfo, MappingState, TireObservation, TIRES_VERSION};
    use deckwatch_proto::Side;

    fn admission() -> Admission {
        Admission::new(
            "b",
            &["cam04".into(), "cam06".into()],
            AdmitParams {
                deck_x_m: [0.0, 100.0],
                deck_y_m: [-5.0, 5.0],
                ..AdmitParams::default()
            },
        )
    }

    fn message() -> TiresMessage {
        let mut m = TiresMessage::new(
            "b",
            "cam04",
            7,
            MappingInfo {
                state: MappingState::Good,
                landmarks: 8,
                rms_px: Some(0.2),
                held_frames: 0,
            },
        );
        m.gps_ns = 1_780_315_200_000_000_000;
        m.vehicles.push(VehicleObservation {
            track: 1,
            class: "dump_truck".into(),
            confidence: 0.9,
            bbox: [10.0, 10.0, 200.0, 100.0],
            tires: vec![TireObservation {
                tire: 0,
                axle: 0,
                side: Side::N,
                confidence: 0.8,
                pixel: [50.0, 90.0],
                time_ns: None,
                world: Some(WorldPoint {
                    x: 40.0,
                    y: 1.5,
                    cov: [[0.01, 0.001], [0.001, 0.02]],
                }),
            }],
        });
        m
    }

    const KEY: &str = "deckwatch/b/cam/cam04/tires";

    fn cause(key: &str, m: &TiresMessage) -> Option<Cause> {
        admission()
            .check(Some(key), "test", &m.encode())
            .err()
            .map(|r| r.cause)
    }

    #[test]
    fn a_good_message_is_believed() {
        let m = message();
        assert_eq!(admission().check(Some(KEY), "t", &m.encode()), Ok(m));
    }

    #[test]
    fn the_key_names_the_camera_and_the_body_must_agree() {
        let m = message();
        assert_eq!(
            cause("deckwatch/b/cam/cam99/tires", &m),
            Some(Cause::UnknownCamera)
        );
        assert_eq!(cause("deckwatch/x/cam/cam04/tires", &m), Some(Cause::Key));
        assert_eq!(cause("deckwatch/b/cam/cam04/status", &m), Some(Cause::Key));
        assert_eq!(
            cause("deckwatch/b/cam/cam06/tires", &m),
            Some(Cause::Mismatch)
        );
        let mut other = message();
        other.bridge = "x".into();
        assert_eq!(cause(KEY, &other), Some(Cause::Mismatch));
        // Counted under the key's camera when it is configured, never
        // under a made-up name.
        let r = admission()
            .check(Some("deckwatch/b/cam/cam06/tires"), "t", &m.encode())
            .unwrap_err();
        assert_eq!(r.camera, "cam06");
        let r = admission()
            .check(Some("deckwatch/b/cam/evil/tires"), "t", &m.encode())
            .unwrap_err();
        assert_eq!(r.camera, OTHER_CAMERA);
        // Offline, the body's camera must be configured.
        let mut unknown = message();
        unknown.camera = "cam99".into();
        let r = admission()
            .check(None, "f:3", &unknown.encode())
            .unwrap_err();
        assert_eq!(r.cause, Cause::UnknownCamera);
        assert!(r.detail.starts_with("f:3"), "{}", r.detail);
    }

    #[test]
    fn hostile_strings_and_sizes_are_refused() {
        let mut m = message();
        m.vehicles[0].class = "car\nevil,row".into();
        assert_eq!(cause(KEY, &m), Some(Cause::Text));
        let mut m = message();
        m.vehicles[0].class = "x".repeat(33);
        assert_eq!(cause(KEY, &m), Some(Cause::Text));
        let mut m = message();
        m.camera = "cam04\"".into();
        assert_eq!(cause(KEY, &m), Some(Cause::Text));
        let big = vec![b' '; 1_000_001];
        let r = admission().check(Some(KEY), "t", &big).unwrap_err();
        assert_eq!(r.cause, Cause::Oversize);
        let r = admission()
            .check(Some(KEY), "t", b"{\"format\":1}")
            .unwrap_err();
        assert_eq!(r.cause, Cause::Malformed);
        let v2 = String::from_utf8(message().encode())
            .unwrap()
            .replace(&format!("\"{TIRES_VERSION}\""), "\"2.0\"");
        let r = admission()
            .check(Some(KEY), "t", v2.as_bytes())
            .unwrap_err();
        assert_eq!(r.cause, Cause::Version);
    }

    #[test]
    fn numbers_beyond_the_physical_are_refused() {
        type Edit = fn(&mut TiresMessage);
        let edits: [(&str, Edit); 14] = [
            ("x 1e300", |m| set_world(m, |w| w.x = 1e300)),
            ("y off the deck", |m| set_world(m, |w| w.y = 15.1)),
            ("negative variance", |m| {
                set_world(m, |w| w.cov[0][0] = -1.0)
            }),
            ("σ 11 m", |m| set_world(m, |w| w.cov[1][1] = 121.0)),
            ("asymmetric", |m| set_world(m, |w| w.cov[0][1] = 0.005)),
            ("not definite", |m| {
                set_world(m, |w| w.cov = [[0.01, 0.1], [0.1, 0.01]])
            }),
            ("gps i64::MIN", |m| m.gps_ns = i64::MIN),
            ("gps year 2200", |m| m.gps_ns = 7_258_118_400_000_000_000),
            ("confidence 2", |m| m.vehicles[0].confidence = 2.0),
            ("pixel 1e9", |m| m.vehicles[0].tires[0].pixel[0] = 1e9),
            ("tire before its frame", |m| {
                m.vehicles[0].tires[0].time_ns = Some(m.gps_ns - 1)
            }),
            ("tire over 1 s after", |m| {
                m.vehicles[0].tires[0].time_ns = Some(m.gps_ns + MAX_ROW_OFFSET_NS + 1)
            }),
            ("tire i64::MAX", |m| {
                m.vehicles[0].tires[0].time_ns = Some(i64::MAX)
            }),
            ("too many vehicles", |m| {
                let v = m.vehicles[0].clone();
                m.vehicles = vec![v; MAX_VEHICLES + 1];
            }),
        ];
        for (what, edit) in edits {
            let mut m = message();
            edit(&mut m);
            assert_eq!(cause(KEY, &m), Some(Cause::Bounds), "{what}");
        }
        // Within the margin is fine, and so is a tire's own time within
        // its frame's readout.
        let mut m = message();
        set_world(&mut m, |w| w.x = -9.0);
        assert_eq!(cause(KEY, &m), None);
        let mut m = message();
        m.vehicles[0].tires[0].time_ns = Some(m.gps_ns + 19_972_222);
        assert_eq!(cause(KEY, &m), None);
    }

    fn set_world(m: &mut TiresMessage, f: impl Fn(&mut WorldPoint)) {
        if let Some(w) = m.vehicles[0].tires[0].world.as_mut() {
            f(w)
        }
    }

    #[test]
    fn a_message_ahead_of_the_clock_is_refused() {
        let a = admission();
        let m = message();
        assert!(a.check_clock(&m, m.gps_ns - 9_000_000_000).is_ok());
        let r = a.check_clock(&m, m.gps_ns - 11_000_000_000).unwrap_err();
        assert_eq!(r.cause, Cause::FarFuture);
        assert!(a.check_clock(&m, i64::MIN).is_err());
    }

    #[test]
    fn causes_have_names() {
        assert_eq!(Cause::FarFuture.to_string(), "far_future");
        assert_eq!("queue_full".parse::<Cause>(), Ok(Cause::QueueFull));
    }
}
