//! Scripted camera messages: the tires of tri-axle trucks at constant
//! speed, as a camera on one shoulder over a stretch of deck reports them,
//! with a deterministic error pattern. For the aggregator's tests and the
//! soak, which need messages without rendering and running the nodes.

use deckwatch_proto::message::{
    MappingInfo, MappingState, TireObservation, TiresMessage, VehicleObservation, WorldPoint,
};
use deckwatch_proto::Side;

/// One frame at 30 fps (ns).
pub const FRAME: i64 = 33_333_333;

/// A tri-axle truck's tires at time t: front at x0 + v t, axles 0, 3.6,
/// 4.9 m behind it, lane centre `y`.
pub fn tires(x0: f64, v: f64, y: f64, t: i64) -> Vec<(u32, Side, f64, f64)> {
    let dir = v.signum();
    let front = x0 + v * t as f64 * 1e-9;
    let mut out = Vec::new();
    for (a, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
        for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
            out.push((a, side, front - dir * off, y + dy));
        }
    }
    out
}

/// A camera's message: it sees the tires on its side within its X range,
/// with a deterministic error pattern of ±`noise` m.
pub fn message(
    camera: &str,
    side: Side,
    range: (f64, f64),
    t: i64,
    trucks: &[(u64, f64, f64, f64)],
    noise: f64,
) -> TiresMessage {
    let mut m = TiresMessage::new(
        "b",
        camera,
        0,
        MappingInfo {
            state: MappingState::Good,
            landmarks: 8,
            rms_px: Some(0.1),
            held_frames: 0,
        },
    );
    m.gps_ns = t;
    m.gps_sigma_ns = 1_000;
    for &(track, x0, v, y) in trucks {
        let mut obs = Vec::new();
        for (i, (a, s, x, yy)) in tires(x0, v, y, t).into_iter().enumerate() {
            if s != side || !(range.0..=range.1).contains(&x) {
                continue;
            }
            let e = noise
                * if (i as i64 + t / FRAME) % 2 == 0 {
                    1.0
                } else {
                    -1.0
                };
            obs.push(TireObservation {
                tire: i as u32,
                axle: a,
                side: s,
                confidence: 0.9,
                pixel: [0.0, 0.0],
                time_ns: None,
                world: Some(WorldPoint {
                    x: x + e,
                    y: yy - e,
                    cov: [[0.0004, 0.0], [0.0, 0.0004]],
                }),
            });
        }
        if !obs.is_empty() {
            m.vehicles.push(VehicleObservation {
                track,
                class: "dump_truck".into(),
                confidence: 0.9,
                bbox: [0.0; 4],
                tires: obs,
            });
        }
    }
    m
}
