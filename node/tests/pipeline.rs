#![allow(clippy::unwrap_used)]

//! The per-frame pipeline on the virtual test bridge: `t07` camera 4
//! (rendered with sway, H.264-encoded and decoded) through mapping, the
//! vehicle model, Deep SORT, the tire model, contact points and the deck
//! mapping, scored against the simulator's truth. Needs the ONNX Runtime
//! library (see `inference.rs`).

mod common;

use common::{percentile, tire_model, vehicle_model, DecodedStream};
use deckwatch_node::detect::yolo::Rgb;
use deckwatch_node::pipeline::{Frame, Pipeline, PipelineParams};
use deckwatch_proto::SyncState;
use deckwatch_sim::record::pixel_truth;
use deckwatch_sim::scene::DEFAULT_SWAY_DEG;

#[test]
fn t07_camera_4_one_truck_one_track_and_its_tires_on_the_deck() {
    let vehicles = vehicle_model();
    let tires = tire_model();
    let cam = 4;
    let mut stream = DecodedStream::new("t07", cam, DEFAULT_SWAY_DEG);
    let rig = stream.rig.clone();
    let motions = stream.motions.clone();
    let mut pipeline = Pipeline::new(
        rig.camera_config(),
        vehicles,
        tires,
        PipelineParams::default(),
    );
    let mut track_ids = std::collections::BTreeSet::new();
    let (mut visible, mut found) = (0usize, 0usize);
    let mut pixel_err = Vec::new();
    let mut world_err = Vec::new();
    let mut honest = (0usize, 0usize);
    let mut timings = Vec::new();
    for k in 0..stream.frame_count() {
        let image = stream.next(k);
        let t = rig.frame_time(k);
        let msg = pipeline
            .process(&Frame {
                image: Rgb::new(1280, 720, &stream.rgb).unwrap(),
                frame: k,
                capture_ns: (t * 1e9) as i64,
                gps_ns: (t * 1e9) as i64,
                sync: SyncState::Locked,
                gps_sigma_ns: 1000,
            })
            .unwrap();
        assert_eq!(msg.frame, k);
        if !msg.static_deck {
            timings.push(msg.timings_ms);
        }
        for v in &msg.vehicles {
            track_ids.insert(v.track);
        }
        let reported: Vec<_> = msg.vehicles.iter().flat_map(|v| v.tires.iter()).collect();
        for p in pixel_truth(&rig, k, t, &motions, &image) {
            if !p.visible {
                continue;
            }
            let (u, v) = (p.u.unwrap(), p.v.unwrap());
            visible += 1;
            let best = reported
                .iter()
                .map(|r| ((r.pixel[0] - u).hypot(r.pixel[1] - v), r))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let Some((d, r)) = best.filter(|b| b.0 <= 15.0) else {
                continue;
            };
            found += 1;
            pixel_err.push(d);
            if let Some(w) = &r.world {
                let (ex, ey) = (w.x - p.x, w.y - p.y);
                let c = w.cov;
                let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                let m2 = (ex * ex * c[1][1] - 2.0 * ex * ey * c[0][1] + ey * ey * c[0][0]) / det;
                honest.1 += 1;
                if m2 < 4.61 {
                    honest.0 += 1;
                }
                let ground = (p.x - rig.nominal.position[0]).hypot(p.y - rig.nominal.position[1]);
                if ground <= 30.0 {
                    world_err.push(ex.hypot(ey));
                }
            }
        }
    }
    let med = |f: fn(&deckwatch_proto::message::StageTimings) -> f64| {
        percentile(timings.iter().map(f).collect(), 0.5)
    };
    eprintln!(
        "t07 cam{cam:02}: tracks {track_ids:?}; {found}/{visible} visible tires found; contact pixel error p50 {:.2} p95 {:.2} px; world error within 30 m p95 {:.3} max {:.3} m; {}/{} in the 90 % ellipse",
        percentile(pixel_err.clone(), 0.5),
        percentile(pixel_err.clone(), 0.95),
        percentile(world_err.clone(), 0.95),
        percentile(world_err.clone(), 1.0),
        honest.0,
        honest.1
    );
    eprintln!(
        "median ms of frames the models ran on: mapping {:.2}, preprocess {:.2}, vehicle model {:.2}, nms {:.2}, tracking {:.2}, tire model {:.2}, masks {:.2}, contact {:.2}, world {:.2}",
        med(|t| t.mapping),
        med(|t| t.preprocess),
        med(|t| t.vehicle_model),
        med(|t| t.nms),
        med(|t| t.tracking),
        med(|t| t.tire_model),
        med(|t| t.masks),
        med(|t| t.contact),
        med(|t| t.world)
    );
    // One truck crosses: one track, whatever the models' recall.
    assert_eq!(track_ids.len(), 1, "tracks {track_ids:?}");
    assert!(found > 0, "no tire found");
}
