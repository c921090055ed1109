//! The aggregator's chain (check → align → merge → smooth) fed an
//! arbitrary sequence of camera messages and polls.
//!
//! The sequence is built from the input by `arbitrary`: messages that
//! look valid (the right format and version, keys and cameras of the
//! config) but carry arbitrary numbers — extreme times, coordinates,
//! covariances, many vehicles and tires — serialised with serde_json;
//! raw bytes; a message sent again; polls. Arrival times only go forward
//! (they are the aggregator's own clock); everything in a message is the
//! sender's and arbitrary. The settings are drawn from a few values each
//! and read through the config loader, so only settings it accepts run.
//!
//! Invariants: no panic (arithmetic overflow included: the fuzz build
//! checks it), no hang, memory bounded: at most `MAX_OPS` operations,
//! `MAX_VEHICLES` vehicles of `MAX_TIRES` tires a message.
#![no_main]

use arbitrary::{Arbitrary, Unstructured};
use deckwatch_proto::message::{
    tires_key, MappingInfo, MappingState, StageTimings, TireObservation, TiresMessage,
    VehicleObservation, WorldPoint,
};
use deckwatch_proto::{Side, SyncState};
use libfuzzer_sys::fuzz_target;

const MAX_OPS: usize = 2000;
const MAX_VEHICLES: usize = 8;
const MAX_TIRES: usize = 16;

/// One frame at 30 fps, ns.
const FRAME: i64 = 33_333_333;
/// 2026-06-01 UTC, ns: where GPS times start.
const T0: i64 = 1_780_315_200_000_000_000;

const CAMERAS: [&str; 6] = ["cam01", "cam02", "cam03", "cam04", "cam05", "cam06"];

/// A number: mostly of the size of the deck (cm steps), sometimes any f64.
#[derive(Debug, Clone, Copy, Arbitrary)]
enum Num {
    Centi(i16),
    Raw(f64),
}

impl Num {
    fn get(self) -> f64 {
        match self {
            Num::Centi(c) => f64::from(c) / 100.0,
            Num::Raw(v) => v,
        }
    }
}

/// A variance: mostly a plausible one (0.01 mm² … 6.5 m²), sometimes any.
#[derive(Debug, Clone, Copy, Arbitrary)]
enum Var {
    Scaled(u16),
    Raw(f64),
}

impl Var {
    fn get(self) -> f64 {
        match self {
            Var::Scaled(v) => f64::from(v) * 1e-4,
            Var::Raw(v) => v,
        }
    }
}

/// A GPS time: frames after the previous message's, or any i64.
#[derive(Debug, Clone, Copy, Arbitrary)]
enum Time {
    Frames(i8),
    Raw(i64),
}

#[derive(Debug, Arbitrary)]
struct Tire {
    tire: u8,
    axle: u8,
    north: bool,
    confidence: u8,
    pixel: [Num; 2],
    world: Option<(Num, Num, [Var; 3])>,
    /// The tire's own time after its frame's (ns; negative ones are refused).
    row_ns: Option<i32>,
}

#[derive(Debug, Arbitrary)]
struct Vehicle {
    track: u8,
    class: u8,
    confidence: u8,
    tires: Vec<Tire>,
}

#[derive(Debug, Arbitrary)]
struct Msg {
    camera: u8,
    /// The key: the message's own camera's, or another's.
    key: Option<u8>,
    frame: Option<u64>,
    seq: Option<u64>,
    gps: Time,
    capture_ns: i64,
    sync: u8,
    gps_sigma_ns: u32,
    mapping: u8,
    rms_px: Option<Num>,
    vehicles: Vec<Vehicle>,
    static_deck: bool,
    end_of_stream: bool,
    /// The version: the current one, or another minor or major.
    version: u8,
    recorded: bool,
}

#[derive(Debug, Arbitrary)]
enum Op {
    Message(Msg),
    /// Bytes on a camera's key.
    Raw {
        camera: u8,
        bytes: Vec<u8>,
    },
    /// The message before, sent again.
    Again,
    /// The clock goes on by this many ms, and polls.
    Poll {
        after_ms: u16,
    },
    /// The clock jumps by this many seconds.
    Wait {
        s: u16,
    },
    /// A camera's next `frames` frames of a tri-axle truck (as the
    /// testkit scripts them): front at `x0` m moving at `v` m/s, lane
    /// centre `y` dm, an error of ±`noise` cm; the frames a plausible
    /// message stream, so that passages complete.
    Truck {
        camera: u8,
        track: u8,
        x0: i16,
        v: i8,
        y: i8,
        frames: u8,
        noise: u8,
    },
}

/// Settings: indices into a few values the config loader accepts.
#[derive(Debug, Arbitrary)]
struct Settings {
    cameras: u8,
    lateness: u8,
    down_after: u8,
    period: u8,
    idle: u8,
    min_slot_hits: u8,
    min_passage: u8,
    smooth: u8,
    max_gap: u8,
}

fn pick<T: Copy>(xs: &[T], i: u8) -> T {
    xs[usize::from(i) % xs.len()]
}

impl Settings {
    fn toml(&self) -> String {
        let cams: Vec<String> = CAMERAS
            .iter()
            .enumerate()
            .filter(|(i, _)| *i == 0 || self.cameras & (1 << i) != 0)
            .map(|(_, c)| format!("\"{c}\""))
            .collect();
        let (enabled, rigid) = pick(&[(true, true), (true, false), (false, true)], self.smooth);
        format!(
            "[aggregator]\nbridge = \"b\"\ncameras = [{}]\nout = \"out\"\n\
             [align]\nlateness_s = {}\ndown_after_s = {}\n\
             [merge]\nperiod_s = {}\nidle_s = {}\nmin_slot_hits = {}\nmin_passage_s = {}\n\
             [smooth]\nenabled = {enabled}\nrigid = {rigid}\nmax_gap_s = {}\n",
            cams.join(", "),
            pick(&[0.1, 0.0, 1.0, 60.0], self.lateness),
            pick(&[60.0, 0.5, 5.0], self.down_after),
            pick(&[0.0333333333, 0.1, 0.0166666667, 1.0], self.period),
            pick(&[2.0, 0.2, 30.0], self.idle),
            pick(&[3, 0, 1, 10], self.min_slot_hits),
            pick(&[0.5, 0.0, 5.0], self.min_passage),
            pick(&[0.5, 0.0, 3.0], self.max_gap),
        )
    }
}

const CLASSES: [&str; 5] = ["dump_truck", "box_truck", "car", "Truck!", ""];
const VERSIONS: [&str; 5] = ["1.2", "1.0", "1.9", "2.0", "x"];

fn camera(i: u8) -> &'static str {
    // One name in eight is of no configured camera.
    if i % 8 == 7 {
        "cam99"
    } else {
        CAMERAS[usize::from(i) % CAMERAS.len()]
    }
}

fn build(m: Msg, gps_ns: i64) -> (String, TiresMessage, bool) {
    let cam = camera(m.camera);
    let mapping = MappingInfo {
        state: pick(
            &[
                MappingState::Good,
                MappingState::Degraded,
                MappingState::Lost,
            ],
            m.mapping,
        ),
        landmarks: 8,
        rms_px: m.rms_px.map(Num::get),
        held_frames: 0,
    };
    let frame = m.frame.unwrap_or(0);
    let mut t = TiresMessage::new("b", cam, frame, mapping);
    t.version = VERSIONS[usize::from(m.version) % VERSIONS.len()].into();
    t.seq = m.seq;
    t.capture_ns = m.capture_ns;
    t.gps_ns = gps_ns;
    t.sync = if m.sync % 4 == 0 {
        SyncState::ALL[usize::from(m.sync / 4) % SyncState::ALL.len()]
    } else {
        SyncState::Locked
    };
    t.gps_sigma_ns = u64::from(m.gps_sigma_ns);
    t.static_deck = m.static_deck;
    t.end_of_stream = m.end_of_stream;
    t.timings_ms = StageTimings::default();
    for v in m.vehicles.into_iter().take(MAX_VEHICLES) {
        t.vehicles.push(VehicleObservation {
            track: u64::from(v.track),
            class: CLASSES[usize::from(v.class) % CLASSES.len()].into(),
            confidence: f32::from(v.confidence) / 200.0,
            bbox: [0.0, 0.0, 100.0, 50.0],
            tires: v
                .tires
                .into_iter()
                .take(MAX_TIRES)
                .map(|x| TireObservation {
                    tire: u32::from(x.tire),
                    axle: u32::from(x.axle % 8),
                    side: if x.north { Side::N } else { Side::S },
                    confidence: f32::from(x.confidence) / 200.0,
                    pixel: [x.pixel[0].get(), x.pixel[1].get()],
                    time_ns: x.row_ns.map(|r| gps_ns.saturating_add(i64::from(r))),
                    world: x.world.map(|(wx, wy, [a, b, d])| WorldPoint {
                        x: wx.get(),
                        y: wy.get(),
                        cov: [[a.get(), b.get()], [b.get(), d.get()]],
                    }),
                })
                .collect(),
        });
    }
    let key_cam = m.key.map_or(cam, camera);
    (tires_key("b", key_cam), t, m.recorded)
}

/// A camera's message of one truck at GPS time `gps_ns` (frame 0 at
/// [`T0`]): the six tires of axles 0, 3.6 and 4.9 m behind the front.
fn truck(cam: &str, track: u64, gps_ns: i64, (x0, v, y): (i16, i8, i8), noise: u8) -> TiresMessage {
    let frame = gps_ns.saturating_sub(T0) / FRAME;
    let info = MappingInfo {
        state: MappingState::Good,
        landmarks: 8,
        rms_px: Some(0.1),
        held_frames: 0,
    };
    let mut m = TiresMessage::new("b", cam, u64::try_from(frame).unwrap_or(0), info);
    m.gps_ns = gps_ns;
    m.sync = SyncState::Locked;
    m.gps_sigma_ns = 1_000;
    let t = gps_ns.saturating_sub(T0) as f64 * 1e-9;
    let (v, y) = (f64::from(v), f64::from(y) / 10.0);
    let front = f64::from(x0) + v * t;
    let e = f64::from(noise) / 100.0 * if frame % 2 == 0 { 1.0 } else { -1.0 };
    let mut tires = Vec::new();
    for (axle, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
        for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
            tires.push(TireObservation {
                tire: tires.len() as u32,
                axle,
                side,
                confidence: 0.9,
                pixel: [0.0, 0.0],
                time_ns: Some(gps_ns),
                world: Some(WorldPoint {
                    x: front - v.signum() * off + e,
                    y: y + dy - e,
                    cov: [[0.0004, 0.0], [0.0, 0.0004]],
                }),
            });
        }
    }
    m.vehicles.push(VehicleObservation {
        track,
        class: "dump_truck".into(),
        confidence: 0.9,
        bbox: [0.0; 4],
        tires,
    });
    m
}

fn run(data: &[u8]) -> arbitrary::Result<()> {
    let mut u = Unstructured::new(data);
    let settings = Settings::arbitrary(&mut u)?;
    let cfg = deckwatch_fuzz::aggregator_config(&settings.toml())
        .unwrap_or_else(|e| panic!("the settings drawn are refused: {e}\n{}", settings.toml()));
    let mut chain = deckwatch_fuzz::chain_of(&cfg);
    let mut now: i64 = 0;
    let mut gps: i64 = T0;
    let mut last: Option<(String, Vec<u8>)> = None;
    let mut ops = 0;
    while !u.is_empty() && ops < MAX_OPS {
        ops += 1;
        match Op::arbitrary(&mut u)? {
            Op::Message(m) => {
                gps = match m.gps {
                    Time::Frames(k) => gps.saturating_add(i64::from(k) * FRAME),
                    Time::Raw(t) => t,
                };
                now += 1_000_000;
                let (key, t, recorded) = build(m, gps);
                let bytes = serde_json::to_vec(&t).expect("a message serialises");
                if recorded {
                    chain.recorded("messages.jsonl:1", &bytes, now);
                } else {
                    chain.message(&key, &bytes, now);
                }
                last = Some((key, bytes));
            }
            Op::Raw { camera: c, bytes } => {
                now += 1_000_000;
                chain.message(&tires_key("b", camera(c)), &bytes, now);
            }
            Op::Again => {
                if let Some((key, bytes)) = &last {
                    now += 1_000_000;
                    chain.message(key, bytes, now);
                }
            }
            Op::Poll { after_ms } => {
                now += i64::from(after_ms) * 1_000_000;
                chain.poll(now);
            }
            Op::Wait { s } => {
                now += i64::from(s) * 1_000_000_000;
            }
            Op::Truck {
                camera: c,
                track,
                x0,
                v,
                y,
                frames,
                noise,
            } => {
                for _ in 0..frames.min(90) {
                    gps = gps.saturating_add(FRAME);
                    now += 1_000_000;
                    let t = truck(camera(c), u64::from(track), gps, (x0, v, y), noise);
                    chain.message(&tires_key("b", &t.camera), &t.encode(), now);
                    ops += 1;
                }
            }
        }
    }
    chain.poll(now);
    chain.finish();
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    let _ = run(data);
});
