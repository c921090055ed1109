use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::Side;

use super::body::rotate;
use super::*;

const FRAME: i64 = 33_333_333;

/// A deterministic pseudo-random normal sequence (Box–Muller on an LCG).
fn normals(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed;
    let mut u = || {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos())
        .collect()
}

fn truth(t: i64) -> (f64, f64) {
    let s = t as f64 * 1e-9;
    (5.0 + 22.0 * s, -1.2 + 0.3 * (0.8 * s).sin())
}

#[test]
fn smoothing_reduces_noise_fills_gaps_and_stays_honest() {
    let sigma = 0.05;
    let e = normals(7, 400);
    let mut pts = Vec::new();
    for k in 0..150i64 {
        // A gap of 10 frames in the middle.
        if (70..80).contains(&k) {
            continue;
        }
        let t = k * FRAME;
        let (x, y) = truth(t);
        pts.push(Point {
            t,
            x: x + sigma * e[2 * k as usize],
            y: y + sigma * e[2 * k as usize + 1],
            sigma_x: sigma,
            sigma_y: sigma,
        });
    }
    let out = smooth_series(&pts, [20.0, 0.0], FRAME, &SmoothParams::default());
    assert_eq!(out.len(), 150, "every grid time, the gap filled");
    let mut raw2 = 0.0;
    for p in &pts {
        let (x, y) = truth(p.t);
        raw2 += (p.x - x).powi(2) + (p.y - y).powi(2);
    }
    let mut sm2 = 0.0;
    let mut inside = 0;
    for s in &out {
        let (x, y) = truth(s.t);
        sm2 += (s.x - x).powi(2) + (s.y - y).powi(2);
        let d2 = ((s.x - x) / s.sigma_x).powi(2) + ((s.y - y) / s.sigma_y).powi(2);
        inside += usize::from(d2 < 4.61);
    }
    let raw = (raw2 / pts.len() as f64).sqrt();
    let sm = (sm2 / out.len() as f64).sqrt();
    assert!(sm < raw / 2.0, "smoothed RMS {sm} against raw {raw}");
    assert!(
        inside as f64 >= 0.8 * out.len() as f64,
        "σ honest: {inside}/{}",
        out.len()
    );
    let gap = &out[75];
    assert!(!gap.observed);
    assert!(gap.sigma_x > out[20].sigma_x, "the gap is less certain");
    assert!((gap.vx - 22.0).abs() < 0.5, "velocity {}", gap.vx);
}

#[test]
fn outliers_are_left_out_and_long_gaps_split() {
    let mut pts = Vec::new();
    for k in 0..60i64 {
        let t = k * FRAME;
        let (mut x, y) = truth(t);
        if k % 15 == 7 {
            x += 0.6; // a misplaced contact point, claiming 2 cm
        }
        pts.push(Point {
            t,
            x,
            y,
            sigma_x: 0.02,
            sigma_y: 0.02,
        });
    }
    // A second piece after a 2 s gap.
    for k in 120..140i64 {
        let t = k * FRAME;
        let (x, y) = truth(t);
        pts.push(Point {
            t,
            x,
            y,
            sigma_x: 0.02,
            sigma_y: 0.02,
        });
    }
    let out = smooth_series(&pts, [22.0, 0.0], FRAME, &SmoothParams::default());
    assert_eq!(out.len(), 80, "the long gap is not filled");
    for s in &out {
        let (x, y) = truth(s.t);
        assert!(
            (s.x - x).hypot(s.y - y) < 0.05,
            "t {} off by {}",
            s.t,
            (s.x - x).hypot(s.y - y)
        );
    }
    assert_eq!(out.iter().filter(|s| !s.observed).count(), 4);
}

#[test]
fn a_passage_keeps_its_tires_apart_and_gives_the_velocity() {
    let mut recs = Vec::new();
    for k in 0..30i64 {
        let t = k * FRAME;
        for (axle, off) in [(0u32, 0.0), (1, 3.6)] {
            for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
                recs.push(FusedRecord {
                    time_ns: t,
                    vehicle: 4,
                    class: "dump_truck".into(),
                    axle,
                    side,
                    x: 10.0 + 22.0 * t as f64 * 1e-9 - off,
                    y: dy,
                    sigma_x: 0.03,
                    sigma_y: 0.03,
                });
            }
        }
    }
    let s = smooth_passage(&recs, [21.0, 0.0], FRAME, &SmoothParams::default());
    assert_eq!(s.records.len(), recs.len());
    for (a, b) in s.records.iter().zip(&recs) {
        assert_eq!((a.time_ns, a.axle, a.side), (b.time_ns, b.axle, b.side));
        assert!((a.x - b.x).abs() < 0.02 && (a.y - b.y).abs() < 0.02);
    }
    assert_eq!(s.velocity.len(), 30);
    assert!(s.velocity.iter().all(|(_, v)| (v[0] - 22.0).abs() < 0.5));
}

/// A truck tire's record at `p`, off by σ times the next two normals.
fn noisy(
    t: i64,
    axle: usize,
    side: Side,
    p: (f64, f64),
    sigma: f64,
    normals: &mut impl Iterator<Item = f64>,
) -> FusedRecord {
    FusedRecord {
        time_ns: t,
        vehicle: 1,
        class: "dump_truck".into(),
        axle: axle as u32,
        side,
        x: p.0 + sigma * normals.next().unwrap_or(0.0),
        y: p.1 + sigma * normals.next().unwrap_or(0.0),
        sigma_x: sigma,
        sigma_y: sigma,
    }
}

#[test]
fn a_rigid_vehicle_is_smoothed_as_one_and_keeps_every_tire() {
    // Three axles (0, 3.6, 4.9 m behind the front) on each side, 22 m/s
    // east, 5 cm noise; the rear S tire unseen for frames 40–79 (longer
    // than max_gap); the front N tire's first 12 frames 3.8 m ahead of
    // where it is (a node's tire id passing between axles).
    let sigma = 0.05;
    let e = normals(11, 4000);
    let mut next = e.iter().copied();
    let axles = [0.0, 3.6, 4.9];
    let place = |k: i64, axle: usize, side: Side| {
        let t = k * FRAME;
        let (x, y) = truth(t);
        let dy = if side == Side::N { 1.1 } else { -1.1 };
        (t, x - axles[axle], y + dy)
    };
    let mut records = Vec::new();
    for k in 0..120i64 {
        for (axle, _) in axles.iter().enumerate() {
            for side in [Side::N, Side::S] {
                if axle == 2 && side == Side::S && (40..80).contains(&k) {
                    continue;
                }
                let (t, mut x, y) = place(k, axle, side);
                if axle == 0 && side == Side::N && k < 12 {
                    x += 3.8;
                }
                records.push(noisy(t, axle, side, (x, y), sigma, &mut next));
            }
        }
    }
    let params = SmoothParams::default();
    let rigid = smooth_passage(&records, [22.0, 0.0], FRAME, &params);
    let alone = smooth_passage(
        &records,
        [22.0, 0.0],
        FRAME,
        &SmoothParams {
            rigid: false,
            ..params
        },
    );
    let errors = |s: &SmoothedPassage| -> Vec<f64> {
        s.records
            .iter()
            .map(|r| {
                let k = r.time_ns / FRAME;
                let (_, x, y) = place(k, r.axle as usize, r.side);
                (r.x - x).hypot(r.y - y)
            })
            .collect()
    };
    let rms = |e: &[f64]| (e.iter().map(|e| e * e).sum::<f64>() / e.len() as f64).sqrt();
    let (er, ea) = (errors(&rigid), errors(&alone));
    // Every tire at every frame, the gap filled.
    assert_eq!(rigid.records.len(), 120 * 6);
    let worst = er.iter().copied().fold(0.0, f64::max);
    assert!(worst < 0.1, "rigid worst {worst}");
    assert!(
        rms(&er) < 0.6 * rms(&ea),
        "rigid {} alone {}",
        rms(&er),
        rms(&ea)
    );
    assert!(rms(&er) < 0.03, "rigid {}", rms(&er));
}

/// Where the test truck's tire (`axle`, at `along[axle]` m from the
/// reference, `side` ±1.2 m across) is at grid time `k`.
fn place(along: &[f64], k: i64, axle: usize, side: Side) -> (f64, f64) {
    let (x, y) = truth(k * FRAME);
    let dy = if side == Side::N { 1.2 } else { -1.2 };
    (x + along[axle], y + dy)
}

/// The mean error along X of the written points of one tire of the
/// test truck.
fn mean_x_error(records: &[FusedRecord], along: &[f64], axle: usize, side: Side) -> f64 {
    let ex: Vec<f64> = records
        .iter()
        .filter(|r| r.axle as usize == axle && r.side == side)
        .map(|r| r.x - place(along, r.time_ns / FRAME, axle, side).0)
        .collect();
    ex.iter().sum::<f64>() / ex.len().max(1) as f64
}

/// 120 frames of every tire of the test truck, each `bias(axle, side)`
/// off along X, with 2 cm noise (seed `seed`).
fn truck_records(along: &[f64], seed: u64, bias: impl Fn(usize, Side) -> f64) -> Vec<FusedRecord> {
    let e = normals(seed, 4000);
    let mut next = e.iter().copied();
    let mut records = Vec::new();
    for k in 0..120i64 {
        for axle in 0..along.len() {
            for side in [Side::N, Side::S] {
                let (x, y) = place(along, k, axle, side);
                let p = (x + bias(axle, side), y);
                records.push(noisy(k * FRAME, axle, side, p, 0.02, &mut next));
            }
        }
    }
    records
}

#[test]
fn a_mean_velocity_off_the_trucks_heading_leaves_its_axles_square() {
    // The truck runs straight along X, but the passage's mean velocity
    // (which sets the body's axes) points 3° off it, as after a lane
    // change elsewhere. Each side's tires still lie on a line along the
    // truck; the body turned to that line keeps each axle's two tires
    // at one X (unturned, their shared place along the tilted axes puts
    // N 6 cm behind and S 6 cm ahead).
    let along = [0.0, -3.6, -4.9];
    let records = truck_records(&along, 23, |_, _| 0.0);
    let tilt = 3f64.to_radians().tan();
    let s = smooth_passage(
        &records,
        [22.0, 22.0 * tilt],
        FRAME,
        &SmoothParams::default(),
    );
    for axle in 0..3 {
        let mean = |side: Side| mean_x_error(&s.records, &along, axle, side);
        let (n, s) = (mean(Side::N), mean(Side::S));
        assert!(
            (n - s).abs() < 0.02,
            "axle {axle}: mean X error N {n:.3}, S {s:.3} m"
        );
    }
}

#[test]
fn an_axles_two_tires_share_their_place_along_the_truck() {
    // Each shoulder's cameras place their side's tires 6 cm off along
    // the deck, N ahead and S behind; the axle's two tires on one line
    // across the truck cancel that. A third "axle" whose N and S slots
    // are 1 m apart along (not one axle) keeps them apart.
    let along = [0.0, -3.6, -4.9, -8.0];
    let bias = |axle: usize, side: Side| match (axle, side) {
        (3, Side::N) => 1.0,
        (_, Side::N) => 0.06,
        _ => -0.06,
    };
    let records = truck_records(&along, 17, bias);
    let s = smooth_passage(&records, [22.0, 0.0], FRAME, &SmoothParams::default());
    assert_eq!(s.records.len(), 120 * 8);
    for axle in 0..4 {
        for side in [Side::N, Side::S] {
            let mean = mean_x_error(&s.records, &along, axle, side);
            // The gauge tire's bias moves every tire alike: compare
            // with what the fit kept for the N and S tires apart.
            let want = if axle == 3 { bias(axle, side) } else { 0.0 };
            assert!(
                (mean - want).abs() < 0.02,
                "axle {axle} {side:?}: mean along error {mean:.3} m, want {want}"
            );
        }
    }
}

#[test]
fn a_truck_changing_lanes_keeps_its_tires_on_their_paths() {
    // A truck at 9 m/s east moves 3.5 m across over 3 s (a cosine lane
    // change): its body yaws by up to 0.2 rad, so its rear axles, 3.8
    // and 5.15 m behind the front, sit up to a metre across from where
    // a body that does not turn would put them. Each tire at the front
    // axle's path point a body length back in time would be the
    // bicycle model; here the body simply points along its centre's
    // velocity, which the fit must follow.
    let sigma = 0.05;
    let e = normals(5, 6000);
    let mut next = e.iter().copied();
    let along = [0.0, -3.8, -5.15];
    let centre = |t: f64| {
        let x = 9.0 * t;
        let y = if t < 2.0 {
            0.0
        } else if t < 5.0 {
            -1.75 * (1.0 - (std::f64::consts::PI * (t - 2.0) / 3.0).cos())
        } else {
            -3.5
        };
        (x, y)
    };
    let yaw = |t: f64| {
        let (a, b) = (centre(t - 0.01), centre(t + 0.01));
        (b.1 - a.1).atan2(b.0 - a.0)
    };
    let place = |k: i64, axle: usize, side: Side| {
        let t = k as f64 * FRAME as f64 * 1e-9;
        let (x, y) = centre(t);
        let o = [
            along[axle] + 2.5,
            if side == Side::N { 1.38 } else { -1.38 },
        ];
        let d = rotate(o, yaw(t));
        (x + d[0], y + d[1])
    };
    let mut records = Vec::new();
    for k in 0..210i64 {
        for axle in 0..3 {
            for side in [Side::N, Side::S] {
                let (x, y) = place(k, axle, side);
                records.push(noisy(k * FRAME, axle, side, (x, y), sigma, &mut next));
            }
        }
    }
    let s = smooth_passage(&records, [9.0, -0.5], FRAME, &SmoothParams::default());
    assert_eq!(s.records.len(), 210 * 6);
    let worst = s
        .records
        .iter()
        .map(|r| {
            let (x, y) = place(r.time_ns / FRAME, r.axle as usize, r.side);
            (r.x - x).hypot(r.y - y)
        })
        .fold(0.0, f64::max);
    assert!(worst < 0.15, "worst {worst} m");
}
