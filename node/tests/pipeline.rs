#![allow(clippy::unwrap_used)]

//! The per-frame pipeline on the virtual test bridge: `t07` camera 4
//! (rendered with sway, H.264-encoded and decoded) through mapping, the
//! vehicle model, Deep SORT, the tire model, contact points and the deck
//! mapping, scored against the simulator's truth. Needs the ONNX Runtime
//! library (see `inference.rs`).

mod common;

use common::{chosen_cameras, percentile, tire_model, vehicle_model, DecodedStream};
use deckwatch_node::frame::{Frame, GpsStamp};
use deckwatch_node::pipeline::{Pipeline, PipelineParams};
use deckwatch_proto::{Sensor, SyncState};
use deckwatch_sim::record::pixel_truth;
use deckwatch_sim::scene::DEFAULT_SWAY_DEG;

/// The dump truck's tire radius (m): a reported tire within that of the
/// truth in the image is the one found.
const TIRE_RADIUS_M: f64 = 0.52;

/// How many of the worst points within 30 m a report lists.
const WORST_SHOWN: usize = 8;

/// A found tire within 30 m of the camera.
#[derive(Clone)]
struct NearPoint {
    /// World error (m), and signed along X and Y.
    error: f64,
    signed: [f64; 2],
    frame: u64,
    /// The truth tire: axle, side, ground distance (m), pixel.
    axle: u32,
    side: String,
    ground: f64,
    pixel: [f64; 2],
    pixel_error: f64,
}

/// One camera of `t07` through the pipeline, scored against the truth.
struct CameraRun {
    /// Each vehicle track: (first frame, last frame, frames reported).
    tracks: std::collections::BTreeMap<u64, (u64, u64, u64)>,
    visible: usize,
    found: usize,
    /// Reported tires, and those that matched no visible tire.
    reported: usize,
    unmatched: usize,
    /// Contact pixel error of each found tire (px).
    pixel_err: Vec<f64>,
    /// The points within 30 m (ground distance) of the camera.
    near_points: Vec<NearPoint>,
    /// Per 10 m of ground distance: (points in the 90 % ellipse, points).
    honest: std::collections::BTreeMap<u32, (usize, usize)>,
    /// Per 10 m of ground distance: (pixel error px, world error m) of
    /// each point.
    errors: std::collections::BTreeMap<u32, Vec<(f64, f64)>>,
    /// Per 10 m of ground distance: the signed errors (du, dv px; ex, ey
    /// m) of each point, for the biases.
    signed: std::collections::BTreeMap<u32, Vec<[f64; 4]>>,
    timings: Vec<deckwatch_proto::message::StageTimings>,
    /// Per 10 m of ground distance, the visible tires not found: (in
    /// frames without a vehicle reported, in frames with one).
    missed: std::collections::BTreeMap<u32, (usize, usize)>,
}

impl CameraRun {
    /// World error of the points within 30 m of the camera (m).
    fn world_err_30(&self) -> Vec<f64> {
        self.near_points.iter().map(|p| p.error).collect()
    }

    fn honest_total(&self) -> (usize, usize) {
        self.honest
            .values()
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
    }

    /// The 10 m bins (with at least 20 points) where fewer than 90 % of
    /// the points lie in their 90 % ellipse, as failures named `label`.
    fn dishonest_bins(&self, label: &str) -> Vec<String> {
        self.honest
            .iter()
            .filter(|(_, (h, n))| *n >= 20 && (*h as f64) < 0.9 * *n as f64)
            .map(|(bin, (h, n))| {
                format!(
                    "{label}: {}–{} m only {h}/{n} in the 90 % ellipse",
                    bin * 10,
                    bin * 10 + 10
                )
            })
            .collect()
    }

    fn report(&self, scenario: &str, cam: u32) {
        let (h, n) = self.honest_total();
        eprintln!(
            "{scenario} cam{cam:02}: tracks (first frame, last, frames) {:?}; {}/{} visible tires found; {}/{} reported tires matched none; contact pixel error p50 {:.2} p95 {:.2} px; world error within 30 m p95 {:.3} max {:.3} m; {h}/{n} in the 90 % ellipse",
            self.tracks,
            self.found,
            self.visible,
            self.unmatched,
            self.reported,
            percentile(self.pixel_err.clone(), 0.5),
            percentile(self.pixel_err.clone(), 0.95),
            percentile(self.world_err_30(), 0.95),
            percentile(self.world_err_30(), 1.0),
        );
        for (bin, (h, n)) in &self.honest {
            let errs = self.errors.get(bin).cloned().unwrap_or_default();
            let px: Vec<f64> = errs.iter().map(|e| e.0).collect();
            let world: Vec<f64> = errs.iter().map(|e| e.1).collect();
            let signed = self.signed.get(bin).cloned().unwrap_or_default();
            let mean =
                |i: usize| signed.iter().map(|s| s[i]).sum::<f64>() / signed.len().max(1) as f64;
            // Along the deck (X, the road) and across it (Y), apart.
            let abs95 = |i: usize| percentile(signed.iter().map(|s| s[i].abs()).collect(), 0.95);
            eprintln!(
                "  {:>2}–{:<2} m: {h}/{n} in the 90 % ellipse ({:.1} %); pixel error p50 {:.2} p95 {:.2} px, mean ({:+.2}, {:+.2}) px; world error p50 {:.3} p95 {:.3} m (|x| p95 {:.3}, |y| p95 {:.3}), mean ({:+.3}, {:+.3}) m",
                bin * 10,
                bin * 10 + 10,
                100.0 * *h as f64 / (*n).max(1) as f64,
                percentile(px.clone(), 0.5),
                percentile(px, 0.95),
                mean(0),
                mean(1),
                percentile(world.clone(), 0.5),
                percentile(world, 0.95),
                abs95(2),
                abs95(3),
                mean(2),
                mean(3),
            );
        }
        for (bin, (no_vehicle, with_vehicle)) in &self.missed {
            eprintln!(
                "  {:>2}–{:<2} m: {} visible tires not found, {no_vehicle} in frames without a vehicle reported",
                bin * 10,
                bin * 10 + 10,
                no_vehicle + with_vehicle
            );
        }
        let mut worst = self.near_points.clone();
        worst.sort_by(|a, b| b.error.total_cmp(&a.error));
        for p in worst.iter().take(WORST_SHOWN) {
            eprintln!(
                "  worst within 30 m: {:.3} m ({:+.3}, {:+.3}) at frame {}, axle {} {}, {:.1} m away, at ({:.1}, {:.1}) px, pixel error {:.2} px",
                p.error,
                p.signed[0],
                p.signed[1],
                p.frame,
                p.axle,
                p.side,
                p.ground,
                p.pixel[0],
                p.pixel[1],
                p.pixel_error
            );
        }
    }
}

/// Every tire is stamped with its own row's time, exactly: the frame's
/// GPS time plus the row's offset under the camera's shutter.
fn run_camera(scenario: &str, cam: u32) -> CameraRun {
    run_camera_with(scenario, cam, Sensor::GLOBAL)
}

fn run_camera_with(scenario: &str, cam: u32, sensor: Sensor) -> CameraRun {
    let vehicles = vehicle_model();
    let tires = tire_model();
    let mut stream = DecodedStream::new(scenario, cam, DEFAULT_SWAY_DEG).with_sensor(sensor);
    let rig = stream.rig.clone();
    let motions = stream.motions.clone();
    let fx = rig.camera_config().intrinsics.fx;
    let mut pipeline = Pipeline::new(
        rig.camera_config(),
        vehicles,
        tires,
        PipelineParams::default(),
    );
    let mut run = CameraRun {
        tracks: Default::default(),
        visible: 0,
        found: 0,
        reported: 0,
        unmatched: 0,
        pixel_err: Vec::new(),
        near_points: Vec::new(),
        honest: Default::default(),
        errors: Default::default(),
        signed: Default::default(),
        timings: Vec::new(),
        missed: Default::default(),
    };
    for k in 0..stream.frame_count() {
        let image = stream.next(k);
        let t = rig.frame_time(k);
        let msg = pipeline
            .process(&Frame {
                frame: k,
                width: 1280,
                height: 720,
                rgb: stream.rgb.clone(),
                capture_ns: (t * 1e9) as i64,
                host_ns: None,
                gps: Some(GpsStamp {
                    gps_ns: (t * 1e9) as i64,
                    sync: SyncState::Locked,
                    sigma_ns: 1000,
                }),
            })
            .unwrap();
        assert_eq!(msg.frame, k);
        if !msg.static_deck {
            run.timings.push(msg.timings_ms);
        }
        for v in &msg.vehicles {
            let e = run.tracks.entry(v.track).or_insert((k, k, 0));
            e.1 = k;
            e.2 += 1;
        }
        let reported: Vec<_> = msg.vehicles.iter().flat_map(|v| v.tires.iter()).collect();
        for r in &reported {
            let row_ns = sensor.row_offset_ns(r.pixel[1], 720);
            assert_eq!(
                r.time_ns,
                Some(msg.gps_ns + row_ns),
                "frame {k}, pixel {:?}",
                r.pixel
            );
        }
        let truth: Vec<_> = pixel_truth(&rig, k, t, &motions, &image)
            .into_iter()
            .filter(|p| p.visible)
            .collect();
        // Found: a reported tire within the tire's own radius in the image
        // (a fixed 15 px hid the near tires' worst points, which are tens of
        // pixels off), and at least 15 px far away; one to one, closest
        // pairs first (far away a tandem's two tires lie within each
        // other's radius, and one reported point must not count for both).
        let mut pairs = Vec::new();
        for (i, p) in truth.iter().enumerate() {
            let (u, v) = (p.u.unwrap(), p.v.unwrap());
            let radius_px = (fx * TIRE_RADIUS_M / p.depth_m).max(15.0);
            for (j, r) in reported.iter().enumerate() {
                let d = (r.pixel[0] - u).hypot(r.pixel[1] - v);
                if d <= radius_px {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut matched = vec![None; truth.len()];
        let mut taken = vec![false; reported.len()];
        for (d, i, j) in pairs {
            if matched[i].is_none() && !taken[j] {
                matched[i] = Some((d, reported[j]));
                taken[j] = true;
            }
        }
        run.unmatched += taken.iter().filter(|t| !**t).count();
        run.reported += reported.len();
        for (p, best) in truth.iter().zip(matched) {
            let (u, v) = (p.u.unwrap(), p.v.unwrap());
            run.visible += 1;
            let Some((d, r)) = best else {
                let ground = (p.truth.x - rig.nominal.position[0])
                    .hypot(p.truth.y - rig.nominal.position[1]);
                let e = run.missed.entry((ground / 10.0) as u32).or_default();
                if msg.vehicles.is_empty() {
                    e.0 += 1;
                } else {
                    e.1 += 1;
                }
                continue;
            };
            run.found += 1;
            run.pixel_err.push(d);
            if let Some(w) = &r.world {
                let (ex, ey) = (w.x - p.truth.x, w.y - p.truth.y);
                let c = w.cov;
                let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
                let m2 = (ex * ex * c[1][1] - 2.0 * ex * ey * c[0][1] + ey * ey * c[0][0]) / det;
                let ground = (p.truth.x - rig.nominal.position[0])
                    .hypot(p.truth.y - rig.nominal.position[1]);
                let bin = run.honest.entry((ground / 10.0) as u32).or_default();
                bin.1 += 1;
                if m2 < 4.61 {
                    bin.0 += 1;
                }
                let bin = (ground / 10.0) as u32;
                run.errors.entry(bin).or_default().push((d, ex.hypot(ey)));
                run.signed
                    .entry(bin)
                    .or_default()
                    .push([r.pixel[0] - u, r.pixel[1] - v, ex, ey]);
                if ground <= 30.0 {
                    run.near_points.push(NearPoint {
                        error: ex.hypot(ey),
                        signed: [ex, ey],
                        frame: k,
                        axle: p.truth.axle,
                        side: format!("{:?}", p.truth.side),
                        ground,
                        pixel: [u, v],
                        pixel_error: d,
                    });
                }
            }
        }
    }
    run
}

/// Under a Pi camera's rolling shutter (20 ms readout).
#[test]
fn t07_camera_4_one_truck_one_track_and_its_tires_on_the_deck() {
    let cam = 4;
    let run = run_camera_with("t07", cam, Sensor::rolling(20.0));
    run.report("t07", cam);
    let med = |f: fn(&deckwatch_proto::message::StageTimings) -> f64| {
        percentile(run.timings.iter().map(f).collect(), 0.5)
    };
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
    assert_eq!(run.tracks.len(), 1, "tracks {:?}", run.tracks);
    assert!(run.found > 0, "no tire found");
}

/// The perception issue's bars for contact points on `t07` cameras 4 and
/// 6: pixel error against the exact projection ≤ 3 px p95; world error of
/// points within 30 m of the camera ≤ 10 cm p95 and ≤ 33 cm max; at every
/// range (10 m bins with at least 20 points) at least 90 % of the points
/// inside their covariance's 90 % ellipse. About a minute per camera.
#[test]
#[ignore = "the contact-point bars, on two cameras: run with --ignored"]
fn t07_cameras_4_and_6_contact_points_meet_the_bars() {
    let mut failures = Vec::new();
    for cam in [4, 6] {
        let run = run_camera("t07", cam);
        run.report("t07", cam);
        let px95 = percentile(run.pixel_err.clone(), 0.95);
        let w95 = percentile(run.world_err_30(), 0.95);
        let wmax = percentile(run.world_err_30(), 1.0);
        if px95 > 3.0 {
            failures.push(format!("cam{cam:02}: pixel p95 {px95:.2} px > 3"));
        }
        if w95 > 0.10 || wmax > 0.33 {
            failures.push(format!(
                "cam{cam:02}: within 30 m p95 {w95:.3} m (≤ 0.10), max {wmax:.3} m (≤ 0.33)"
            ));
        }
        failures.extend(run.dishonest_bins(&format!("cam{cam:02}")));
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

/// The same report on any cameras of any presets:
/// `DECKWATCH_PIPELINE_CAMERAS="t09:5,t09:7"` (scenario:camera, comma
/// separated; the default), and on each the bars every camera must meet:
/// tires found, and at every range (10 m bins with at least 20 points) at
/// least 90 % of the points inside their covariance's 90 % ellipse.
#[test]
#[ignore = "a report on chosen cameras, a minute each: run with --ignored"]
fn chosen_cameras_contact_points_are_honest() {
    let mut failures = Vec::new();
    for (scenario, cam) in chosen_cameras("DECKWATCH_PIPELINE_CAMERAS", "t09:5,t09:7") {
        let (scenario, item) = (scenario.as_str(), format!("{scenario}:{cam}"));
        let run = run_camera(scenario, cam);
        run.report(scenario, cam);
        if run.found == 0 {
            failures.push(format!("{item}: no tire found"));
        }
        failures.extend(run.dishonest_bins(&item));
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}
