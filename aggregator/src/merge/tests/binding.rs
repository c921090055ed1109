//! Camera tracks bound into vehicles, vehicles told apart and joined, false
//! detections dropped.

use std::collections::BTreeSet;

use deckwatch_proto::message::PassageMessage;
use deckwatch_proto::Side;

use super::kit::*;
use crate::merge::{MergeParams, INSIDE, NOT_STEADY, TOO_BRIEF};
use crate::smooth::SmoothParams;

/// Camera a (N) at frame times and camera b (S) 11 ms later, both over x
/// 0–60 m with 2 cm noise.
fn facing_pair() -> (Cam<'static>, Cam<'static>) {
    let a = Cam::new("a", Side::N, (0.0, 60.0)).noise(0.02);
    let b = Cam::new("b", Side::S, (0.0, 60.0))
        .delay(11 * MS)
        .noise(0.02);
    (a, b)
}

#[test]
fn two_cameras_one_truck_one_vehicle_fused_on_the_grid() {
    let mut mg = Run::new(MergeParams::default());
    // 22 m/s.
    let (a, b) = facing_pair();
    for k in 0..60 {
        mg.push(&a.frame(k, &[(1, 10.0, 22.0, -1.8)]));
        mg.push(&b.frame(k, &[(7, 10.0, 22.0, -1.8)]));
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 1, "one vehicle");
    let p = &passages[0];
    assert!((p.velocity[0] - 22.0).abs() < 0.1, "{:?}", p.velocity);
    let mut worst: f64 = 0.0;
    for r in &p.records {
        let truth = tires(10.0, 22.0, -1.8, r.time_ns);
        let (_, _, x, y) = truth
            .iter()
            .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
            .copied()
            .expect("the slot's axle exists");
        worst = worst.max((x - r.x).hypot(y - r.y));
        assert_eq!(r.time_ns % FRAME, 0, "on the grid");
    }
    // Each record fuses one observation with ±2 cm of error, carried
    // at most half a frame: within 4 cm.
    assert!(worst < 0.04, "worst {worst} m");
    assert_eq!(
        p.records.iter().filter(|r| r.time_ns == 30 * FRAME).count(),
        6
    );
    let m = p.summary("b");
    assert_eq!((m.direction.as_str(), m.axles), ("E", 3));
    assert_eq!(
        (m.lane_entry.as_deref(), m.lane_exit.as_deref()),
        (Some("S"), Some("S"))
    );
    assert!(m.y_entry_m.is_some_and(|y| (y + 1.8).abs() < 0.05), "{m:?}");
    let spacing: Vec<f64> = m.axle_spacing_m.iter().flatten().copied().collect();
    assert!((spacing[0] - 3.6).abs() < 0.03, "{spacing:?}");
    assert!((spacing[1] - 1.3).abs() < 0.03, "{spacing:?}");
    // Encoded, it is JSON without NaN (null where unknown).
    let back = PassageMessage::decode("k", &m.encode()).expect("decodes");
    assert_eq!(back, m);
    assert!((m.speed_m_s - 22.0).abs() < 0.2, "{}", m.speed_m_s);
    assert_eq!(m.speed_profile.len(), 4, "every half second of 2 s");
    assert_eq!(m.cameras, ["a", "b"]);
    assert_eq!(m.points as usize, p.records.len());
}

#[test]
fn trucks_passing_in_opposite_directions_stay_two_vehicles() {
    let mut mg = Run::new(MergeParams::default());
    for k in 0..90 {
        push_passing(&mut mg, k, &[(4, EAST), (5, WEST)]);
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 2);
    for p in &passages {
        let truck = if p.velocity[0] > 0.0 { EAST } else { WEST };
        assert_on_truth(p, truck);
    }
}

#[test]
fn a_track_that_first_shows_another_trucks_tires_follows_its_own() {
    // Trucks passing as above; the S side of the eastbound one is seen
    // only by a camera whose track 9 shows the westbound truck's S
    // tires for six frames (seen under the eastbound truck, whose own
    // are still cut by the frame), then the eastbound's own.
    let mut mg = Run::new(MergeParams::default());
    let s2 = Cam::new("s2", Side::S, (0.0, 60.0)).delay(13 * MS);
    for k in 0..90 {
        push_passing(&mut mg, k, &[(5, WEST)]);
        if k >= 40 {
            let (x0, v, y) = if k < 46 { WEST } else { EAST };
            mg.push(&s2.frame(k, &[(9, x0, v, y)]));
        }
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 2);
    for p in &passages {
        let truck = if p.velocity[0] > 0.0 { EAST } else { WEST };
        assert_on_truth(p, truck);
        let s_tires: BTreeSet<u32> = p
            .records
            .iter()
            .filter(|r| r.side == Side::S)
            .map(|r| r.axle)
            .collect();
        assert_eq!(
            s_tires.len(),
            3,
            "velocity {:?}: S axles {s_tires:?}",
            p.velocity
        );
    }
}

#[test]
fn a_track_first_seen_far_off_joins_its_vehicle_across_the_deck() {
    let mut mg = Run::new(MergeParams::default());
    let (a, b) = facing_pair();
    for k in 0..60 {
        mg.push(&a.frame(k, &[(1, 10.0, 22.0, -1.8)]));
        // Camera b's first 10 frames are 2.5 m off along X (far range).
        let mut m = b.frame(k, &[(7, 10.0, 22.0, -1.8)]);
        if k < 10 {
            for v in &mut m.vehicles {
                for tire in &mut v.tires {
                    if let Some(w) = tire.world.as_mut() {
                        w.x += 2.5;
                    }
                }
            }
        }
        mg.push(&m);
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 1, "one vehicle");
    let sides: std::collections::BTreeSet<Side> =
        passages[0].records.iter().map(|r| r.side).collect();
    assert_eq!(sides.len(), 2);
}

#[test]
fn a_camera_that_loses_its_track_and_starts_another_keeps_one_vehicle() {
    // The new track's first 10 frames are 3 m off along X, too far to
    // bind it to the vehicle: it starts one of its own, which becomes
    // the first again once its tires are where the first vehicle's are.
    let mut mg = Run::new(MergeParams::default());
    for k in 0..120 {
        let track = if k < 60 { 1 } else { 2 };
        if (60..63).contains(&k) {
            continue;
        }
        let mut m = Cam::new("n", Side::N, (0.0, 80.0)).frame(k, &[(track, 10.0, 4.4, -1.8)]);
        if (63..73).contains(&k) {
            for tire in m.vehicles.iter_mut().flat_map(|v| v.tires.iter_mut()) {
                if let Some(w) = tire.world.as_mut() {
                    w.x += 3.0;
                }
            }
        }
        mg.push(&m);
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 1, "one vehicle");
    let m = passages[0].summary("b");
    assert_eq!(m.axles, 3, "{m:?}");
}

#[test]
fn trucks_close_behind_each_other_stay_two_vehicles() {
    // Two trucks in one lane at one speed, the second's front tires
    // 1.5 m behind the first's rear ones: alike in motion, but their
    // tires are not where each other's are.
    let mut mg = Run::new(MergeParams::default());
    let trucks = [(1, 18.0, 10.0, -1.8), (2, 11.6, 10.0, -1.8)];
    push_frames(&mut mg, Cam::new("n", Side::N, (0.0, 80.0)), 0..60, &trucks);
    assert_eq!(mg.finish().len(), 2);
}

#[test]
fn a_truck_changing_lanes_in_view_is_one_vehicle_with_every_tire() {
    // Three cameras a side, each over 22 m, a truck at 10 m/s moving
    // 3.6 m across between x 25 and 45 (2–4 s).
    let mut mg = Run::with_smoothing(MergeParams::default(), SmoothParams::off());
    let y_at = |t: f64| {
        if t < 2.0 {
            1.8
        } else if t < 4.0 {
            1.8 * (std::f64::consts::PI * (t - 2.0) / 2.0).cos()
        } else {
            -1.8
        }
    };
    let ranges = [(0.0, 22.0), (22.0, 44.0), (44.0, 66.0)];
    for k in 0..170 {
        let t = k as f64 / 30.0;
        for (c, range) in ranges.iter().enumerate() {
            for side in [Side::N, Side::S] {
                let cam = format!("{side:?}{c}");
                let truck = [(c as u64 + 1, 5.0, 10.0, y_at(t))];
                mg.push(&Cam::new(&cam, side, *range).frame(k, &truck));
            }
        }
    }
    let passages = mg.finish();
    assert_eq!(passages.len(), 1);
    let p = &passages[0];
    assert_eq!(p.summary("b").axles, 3);
    for axle in 0..3 {
        for side in [Side::N, Side::S] {
            let times: Vec<i64> = p
                .records
                .iter()
                .filter(|r| r.axle == axle && r.side == side)
                .map(|r| r.time_ns)
                .collect();
            let (first, last) = (times.first().copied(), times.last().copied());
            assert!(
                first.is_some_and(|t| t < 600 * MS) && last.is_some_and(|t| t > 5_000 * MS),
                "axle {axle} {side:?}: {first:?}–{last:?}"
            );
        }
    }
}

#[test]
fn a_vehicle_idle_for_long_is_a_completed_passage() {
    let mut mg = Run::new(MergeParams::default());
    let a = Cam::new("a", Side::N, (0.0, 60.0)).noise(0.0);
    push_frames(&mut mg, a, 0..20, &[(1, 10.0, 22.0, -1.8)]);
    assert!(mg.poll(20 * FRAME).is_empty());
    let done = mg.poll(20 * FRAME + 3_000 * MS);
    assert_eq!(done.len(), 1);
    assert_eq!(mg.active(), 0);
    assert_eq!(done[0].class, "dump_truck");
    assert!(mg.take_dropped().is_empty());
}

#[test]
fn a_vehicle_seen_too_briefly_is_dropped_not_written() {
    let mut mg = Run::new(MergeParams::default());
    // A truck for 2 s, and a false detection elsewhere for 6 frames
    // (0.17 s, as a track of `t09`'s cam06 while the trucks passed).
    let a = Cam::new("a", Side::N, (0.0, 100.0)).noise(0.0);
    for k in 0..60 {
        let mut m = a.frame(k, &[(1, 10.0, 22.0, -1.8)]);
        if (20..26).contains(&k) {
            let ghost = a.frame(k, &[(2, 80.0, 1.0, 3.0)]);
            m.vehicles.extend(ghost.vehicles);
        }
        mg.push(&m);
    }
    let done = mg.finish();
    assert_eq!(done.len(), 1, "the truck only");
    assert!((done[0].velocity[0] - 22.0).abs() < 0.1);
    let dropped = mg.take_dropped();
    assert_eq!(dropped.len(), 1, "{dropped:?}");
    assert_eq!(dropped[0].last_ns - dropped[0].first_ns, 5 * FRAME);
    assert_eq!(dropped[0].observations, 6 * 3);
    assert_eq!(dropped[0].cameras, ["a"]);
    assert_eq!(dropped[0].reason, TOO_BRIEF);
    assert!(mg.take_dropped().is_empty(), "taken once");
}

#[test]
fn a_fragment_inside_a_truck_is_no_vehicle() {
    // Camera b's track for 1 s of one "tire" under the middle of the
    // truck (2 m behind its front axle, 1.4 m in from its N tires,
    // where none of the truck's tires is): a vehicle of its own by
    // the gates, but within the truck's body.
    let mut mg = Run::new(MergeParams::default());
    let a = Cam::new("a", Side::N, (0.0, 200.0));
    let b = Cam::new("b", Side::N, (0.0, 200.0));
    let c = Cam::new("c", Side::S, (0.0, 200.0)).delay(5 * MS);
    for k in 0..90i64 {
        let truck = [(1, 10.0, 10.0, -1.8)];
        mg.push(&a.frame(k, &truck));
        mg.push(&c.frame(k, &truck));
        if (30..60).contains(&k) {
            let mut m = b.frame(k, &[(5, 8.0, 10.0, -3.2)]);
            m.vehicles[0].tires.truncate(1);
            mg.push(&m);
        }
    }
    let done = mg.finish();
    assert_eq!(done.len(), 1, "the truck only");
    assert_eq!(done[0].summary("b").axles, 3);
    let dropped = mg.take_dropped();
    assert_eq!(dropped.len(), 1, "{dropped:?}");
    assert_eq!(
        (dropped[0].reason, dropped[0].cameras.as_slice()),
        (INSIDE, ["b".to_string()].as_slice())
    );
}

#[test]
fn a_track_whose_tires_jump_about_is_no_vehicle() {
    // Beside a truck, a track for 2 s whose three "tires" land 1–2 m
    // apart from frame to frame: a velocity of tens of m/s from its
    // first two frames, then every point a slot of its own.
    let mut mg = Run::new(MergeParams::default());
    let (a_n, a_s) = (
        Cam::new("a", Side::N, (0.0, 200.0)).noise(0.0),
        Cam::new("a", Side::S, (0.0, 200.0)).noise(0.0),
    );
    for k in 0..60i64 {
        let mut m = a_n.frame(k, &[(1, 10.0, 22.0, -1.8)]);
        let jump = [0.0, 1.4, -0.6, 2.1, 0.8][k as usize % 5];
        let ghost = a_s.frame(k, &[(2, 150.0 + jump, 1e-9, 2.0)]);
        m.vehicles.extend(ghost.vehicles);
        mg.push(&m);
    }
    let done = mg.finish();
    assert_eq!(done.len(), 1, "the truck only");
    let dropped = mg.take_dropped();
    assert_eq!(dropped.len(), 1, "{dropped:?}");
    assert_eq!(dropped[0].reason, NOT_STEADY);
}

#[test]
fn a_side_unseen_for_seconds_returns_to_its_slots_while_the_truck_slows() {
    // Braking from 6 to 3 m/s over 6 s. Camera a sees the N tires
    // throughout; camera b the S tires for the first second and after
    // 5 s. Carried along the velocity of the moment, the S tires' last
    // sightings would be 6 m behind them on their return; the body,
    // placed by the N tires meanwhile, has them within centimetres.
    let front = |t: i64| {
        let s = t as f64 * 1e-9;
        10.0 + 6.0 * s - 0.25 * s * s
    };
    let mut mg = Run::new(MergeParams::default());
    let a = Cam::new("a", Side::N, (0.0, 200.0));
    let b = Cam::new("b", Side::S, (0.0, 200.0)).delay(7 * MS);
    for k in 0..200 {
        let t = k * FRAME;
        mg.push(&a.frame(k, &[(1, front(t), 1e-9, -1.8)]));
        if !(30..170).contains(&k) {
            mg.push(&b.frame(k, &[(7, front(t + 7 * MS), 1e-9, -1.8)]));
        }
    }
    assert_eq!(mg.merger.vehicles.len(), 1);
    let slots = &mg.merger.vehicles[0].slots;
    assert_eq!(slots.len(), 6, "one slot per tire");
    let done = mg.finish();
    let m = done[0].summary("b");
    assert_eq!(m.axles, 3, "{m:?}");
}
