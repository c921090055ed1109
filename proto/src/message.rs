//! Wire messages between node and aggregator, and their Zenoh keys.
//!
//! Encoding: **JSON** (UTF-8, one message per Zenoh sample, Zenoh encoding
//! `application/json`), readable from Python or `jq` without this code. Every
//! message starts with `format` and `version`; a reader accepts every minor
//! version of the major it knows — fields added by a later minor are
//! ignored — and rejects other majors with [`ProtoError::Version`]. Bytes
//! that are not such a message are a [`ProtoError::Parse`] naming the key
//! they came from, never a panic.
//!
//! Key expressions ([`tires_key`] and friends):
//!
//! | key | what |
//! |---|---|
//! | `deckwatch/<bridge>/cam/<camera>/tires` | [`TiresMessage`], one per processed frame, also when it saw nothing |
//! | `deckwatch/<bridge>/cam/<camera>/status` | periodic node health |
//! | `deckwatch/<bridge>/cam/<camera>/ack` | [`AckMessage`]: the camera's messages the aggregator has durably merged |
//! | `deckwatch/<bridge>/fused/tires` | [`FusedTiresMessage`]: a completed passage's fused tire points, in parts |
//! | `deckwatch/<bridge>/fused/vehicles` | [`PassageMessage`]: one record per completed passage, after its points |
//!
//! Pixels in messages follow the crate's convention (OpenCV: the centre of
//! the top-left pixel is `(0, 0)`, so a box around the whole image spans
//! `−0.5 … W − 0.5`); world points are FE metres.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{ProtoError, Side, SyncState, Version};

/// `format` of [`TiresMessage`].
pub const TIRES_FORMAT: &str = "deckwatch-tires";
/// The version of [`TiresMessage`] this build writes and reads.
pub const TIRES_VERSION: Version = Version::new(1, 3);

/// `deckwatch/<bridge>/cam/<camera>/tires`.
pub fn tires_key(bridge: &str, camera: &str) -> String {
    format!("deckwatch/{bridge}/cam/{camera}/tires")
}

/// `deckwatch/<bridge>/cam/<camera>/status`.
pub fn status_key(bridge: &str, camera: &str) -> String {
    format!("deckwatch/{bridge}/cam/{camera}/status")
}

/// `deckwatch/<bridge>/cam/<camera>/ack`.
pub fn ack_key(bridge: &str, camera: &str) -> String {
    format!("deckwatch/{bridge}/cam/{camera}/ack")
}

/// `deckwatch/<bridge>/cam/*/tires`: every camera's tire messages.
pub fn all_tires_key(bridge: &str) -> String {
    format!("deckwatch/{bridge}/cam/*/tires")
}

/// `deckwatch/<bridge>/fused/tires`.
pub fn fused_tires_key(bridge: &str) -> String {
    format!("deckwatch/{bridge}/fused/tires")
}

/// `deckwatch/<bridge>/fused/vehicles`.
pub fn fused_vehicles_key(bridge: &str) -> String {
    format!("deckwatch/{bridge}/fused/vehicles")
}

/// How far a frame's pixel→deck mapping can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MappingState {
    Good,
    Degraded,
    Lost,
}

/// The frame's deck mapping, in brief.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MappingInfo {
    pub state: MappingState,
    /// Landmarks the fit used.
    pub landmarks: u32,
    /// RMS reprojection residual of the fit, pixels.
    pub rms_px: Option<f64>,
    /// Frames the mapping has been held for (0: fitted in this frame).
    pub held_frames: u64,
}

/// A deck point with its covariance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorldPoint {
    /// FE coordinates, metres.
    pub x: f64,
    pub y: f64,
    /// Covariance of (x, y), m².
    pub cov: [[f64; 2]; 2],
}

/// One tire of a vehicle in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TireObservation {
    /// Tire track within its vehicle (stable across frames).
    pub tire: u32,
    /// Axle, 0 = front in the direction of travel.
    pub axle: u32,
    pub side: Side,
    /// Detection confidence of the tire.
    pub confidence: f32,
    /// Contact point, pixels.
    pub pixel: [f64; 2],
    /// The contact point on the deck, when the frame has a mapping.
    pub world: Option<WorldPoint>,
    /// When the contact point's row was exposed: GPS (UTC) ns, the frame's
    /// `gps_ns` plus the row's offset under a rolling shutter (added in
    /// 1.3; see [`crate::camera::Sensor`]). Absent (1.0–1.2): `gps_ns`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_ns: Option<i64>,
}

/// How far (ns) after its frame's `gps_ns` a tire's own `time_ns` may be:
/// the longest readout a camera config admits
/// ([`crate::camera::MAX_READOUT_MS`]).
pub const MAX_ROW_OFFSET_NS: i64 = crate::camera::MAX_READOUT_MS as i64 * 1_000_000;

impl TireObservation {
    /// When this tire was seen: its own `time_ns`, else its frame's.
    pub fn time_ns(&self, frame_gps_ns: i64) -> i64 {
        self.time_ns.unwrap_or(frame_gps_ns)
    }
}

/// One tracked vehicle in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleObservation {
    /// Track id, unique per camera and run.
    pub track: u64,
    /// The detector's class name (`dump_truck`, `box_truck`, `car`, …).
    pub class: String,
    pub confidence: f32,
    /// Box `[x1, y1, x2, y2]`, pixels.
    pub bbox: [f32; 4],
    pub tires: Vec<TireObservation>,
}

/// Milliseconds spent in each stage of the frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimings {
    pub mapping: f64,
    pub preprocess: f64,
    pub vehicle_model: f64,
    pub nms: f64,
    pub tracking: f64,
    pub tire_model: f64,
    pub masks: f64,
    pub contact: f64,
    pub world: f64,
}

/// What one camera saw in one frame: the `…/tires` message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiresMessage {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub camera: String,
    /// Frame number in the camera's stream.
    pub frame: u64,
    /// Capture time on the camera's own clock, ns.
    pub capture_ns: i64,
    /// GPS time of the frame (UTC ns): when its first row was exposed
    /// (every row, with a global shutter); its clock state and uncertainty.
    pub gps_ns: i64,
    pub sync: SyncState,
    pub gps_sigma_ns: u64,
    pub mapping: MappingInfo,
    pub vehicles: Vec<VehicleObservation>,
    /// The models were not run: nothing moved on the deck and no vehicle
    /// was tracked (added in 1.1).
    #[serde(default)]
    pub static_deck: bool,
    pub timings_ms: StageTimings,
    /// The message's place in its camera's stream (added in 1.2): a time
    /// in Unix seconds in the high 32 bits — a replay's recording start
    /// (GPS), a live node's own start — and the frame number (replay) or
    /// the messages counted (live) in the low; never reused for another
    /// message of the camera, the same for a replay started again. The aggregator acknowledges by it ([`AckMessage`]) and drops
    /// a message whose (camera, seq) it already holds. Absent (1.0, 1.1):
    /// the frame number ([`TiresMessage::sequence`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seq: Option<u64>,
    /// The camera's last message: its recording ends here, nothing more
    /// will come (added in 1.2). The aggregator stops waiting for it.
    #[serde(default)]
    pub end_of_stream: bool,
}

/// The envelope every message starts with.
#[derive(Deserialize)]
struct Header {
    format: String,
    version: String,
}

impl TiresMessage {
    /// An empty message of the current version for a frame.
    pub fn new(bridge: &str, camera: &str, frame: u64, mapping: MappingInfo) -> Self {
        Self {
            format: TIRES_FORMAT.into(),
            version: TIRES_VERSION.to_string(),
            bridge: bridge.into(),
            camera: camera.into(),
            frame,
            capture_ns: 0,
            gps_ns: 0,
            sync: SyncState::Unsynced,
            gps_sigma_ns: 0,
            mapping,
            vehicles: Vec::new(),
            static_deck: false,
            timings_ms: StageTimings::default(),
            seq: Some(frame),
            end_of_stream: false,
        }
    }

    /// [`TiresMessage::seq`], or the frame number where a 1.0/1.1 sender
    /// gave none.
    pub fn sequence(&self) -> u64 {
        self.seq.unwrap_or(self.frame)
    }

    /// The message as JSON bytes.
    pub fn encode(&self) -> Vec<u8> {
        // Serialising plain data to a Vec cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Reads a message that arrived on `key` (named in errors).
    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, ProtoError> {
        decode_versioned(key, bytes, TIRES_FORMAT, TIRES_VERSION)
    }
}

/// Decodes a message of `format` whose major version is `version`'s.
fn decode_versioned<T: for<'de> Deserialize<'de>>(
    key: &str,
    bytes: &[u8],
    format: &str,
    version: Version,
) -> Result<T, ProtoError> {
    let path = Path::new(key);
    let parse = |e: serde_json::Error| ProtoError::Parse {
        path: path.to_path_buf(),
        message: format!("not a {format} message: {e}"),
    };
    let h: Header = serde_json::from_slice(bytes).map_err(parse)?;
    Version::check(path, format, &h.format, &h.version, version)?;
    serde_json::from_slice(bytes).map_err(parse)
}

/// `format` of [`AckMessage`].
pub const ACK_FORMAT: &str = "deckwatch-ack";
/// The version of [`AckMessage`] this build writes and reads.
pub const ACK_VERSION: Version = Version::new(1, 0);

/// The aggregator's acknowledgement to one camera
/// (`deckwatch/<bridge>/cam/<camera>/ack`): every [`TiresMessage::seq`]
/// of the camera it has durably merged (journaled; after a restart it
/// still has them). Cumulative and idempotent: each one lists all, so a
/// lost one costs nothing; the node drops what is listed from its spool
/// and sends the rest again.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AckMessage {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub camera: String,
    pub merged: SeqRanges,
}

impl AckMessage {
    pub fn new(bridge: &str, camera: &str, merged: SeqRanges) -> Self {
        Self {
            format: ACK_FORMAT.into(),
            version: ACK_VERSION.to_string(),
            bridge: bridge.into(),
            camera: camera.into(),
            merged,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Reads an ack that arrived on `key`; its ranges must be ordered,
    /// disjoint and not adjacent (as [`SeqRanges`] writes them).
    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, ProtoError> {
        let m: Self = decode_versioned(key, bytes, ACK_FORMAT, ACK_VERSION)?;
        if !m.merged.is_canonical() {
            return Err(ProtoError::Parse {
                path: Path::new(key).to_path_buf(),
                message: "`merged`: ranges not ordered, disjoint, each first ≤ last".into(),
            });
        }
        Ok(m)
    }
}

/// A set of sequence numbers as ordered, disjoint, non-adjacent inclusive
/// ranges `[first, last]`: a camera's messages are numbered in order, so
/// the set stays a range or a few whatever its size.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct SeqRanges(Vec<[u64; 2]>);

impl SeqRanges {
    pub fn contains(&self, seq: u64) -> bool {
        let i = self.0.partition_point(|r| r[1] < seq);
        self.0.get(i).is_some_and(|r| r[0] <= seq)
    }

    /// Adds `seq`; false if it was there already.
    pub fn insert(&mut self, seq: u64) -> bool {
        let i = self.0.partition_point(|r| r[1] < seq);
        if self.0.get(i).is_some_and(|r| r[0] <= seq) {
            return false;
        }
        let joins_left = i > 0 && self.0[i - 1][1] + 1 == seq;
        let joins_right = self.0.get(i).is_some_and(|r| r[0] == seq + 1);
        match (joins_left, joins_right) {
            (true, true) => {
                self.0[i - 1][1] = self.0[i][1];
                self.0.remove(i);
            }
            (true, false) => self.0[i - 1][1] = seq,
            (false, true) => self.0[i][0] = seq,
            (false, false) => self.0.insert(i, [seq, seq]),
        }
        true
    }

    /// How many numbers the set holds.
    pub fn len(&self) -> u64 {
        self.0.iter().map(|r| r[1] - r[0] + 1).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The ranges, in order.
    pub fn ranges(&self) -> &[[u64; 2]] {
        &self.0
    }

    fn is_canonical(&self) -> bool {
        self.0.iter().all(|r| r[0] <= r[1])
            && self
                .0
                .windows(2)
                .all(|w| w[0][1].checked_add(1).is_some_and(|n| n < w[1][0]))
    }
}

/// `format` of [`StatusMessage`].
pub const STATUS_FORMAT: &str = "deckwatch-status";
/// The version of [`StatusMessage`] this build writes and reads.
pub const STATUS_VERSION: Version = Version::new(1, 1);

/// A node's periodic health report (`deckwatch/<bridge>/cam/<camera>/status`),
/// covering the period since the previous one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusMessage {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub camera: String,
    /// `live`, `replay` or `record`.
    pub mode: String,
    /// GPS time of the report (host clock through the clock model).
    pub gps_ns: i64,
    pub sync: SyncState,
    /// GPS time minus host clock, ns, when known.
    pub clock_offset_ns: Option<f64>,
    pub uptime_s: f64,
    /// Totals since start.
    pub frames_in: u64,
    pub frames_out: u64,
    /// Frames the live queue dropped (newest wins).
    pub frames_dropped: u64,
    /// Frames whose inference was skipped because nothing moved on the deck.
    pub frames_static: u64,
    /// Frames a damaged recording or a camera error made the source skip,
    /// and frames its index has that its video lacks (added in 1.1).
    #[serde(default)]
    pub frames_skipped: u64,
    #[serde(default)]
    pub frames_missing: u64,
    /// Messages held until acknowledged, and dropped from that backlog (by
    /// its size or age).
    pub publish_backlog: u64,
    pub publish_dropped: u64,
    /// Messages sent again for want of an acknowledgement (added in 1.1).
    #[serde(default)]
    pub publish_resent: u64,
    /// Over the period.
    pub fps_in: f64,
    pub fps_out: f64,
    pub queue_depth: u64,
    /// Mean stage times of the period's processed frames.
    pub timings_ms: StageTimings,
    /// The last frame's mapping.
    pub mapping: Option<MappingInfo>,
    pub vehicles_in_view: u32,
}

impl StatusMessage {
    pub fn new(bridge: &str, camera: &str, mode: &str) -> Self {
        Self {
            format: STATUS_FORMAT.into(),
            version: STATUS_VERSION.to_string(),
            bridge: bridge.into(),
            camera: camera.into(),
            mode: mode.into(),
            gps_ns: 0,
            sync: SyncState::Unsynced,
            clock_offset_ns: None,
            uptime_s: 0.0,
            frames_in: 0,
            frames_out: 0,
            frames_dropped: 0,
            frames_static: 0,
            frames_skipped: 0,
            frames_missing: 0,
            publish_backlog: 0,
            publish_dropped: 0,
            publish_resent: 0,
            fps_in: 0.0,
            fps_out: 0.0,
            queue_depth: 0,
            timings_ms: StageTimings::default(),
            mapping: None,
            vehicles_in_view: 0,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, ProtoError> {
        decode_versioned(key, bytes, STATUS_FORMAT, STATUS_VERSION)
    }
}

/// `format` of [`FusedTiresMessage`].
pub const FUSED_TIRES_FORMAT: &str = "deckwatch-fused-tires";
/// The version of [`FusedTiresMessage`] this build writes and reads.
pub const FUSED_TIRES_VERSION: Version = Version::new(1, 0);

/// One fused tire point of a vehicle (the long table's line without the
/// vehicle's columns).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FusedPoint {
    pub time_ns: i64,
    /// From 0 at the front, in the direction of travel.
    pub axle: u32,
    pub side: Side,
    pub x: f64,
    pub y: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
}

impl From<&crate::fused::FusedRecord> for FusedPoint {
    /// The long table's line without its vehicle columns.
    fn from(r: &crate::fused::FusedRecord) -> Self {
        Self {
            time_ns: r.time_ns,
            axle: r.axle,
            side: r.side,
            x: r.x,
            y: r.y,
            sigma_x: r.sigma_x,
            sigma_y: r.sigma_y,
        }
    }
}

/// A completed passage's fused tire points (`deckwatch/<bridge>/fused/tires`),
/// in time order, in parts of at most [`FusedTiresMessage::MAX_POINTS`]
/// points (`part` from 0 to `parts − 1`), published before the passage's
/// [`PassageMessage`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FusedTiresMessage {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub vehicle: u64,
    pub class: String,
    pub part: u32,
    pub parts: u32,
    pub points: Vec<FusedPoint>,
}

impl FusedTiresMessage {
    /// Points per message: a minute-long passage of a tri-axle truck at
    /// 30 per second is 11 parts of about 90 kB.
    pub const MAX_POINTS: usize = 1000;

    /// A passage's points split into messages.
    pub fn split(bridge: &str, vehicle: u64, class: &str, points: &[FusedPoint]) -> Vec<Self> {
        let chunks: Vec<&[FusedPoint]> = if points.is_empty() {
            vec![&[]]
        } else {
            points.chunks(Self::MAX_POINTS).collect()
        };
        let parts = chunks.len() as u32;
        chunks
            .into_iter()
            .enumerate()
            .map(|(i, c)| Self {
                format: FUSED_TIRES_FORMAT.into(),
                version: FUSED_TIRES_VERSION.to_string(),
                bridge: bridge.into(),
                vehicle,
                class: class.into(),
                part: i as u32,
                parts,
                points: c.to_vec(),
            })
            .collect()
    }

    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, ProtoError> {
        decode_versioned(key, bytes, FUSED_TIRES_FORMAT, FUSED_TIRES_VERSION)
    }
}

/// `format` of [`PassageMessage`].
pub const PASSAGE_FORMAT: &str = "deckwatch-passage";
/// The version of [`PassageMessage`] this build writes and reads.
pub const PASSAGE_VERSION: Version = Version::new(1, 0);

/// The vehicle's speed at a time of its passage.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpeedSample {
    pub time_ns: i64,
    pub speed_m_s: f64,
}

/// One completed passage (`deckwatch/<bridge>/fused/vehicles`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PassageMessage {
    pub format: String,
    pub version: String,
    pub bridge: String,
    pub vehicle: u64,
    pub class: String,
    /// `E` (towards +X) or `W`.
    pub direction: String,
    /// Lane at entry and exit: `N` (Y > 0), `S`, or `C` (astride the
    /// centre line); and the vehicle's mean Y at entry and exit (m);
    /// `null` where no point tells.
    pub lane_entry: Option<String>,
    pub lane_exit: Option<String>,
    pub y_entry_m: Option<f64>,
    pub y_exit_m: Option<f64>,
    /// GPS time of the first and last fused point.
    pub entry_ns: i64,
    pub exit_ns: i64,
    /// Mean speed over the passage, and sampled every half second.
    pub speed_m_s: f64,
    pub speed_profile: Vec<SpeedSample>,
    pub axles: u32,
    /// Distance from each axle to the next, front to rear (m); `null`
    /// where the two were never seen at the same time.
    pub axle_spacing_m: Vec<Option<f64>>,
    /// Cameras whose observations went into it.
    pub cameras: Vec<String>,
    /// Fused points written for it.
    pub points: u64,
}

impl PassageMessage {
    pub fn encode(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn decode(key: &str, bytes: &[u8]) -> Result<Self, ProtoError> {
        decode_versioned(key, bytes, PASSAGE_FORMAT, PASSAGE_VERSION)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> TiresMessage {
        let mut m = TiresMessage::new(
            "b1",
            "04",
            17,
            MappingInfo {
                state: MappingState::Good,
                landmarks: 40,
                rms_px: Some(0.11),
                held_frames: 0,
            },
        );
        m.vehicles.push(VehicleObservation {
            track: 3,
            class: "dump_truck".into(),
            confidence: 0.91,
            bbox: [100.0, 200.0, 400.0, 330.0],
            tires: vec![TireObservation {
                tire: 0,
                axle: 0,
                side: Side::N,
                confidence: 0.8,
                pixel: [310.2, 325.7],
                time_ns: None,
                world: Some(WorldPoint {
                    x: 12.5,
                    y: 1.38,
                    cov: [[1e-4, 0.0], [0.0, 2e-4]],
                }),
            }],
        });
        m
    }

    #[test]
    fn status_round_trips_and_is_not_a_tires_message() {
        let mut s = StatusMessage::new("b1", "04", "live");
        s.frames_in = 300;
        s.clock_offset_ns = Some(-1234.5);
        s.timings_ms.vehicle_model = 17.25;
        let bytes = s.encode();
        assert_eq!(StatusMessage::decode("k", &bytes).unwrap(), s);
        let e = TiresMessage::decode("k", &bytes).unwrap_err();
        assert!(e.to_string().contains("deckwatch-status"), "{e}");
    }

    #[test]
    fn round_trips_through_json() {
        let m = sample();
        let bytes = m.encode();
        assert!(std::str::from_utf8(&bytes)
            .unwrap()
            .starts_with("{\"format\":\"deckwatch-tires\""));
        assert_eq!(TiresMessage::decode("k", &bytes).unwrap(), m);
        assert_eq!(tires_key("b1", "04"), "deckwatch/b1/cam/04/tires");
    }

    #[test]
    fn later_minors_are_read_and_other_majors_refused() {
        let mut v: serde_json::Value = serde_json::from_slice(&sample().encode()).unwrap();
        v["version"] = "1.3".into();
        v["added_in_1_3"] = 42.into();
        let bytes = serde_json::to_vec(&v).unwrap();
        assert_eq!(TiresMessage::decode("k", &bytes).unwrap().frame, 17);
        v["version"] = "2.0".into();
        let e = TiresMessage::decode(
            "deckwatch/b1/cam/04/tires",
            &serde_json::to_vec(&v).unwrap(),
        )
        .unwrap_err();
        assert!(matches!(e, ProtoError::Version { .. }), "{e}");
        assert!(e.to_string().contains("deckwatch/b1/cam/04/tires"), "{e}");
    }

    #[test]
    fn garbage_is_an_error_naming_the_key() {
        for bytes in [
            &b"\xff\x00"[..],
            b"{}",
            b"{\"format\":\"deckwatch-tires\",\"version\":\"1.0\"}",
        ] {
            let e = TiresMessage::decode("deckwatch/b1/cam/07/tires", bytes).unwrap_err();
            assert!(e.to_string().contains("cam/07"), "{e}");
        }
        let mut v: serde_json::Value = serde_json::from_slice(&sample().encode()).unwrap();
        v["format"] = "deckwatch-status".into();
        let e = TiresMessage::decode("k", &serde_json::to_vec(&v).unwrap()).unwrap_err();
        assert!(e.to_string().contains("format"), "{e}");
    }

    #[test]
    fn fused_messages_round_trip_in_parts() {
        let pts: Vec<FusedPoint> = (0..2500)
            .map(|i| FusedPoint {
                time_ns: i * 33_333_333,
                axle: (i % 3) as u32,
                side: if i % 2 == 0 { Side::N } else { Side::S },
                x: 0.1 * i as f64,
                y: -1.2,
                sigma_x: 0.02,
                sigma_y: 0.03,
            })
            .collect();
        let msgs = FusedTiresMessage::split("b1", 7, "dump_truck", &pts);
        assert_eq!(msgs.len(), 3);
        assert!(msgs.iter().all(|m| m.parts == 3));
        let mut back = Vec::new();
        for m in &msgs {
            let d = FusedTiresMessage::decode("k", &m.encode()).unwrap();
            assert_eq!(&d, m);
            back.extend(d.points);
        }
        assert_eq!(back, pts);
        assert_eq!(FusedTiresMessage::split("b1", 7, "car", &[]).len(), 1);
        let p = PassageMessage {
            format: PASSAGE_FORMAT.into(),
            version: PASSAGE_VERSION.to_string(),
            bridge: "b1".into(),
            vehicle: 7,
            class: "dump_truck".into(),
            direction: "E".into(),
            lane_entry: Some("C".into()),
            lane_exit: None,
            y_entry_m: Some(0.01),
            y_exit_m: None,
            entry_ns: 1,
            exit_ns: 2,
            speed_m_s: 22.2,
            speed_profile: vec![SpeedSample {
                time_ns: 1,
                speed_m_s: 22.2,
            }],
            axles: 3,
            axle_spacing_m: vec![Some(3.6), None],
            cameras: vec!["cam04".into()],
            points: 2500,
        };
        assert_eq!(PassageMessage::decode("k", &p.encode()).unwrap(), p);
        let e = PassageMessage::decode("k", &msgs[0].encode()).unwrap_err();
        assert!(e.to_string().contains("deckwatch-passage"), "{e}");
    }

    #[test]
    fn a_message_without_seq_is_numbered_by_its_frame() {
        let m = sample();
        assert_eq!((m.seq, m.sequence()), (Some(17), 17));
        let old = String::from_utf8(m.encode())
            .unwrap()
            .replace(
                &format!("\"version\":\"{TIRES_VERSION}\""),
                "\"version\":\"1.1\"",
            )
            .replace(",\"seq\":17", "");
        let d = TiresMessage::decode("k", old.as_bytes()).unwrap();
        assert_eq!((d.seq, d.sequence(), d.end_of_stream), (None, 17, false));
    }

    #[test]
    fn a_tire_without_its_own_time_is_at_its_frames() {
        let mut m = sample();
        let tire = &mut m.vehicles[0].tires[0];
        tire.time_ns = Some(m.gps_ns + 12_345);
        let text = String::from_utf8(m.encode()).unwrap();
        assert!(
            text.contains(&format!("\"time_ns\":{}", m.gps_ns + 12_345)),
            "{text}"
        );
        let d = TiresMessage::decode("k", text.as_bytes()).unwrap();
        assert_eq!(d.vehicles[0].tires[0].time_ns(d.gps_ns), m.gps_ns + 12_345);
        // A 1.2 message has none: the frame's time.
        let old = text
            .replace(
                &format!("\"version\":\"{TIRES_VERSION}\""),
                "\"version\":\"1.2\"",
            )
            .replace(&format!(",\"time_ns\":{}", m.gps_ns + 12_345), "");
        let d = TiresMessage::decode("k", old.as_bytes()).unwrap();
        assert_eq!(d.vehicles[0].tires[0].time_ns, None);
        assert_eq!(d.vehicles[0].tires[0].time_ns(d.gps_ns), d.gps_ns);
    }

    #[test]
    fn seq_ranges_merge_neighbours_and_acks_refuse_disorder() {
        let mut r = SeqRanges::default();
        for s in [5, 7, 6, 1, 2, 9] {
            assert!(r.insert(s));
        }
        assert!(!r.insert(6));
        assert_eq!(r.ranges(), &[[1, 2], [5, 7], [9, 9]]);
        assert_eq!(r.len(), 6);
        assert!(r.contains(5) && r.contains(9) && !r.contains(3) && !r.contains(8));
        r.insert(8);
        assert_eq!(r.ranges(), &[[1, 2], [5, 9]]);
        let ack = AckMessage::new("b", "cam04", r.clone());
        let back = AckMessage::decode("k", &ack.encode()).unwrap();
        assert_eq!(back.merged, r);
        for bad in ["[[5,9],[1,2]]", "[[1,5],[6,9]]", "[[3,2]]"] {
            let text = format!(
                "{{\"format\":\"deckwatch-ack\",\"version\":\"1.0\",\"bridge\":\"b\",\"camera\":\"c\",\"merged\":{bad}}}"
            );
            let e = AckMessage::decode("deckwatch/b/cam/c/ack", text.as_bytes()).unwrap_err();
            assert!(e.to_string().contains("merged"), "{bad}: {e}");
        }
    }
}
