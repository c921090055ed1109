//! The aggregator's merge cost: messages per second decoded, aligned and
//! merged (smoothing and passage summaries included) for 16 cameras at
//! 30 fps, and the share of one core that needs.
//!
//! The input is synthetic but shaped like the bridge's: 8 pairs of cameras
//! along the 122 m deck (each pair's N camera sees the N tires and its S
//! camera the S tires over a 20 m stretch, neighbours overlapping by
//! about 5 m), two tri-axle trucks passing each other at 80 km/h in
//! opposite lanes, every camera publishing every frame (empty ones too),
//! each camera's clock offset by a few milliseconds from the others. The
//! messages are JSON-encoded beforehand, as they arrive over Zenoh.
//!
//! `cargo bench -p deckwatch-aggregator --bench merge` (prints medians).

// A benchmark harness: a failure should stop it loudly.
#![allow(clippy::unwrap_used)]

use std::time::Instant;

use deckwatch_aggregator::admit::AdmitParams;
use deckwatch_aggregator::align::AlignParams;
use deckwatch_aggregator::chain::Chain;
use deckwatch_aggregator::merge::MergeParams;
use deckwatch_aggregator::smooth::SmoothParams;
use deckwatch_proto::message::{
    tires_key, MappingInfo, MappingState, TireObservation, TiresMessage, VehicleObservation,
    WorldPoint,
};
use deckwatch_proto::Side;

const FPS: i64 = 30;
const FRAME_NS: i64 = 1_000_000_000 / FPS;
const SECONDS: i64 = 6;
const CAMERAS: usize = 16;
const RUNS: usize = 7;

/// A truck: front X at time 0, velocity, lane centre Y.
struct Truck {
    track: u64,
    x0: f64,
    v: f64,
    y: f64,
}

fn tires(truck: &Truck, t: i64) -> Vec<(u32, Side, f64, f64)> {
    let front = truck.x0 + truck.v * t as f64 * 1e-9;
    let dir = truck.v.signum();
    let mut out = Vec::new();
    for (axle, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
        for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
            out.push((axle, side, front - dir * off, truck.y + dy));
        }
    }
    out
}

/// Every camera's messages, in the order a loopback Zenoh would deliver
/// them (interleaved by capture time), with their keys.
fn messages() -> Vec<(String, Vec<u8>)> {
    let trucks = [
        Truck {
            track: 1,
            x0: -8.0,
            v: 22.2,
            y: -2.45,
        },
        Truck {
            track: 2,
            x0: 130.0,
            v: -22.2,
            y: 2.45,
        },
    ];
    let mut all = Vec::new();
    for frame in 0..(SECONDS * FPS) {
        for cam in 0..CAMERAS {
            let pair = cam / 2;
            let side = if cam % 2 == 0 { Side::N } else { Side::S };
            let (lo, hi) = (pair as f64 * 15.25, pair as f64 * 15.25 + 20.0);
            let t = 1_780_315_200_000_000_000 + frame * FRAME_NS + cam as i64 * 2_100_000;
            let name = format!("cam{cam:02}");
            let mut m = TiresMessage::new(
                "bench",
                &name,
                frame as u64,
                MappingInfo {
                    state: MappingState::Good,
                    landmarks: 40,
                    rms_px: Some(0.2),
                    held_frames: 0,
                },
            );
            // GPS times from 2026-06-01.
            m.gps_ns = 1_780_315_200_000_000_000 + t;
            m.capture_ns = t;
            m.gps_sigma_ns = 200;
            for truck in &trucks {
                let seen: Vec<TireObservation> = tires(truck, t - 1_780_315_200_000_000_000)
                    .into_iter()
                    .enumerate()
                    .filter(|(_, (_, s, x, _))| *s == side && (lo..hi).contains(x))
                    .map(|(i, (axle, s, x, y))| {
                        let e = 0.02
                            * if (i as i64 + frame) % 2 == 0 {
                                1.0
                            } else {
                                -1.0
                            };
                        TireObservation {
                            tire: i as u32,
                            axle,
                            side: s,
                            confidence: 0.9,
                            pixel: [640.0, 400.0],
                            time_ns: None,
                            world: Some(WorldPoint {
                                x: x + e,
                                y: y - e,
                                cov: [[4e-4, 0.0], [0.0, 4e-4]],
                            }),
                        }
                    })
                    .collect();
                if !seen.is_empty() {
                    m.vehicles.push(VehicleObservation {
                        track: truck.track,
                        class: "dump_truck".into(),
                        confidence: 0.9,
                        bbox: [100.0, 200.0, 500.0, 450.0],
                        tires: seen,
                    });
                }
            }
            all.push((tires_key("bench", &name), m.encode()));
        }
    }
    all
}

/// One pass through the chain (decode, align, merge, smooth, summaries),
/// then its finish. Returns (seconds, passages, fused points).
fn run(input: &[(String, Vec<u8>)]) -> (f64, usize, usize) {
    let start = Instant::now();
    let align = AlignParams {
        expected: (0..CAMERAS).map(|c| format!("cam{c:02}")).collect(),
        ..AlignParams::default()
    };
    let mut chain = Chain::new(
        "bench",
        AdmitParams::default(),
        align,
        MergeParams::default(),
        SmoothParams::default(),
    );
    let mut passages = Vec::new();
    for (i, (key, bytes)) in input.iter().enumerate() {
        passages.extend(chain.message(key, bytes, i as i64 * 1_000_000).passages);
    }
    passages.extend(chain.finish().passages);
    assert_eq!(chain.counts().bad_messages, 0);
    let points = passages.iter().map(|c| c.passage.records.len()).sum();
    let n = passages.len();
    std::hint::black_box(passages);
    (start.elapsed().as_secs_f64(), n, points)
}

fn main() {
    let input = messages();
    let n = input.len();
    let bytes: usize = input.iter().map(|(_, b)| b.len()).sum();
    let mut secs = Vec::new();
    let mut shape = (0, 0);
    for _ in 0..RUNS {
        let (s, p, pts) = run(&input);
        secs.push(s);
        shape = (p, pts);
    }
    secs.sort_by(f64::total_cmp);
    let median = secs[RUNS / 2];
    let rate = n as f64 / median;
    let needed = (CAMERAS as i64 * FPS) as f64;
    println!(
        "merge: {n} messages ({} cameras × {} s at {FPS} fps, {:.1} MB JSON), {} passages, {} fused points",
        CAMERAS,
        SECONDS,
        bytes as f64 / 1e6,
        shape.0,
        shape.1
    );
    println!(
        "median of {RUNS}: {:.1} ms, {:.0} messages/s; 16 cameras at 30 fps ({needed:.0} messages/s) need {:.1} % of one core",
        median * 1e3,
        rate,
        100.0 * needed / rate
    );
    println!(
        "runs (ms): {:?}",
        secs.iter().map(|s| (s * 1e3).round()).collect::<Vec<_>>()
    );
}
