//! A passage's records: fusion, smoothing, slots, axles and the summary.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::message::PassageMessage;
use deckwatch_proto::Side;

use super::kit::*;
use crate::merge::slot::{side_line, Slot, TirePoint};
use crate::merge::vehicle::Vehicle;
use crate::merge::{MergeParams, Passage};
use crate::smooth::SmoothParams;

#[test]
fn every_written_sigma_carries_the_systematic_floor() {
    let run = |systematic_sigma_m: f64| {
        let params = MergeParams {
            systematic_sigma_m,
            ..MergeParams::default()
        };
        one_camera_passage(params, SmoothParams::default(), 0..0).records
    };
    let (bare, floored) = (run(0.0), run(0.05));
    assert_eq!(bare.len(), floored.len());
    for (a, b) in bare.iter().zip(&floored) {
        assert_eq!((a.time_ns, a.x, a.y), (b.time_ns, b.x, b.y));
        for (s0, s1) in [(a.sigma_x, b.sigma_x), (a.sigma_y, b.sigma_y)] {
            assert!((s1 * s1 - s0 * s0 - 0.0025).abs() < 1e-12, "{s0} → {s1}");
        }
    }
}

#[test]
fn smoothing_fills_a_camera_gap_and_can_be_turned_off() {
    // Frames 30..33 lost.
    let run = |smooth: SmoothParams| one_camera_passage(MergeParams::default(), smooth, 30..33);
    let raw = run(SmoothParams::off());
    let smooth = run(SmoothParams::default());
    let at = |p: &Passage, k: i64| p.records.iter().filter(|r| r.time_ns == k * FRAME).count();
    assert_eq!(at(&raw, 31), 0);
    assert_eq!(at(&smooth, 31), 3, "the gap bridged for each N tire");
    assert!(raw.velocities.is_empty() && !smooth.velocities.is_empty());
    let err = |p: &Passage| {
        p.records
            .iter()
            .map(|r| {
                let truth = tires(10.0, 22.0, -1.8, r.time_ns);
                let (_, _, x, y) = truth
                    .iter()
                    .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
                    .copied()
                    .expect("axle");
                (x - r.x).hypot(y - r.y).powi(2)
            })
            .sum::<f64>()
            / p.records.len() as f64
    };
    assert!(
        err(&smooth) < err(&raw) / 4.0,
        "{} vs {}",
        err(&smooth),
        err(&raw)
    );
}

#[test]
fn one_camera_alone_finds_the_direction_and_the_tandem_at_80_km_h() {
    // Before the velocity is known, nearest-slot matching would put the
    // tandem's rear tire (0.74 m a frame) into the slot of the tire
    // ahead of it (1.3 m ahead): the node's tire ids keep them apart.
    // The node lists the rear tire first.
    let mut mg = Run::new(MergeParams::default());
    let s = Cam::new("s", Side::S, (0.0, 80.0));
    for k in 0..40 {
        let mut m = s.frame(k, &[(3, 10.0, 22.2, -1.8)]);
        m.vehicles[0].tires.reverse();
        mg.push(&m);
    }
    let p = mg.finish().remove(0);
    let m = p.summary("b");
    assert!((p.velocity[0] - 22.2).abs() < 0.3, "{:?}", p.velocity);
    assert_eq!((m.direction.as_str(), m.axles), ("E", 3), "{m:?}");
    assert!(
        m.axle_spacing_m[1].is_some_and(|d| (d - 1.3).abs() < 0.05),
        "{m:?}"
    );
}

#[test]
fn a_sides_line_of_tires_follows_a_lane_change() {
    // One slot seen for 2 s in the N lane, three for 7 s after the
    // truck has moved 3.6 m across (on t13 the S lane's cameras made
    // most of the slots). A single line for the passage, the median
    // slot's Y, lies in the S lane, 3.6 m off the first slot, which
    // was dropped; the line at each time is where that slot is.
    let slot = |bins: std::ops::Range<i64>, y: f64| {
        let mut s = Slot {
            side: Some(Side::N),
            ..Slot::default()
        };
        for b in bins {
            s.bins.entry(b).or_default().push(TirePoint {
                t: b * FRAME,
                x: 0.3 * b as f64,
                y,
                cov: [[0.01, 0.0], [0.0, 0.01]],
                sigma_t: 0.0,
                tire: 0,
            });
        }
        s
    };
    let slots = [
        slot(0..60, 3.0),
        slot(100..310, -0.6),
        slot(100..310, -0.62),
        slot(100..310, -0.58),
    ];
    let refs: Vec<&Slot> = slots.iter().collect();
    let line = side_line(&refs, Side::N);
    for s in &slots {
        let d = s.off_line(&line).unwrap();
        assert!(d.abs() < 0.05, "{d}");
    }
    assert!(side_line(&refs, Side::S).is_empty());
}

#[test]
fn axles_are_spaced_by_simultaneous_sightings_when_the_speed_changes() {
    // A truck braking from 8 to 2 m/s through one camera's 14 m of
    // deck: its front and rear tires are first seen 0.8 s apart, so
    // carrying each tire's best sighting along the final speed would
    // squeeze the axles together; their differences while both are in
    // view do not.
    let mut mg = Run::new(MergeParams::default());
    for k in 0..210 {
        let t = k as f64 / 30.0;
        let front = if t <= 3.0 {
            14.0 + 8.0 * t - t * t
        } else {
            29.0 + 2.0 * (t - 3.0)
        };
        let x0 = front - t;
        mg.push(&Cam::new("n", Side::N, (18.0, 32.0)).frame(k, &[(1, x0, 1.0, -1.8)]));
    }
    let p = mg.finish().remove(0);
    let m = p.summary("b");
    assert_eq!(m.axles, 3, "{m:?}");
    for (got, want) in m.axle_spacing_m.iter().zip([3.6, 1.3]) {
        assert!(got.is_some_and(|d| (d - want).abs() < 0.1), "{m:?}");
    }
}

#[test]
fn a_truck_faster_than_the_slot_gate_per_frame_gets_its_velocity() {
    // At 100 km/h a tire moves 0.93 m a frame, beyond the slot gate
    // (0.8 m) of where it was while the velocity is still unknown: the
    // node's tire id holds it in its slot, so the velocity is found,
    // rather than a new slot at every sighting.
    let mut mg = Run::new(MergeParams::default());
    let n = Cam::new("n", Side::N, (0.0, 80.0));
    push_frames(&mut mg, n, 0..40, &[(1, 10.0, 27.8, -1.8)]);
    let p = mg.finish().remove(0);
    let m = p.summary("b");
    assert!((p.velocity[0] - 27.8).abs() < 0.3, "{:?}", p.velocity);
    assert_eq!(m.axles, 3, "{m:?}");
}

#[test]
fn a_passage_record_says_null_for_what_it_cannot_tell() {
    let rec = |t: i64, axle: u32| FusedRecord {
        time_ns: t,
        vehicle: 9,
        class: "car".into(),
        axle,
        side: Side::N,
        x: 10.0 - axle as f64 * 2.5,
        y: 1.0,
        sigma_x: 0.05,
        sigma_y: 0.05,
    };
    // Axles 0 and 1 never seen at the same time.
    let p = Passage {
        vehicle: 9,
        class: "car".into(),
        velocity: [10.0, 0.0],
        first_ns: 0,
        last_ns: FRAME,
        records: vec![rec(0, 0), rec(FRAME, 1)],
        velocities: Vec::new(),
        cameras: vec!["a".into()],
    };
    let m = p.summary("b");
    assert_eq!(m.axle_spacing_m, [None]);
    let back = PassageMessage::decode("k", &m.encode()).expect("no NaN in the JSON");
    assert_eq!(back, m);
}

#[test]
fn a_slot_holding_two_tires_in_turn_is_cut_into_the_nodes_tires() {
    // A truck's N side at 10 m/s for 4 s, in slots as a passing truck
    // leaves them: one holds the front tire (node tire 1) for 2 s, then
    // the middle one (2); another the middle (3), then the rear (4);
    // the rear throughout (5); the front for the last 2 s (6). And a
    // mask of both tandem tires, between them, for 1 s (7).
    let at = |axle: f64, b: i64| {
        let t = tires(0.0, 10.0, 1.8, b * FRAME);
        let x = |a: u32| {
            t.iter()
                .find(|p| p.0 == a && p.1 == Side::N)
                .map_or(0.0, |p| p.2)
        };
        let (lo, frac) = (axle.floor() as u32, axle.fract());
        let x = x(lo) + frac * (x(lo + 1) - x(lo));
        (x, 3.0)
    };
    let slot = |parts: &[(f64, std::ops::Range<i64>, u64)]| {
        let mut s = Slot {
            side: Some(Side::N),
            ..Slot::default()
        };
        for (axle, bins, tire) in parts {
            for b in bins.clone() {
                let (x, y) = at(*axle, b);
                let e = if b % 2 == 0 { 0.01 } else { -0.01 };
                let p = TirePoint {
                    t: b * FRAME,
                    x: x + e,
                    y: y - e,
                    cov: [[0.0004, 0.0], [0.0, 0.0004]],
                    sigma_t: 0.0,
                    tire: *tire,
                };
                s.add(b, p);
            }
        }
        s
    };
    let vehicle = Vehicle {
        id: 1,
        classes: BTreeMap::new(),
        cameras: BTreeSet::new(),
        slots: vec![
            slot(&[(0.0, 0..60, 1), (1.0, 60..120, 2)]),
            slot(&[(1.0, 0..60, 3), (2.0, 60..120, 4)]),
            slot(&[(2.0, 0..120, 5)]),
            slot(&[(0.0, 60..120, 6)]),
            slot(&[(1.5, 30..60, 7)]),
        ],
        tire_slots: HashMap::new(),
        v: [10.0, 0.0],
        v_weight: 1.0,
        v_time: 0,
        last_ns: 119 * FRAME,
        anchor: None,
    };
    let records = vehicle.records(&MergeParams::default());
    let axles: BTreeSet<u32> = records.iter().map(|r| r.axle).collect();
    assert_eq!(axles, BTreeSet::from([0, 1, 2]));
    for r in &records {
        let (x, y) = at(f64::from(r.axle), r.time_ns / FRAME);
        let e = (r.x - x).hypot(r.y - y);
        assert!(
            e < 0.03,
            "axle {} at bin {}: {e:.3} m off",
            r.axle,
            r.time_ns / FRAME
        );
    }
    // Every bin has its three tires.
    for b in 0..120 {
        assert_eq!(
            records.iter().filter(|r| r.time_ns == b * FRAME).count(),
            3,
            "bin {b}"
        );
    }
}
