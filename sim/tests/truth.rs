#![allow(clippy::unwrap_used)]

//! Ground truth is exact from the kinematics.

use deckwatch_proto::Side;
use deckwatch_sim::bridge::{CAMERA_FPS, DECK_LENGTH};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::truth;
use deckwatch_sim::vehicle::VehicleSpec;

#[test]
fn t07_front_tires_advance_0_7407_m_per_frame() {
    let s = Scenario::preset("t07").unwrap();
    let recs = truth(&s);
    let step = 80.0 / 3.6 / CAMERA_FPS;
    assert!((step - 0.7407).abs() < 1e-4);
    for side in [Side::N, Side::S] {
        let xs: Vec<(u64, f64, f64)> = recs
            .iter()
            .filter(|r| r.axle == 0 && r.side == side)
            .map(|r| (r.frame, r.x, r.y))
            .collect();
        assert_eq!(xs.len() as u64, s.frame_count());
        for w in xs.windows(2) {
            assert_eq!(w[1].0, w[0].0 + 1);
            assert!(
                (w[1].1 - w[0].1 - step).abs() < 1e-6,
                "advance {}",
                w[1].1 - w[0].1
            );
            assert!(
                (w[1].2 - w[0].2).abs() < 1e-12,
                "a centre-line truck keeps its Y"
            );
        }
    }
}

#[test]
fn frame_counts_match_distance_over_speed_for_every_preset() {
    let l = VehicleSpec::dump_truck().length;
    for (name, _) in Scenario::presets() {
        let s = Scenario::preset(name).unwrap();
        let speed = s.vehicles[0].speed_kmh / 3.6;
        let expected = ((DECK_LENGTH + l) / (speed / CAMERA_FPS) + 1e-9).floor() as u64 + 1;
        assert_eq!(s.frame_count(), expected, "{name}");
        // Every vehicle is on the scene in the first and the last frame.
        let recs = truth(&s);
        let last = s.frame_count() - 1;
        for v in 1..=s.vehicles.len() as u32 {
            assert_eq!(
                recs.iter()
                    .filter(|r| r.vehicle == v && r.frame == 0)
                    .count(),
                6,
                "{name}"
            );
            assert_eq!(
                recs.iter()
                    .filter(|r| r.vehicle == v && r.frame == last)
                    .count(),
                6,
                "{name}"
            );
        }
    }
}

#[test]
fn t13_changes_lane_at_mid_bridge() {
    let s = Scenario::preset("t13").unwrap();
    let m = &s.motions()[0];
    let n = s.frame_count();
    let poses: Vec<_> = (0..n)
        .map(|k| m.pose(k as f64 / CAMERA_FPS).unwrap())
        .collect();
    assert!(
        poses[0].y > 2.0 && poses[n as usize - 1].y < -2.0,
        "N lane to S lane"
    );
    let cross = poses
        .windows(2)
        .find(|w| w[0].y > 0.0 && w[1].y <= 0.0)
        .expect("crosses the centre line");
    let step = 32.0 / 3.6 / CAMERA_FPS;
    assert!(
        (cross[0].x - DECK_LENGTH / 2.0).abs() <= step,
        "crosses at X = {}",
        cross[0].x
    );
    // In the truth: all tires north early on, all south at the end.
    let recs = truth(&s);
    assert!(recs.iter().filter(|r| r.frame == 10).all(|r| r.y > 0.0));
    assert!(recs.iter().filter(|r| r.frame == n - 10).all(|r| r.y < 0.0));
    // The heading follows the path: the truck turns right (south) eastbound.
    let mid = &poses[poses.len() / 2];
    assert!(
        mid.heading < -0.01 && mid.heading > -0.5,
        "heading {}",
        mid.heading
    );
}

#[test]
fn opposite_trucks_of_t09_pass_each_other() {
    let s = Scenario::preset("t09").unwrap();
    let recs = truth(&s);
    let front = |v: u32, f: u64| {
        recs.iter()
            .find(|r| r.vehicle == v && r.frame == f && r.axle == 0)
            .unwrap()
            .x
    };
    assert!(front(1, 0) < 1.0 && front(2, 0) > DECK_LENGTH - 1.0);
    let last = s.frame_count() - 1;
    assert!(front(1, last) > DECK_LENGTH && front(2, last) < 0.0);
    // Truck 1 is eastbound in the S lane, truck 2 westbound in the N lane.
    assert!(recs.iter().filter(|r| r.vehicle == 1).all(|r| r.y < 0.0));
    assert!(recs.iter().filter(|r| r.vehicle == 2).all(|r| r.y > 0.0));
}
