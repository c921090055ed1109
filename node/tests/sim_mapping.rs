#![allow(clippy::unwrap_used)]

//! Phase 1 on the virtual test bridge: the tracked homography of every
//! frame of real rendered, H.264-encoded and decoded streams, scored against
//! the simulator's exact truth.

mod common;

use common::{percentile, DecodedStream};
use deckwatch_node::deck::mapping::{DeckMapper, MapperParams};
use deckwatch_node::deck::tracker::LandmarkState;
use deckwatch_node::image::{rgb_to_gray, Gray};
use deckwatch_proto::message::MappingState;
use deckwatch_proto::Sensor;
use deckwatch_sim::bridge::CAMERA_COUNT;
use deckwatch_sim::math::v3;
use deckwatch_sim::mesh::decode_id;
use deckwatch_sim::record::pixel_truth;
use deckwatch_sim::scene::DEFAULT_SWAY_DEG;

/// χ²(2) 90 % quantile.
const CHI2_90: f64 = 4.61;

#[derive(Debug, Default, Clone)]
struct Scores {
    /// (ground distance m, error m, squared Mahalanobis error)
    points: Vec<(f64, f64, f64)>,
    /// Longest run of frames a landmark was not trusted while in view and uncovered.
    longest_unexplained_loss: u64,
    longest_loss_landmark: String,
    /// Landmarks covered by a vehicle but still trusted, with their pixel error.
    dragged: Vec<f64>,
    covered_frames: u64,
    /// Covered landmark-frames flagged as not trusted.
    covered_flagged: u64,
    not_good_frames: u64,
    /// Landmark templates recaptured.
    recaptures: u32,
}

impl Scores {
    /// Errors of the points within 30 m (ground distance) of the camera.
    fn near_errors(&self) -> Vec<f64> {
        self.points
            .iter()
            .filter(|p| p.0 <= 30.0)
            .map(|p| p.1)
            .collect()
    }
}

/// Half the side of the image square Lucas–Kanade reads around a landmark
/// (5×5 window at pyramid level 2, with the search's margin), pixels.
const FOOTPRINT: f64 = 16.0;

/// Whether a vehicle or its shadow is within the tracking footprint of
/// pixel `(u, v)`: the landmark's appearance is then not the deck's.
fn disturbed(image: &deckwatch_sim::render::Image, u: f64, v: f64) -> bool {
    let r = FOOTPRINT as i64;
    let (cu, cv) = (u.round() as i64, v.round() as i64);
    (cv - r..=cv + r).any(|y| {
        (cu - r..=cu + r).any(|x| {
            let (x, y) = (x.clamp(0, 1279) as usize, y.clamp(0, 719) as usize);
            let p = y * 1280 + x;
            image.shadow[p] != 0 || decode_id(image.id[p]).is_some()
        })
    })
}

/// The first `frames` frames of `scenario` on camera `cam`.
fn run_frames(scenario: &str, cam: u32, sway: f64, frames: u64) -> Scores {
    run_with(
        scenario,
        cam,
        sway,
        frames,
        MapperParams::default(),
        Sensor::GLOBAL,
    )
}

/// Under a rolling shutter the truth of each point is where it was when
/// its row was exposed ([`pixel_truth`]); the mapping is fitted to the
/// landmarks as each was seen at its own row.
fn run_with(
    scenario: &str,
    cam: u32,
    sway: f64,
    frames: u64,
    params: MapperParams,
    sensor: Sensor,
) -> Scores {
    let mut stream = DecodedStream::new(scenario, cam, sway).with_sensor(sensor);
    let rig = stream.rig.clone();
    let motions = stream.motions.clone();
    let mut cfg = rig.camera_config();
    // Score the landmarks the mapper tracks (its indices refer to them).
    cfg.landmarks =
        deckwatch_node::deck::mapping::spread_subset(&cfg.landmarks, params.max_landmarks)
            .into_iter()
            .map(|i| cfg.landmarks[i].clone())
            .collect();
    let mut gray = Vec::new();
    let mut mapper: Option<DeckMapper> = None;
    let mut scores = Scores::default();
    let mut streak = vec![0u64; cfg.landmarks.len()];
    for k in 0..stream.frame_count().min(frames) {
        let t = rig.frame_time(k);
        let image = stream.next(k);
        let rgb = &stream.rgb;
        rgb_to_gray(rgb, &mut gray);
        let g = Gray::new(1280, 720, &gray).unwrap();
        let m = mapper.get_or_insert_with(|| DeckMapper::new(&cfg, g, params).unwrap());
        let mapping = m.process(g);
        let unusable = m.unusable_landmarks();
        if mapping.quality != MappingState::Good {
            scores.not_good_frames += 1;
        }
        let debug = std::env::var("DEBUG_FRAMES").is_ok();
        if debug {
            let ids: Vec<&str> = mapping
                .trusted
                .iter()
                .map(|&i| cfg.landmarks[i].id.as_str())
                .collect();
            eprintln!("cam{cam:02} frame {k}: trusted {}", ids.join(" "));
        }
        // Landmarks: covered ones must not be trusted at a wrong place; one
        // in view with nothing but deck in its tracking window must not stay
        // untrusted for long.
        let pose = rig.pose_at(t);
        for (i, l) in cfg.landmarks.iter().enumerate() {
            if unusable.contains(&i) {
                continue;
            }
            let (px, depth) = rig.pixel(&pose, v3(l.world[0], l.world[1], 0.0));
            let Some((u, v)) = px else { continue };
            let inside = depth > 0.0 && u >= 6.0 && v >= 6.0 && u <= 1273.0 && v <= 713.0;
            // The tracker needs its whole window in the image.
            let trackable = depth > 0.0
                && u >= FOOTPRINT
                && v >= FOOTPRINT
                && u <= 1279.0 - FOOTPRINT
                && v <= 719.0 - FOOTPRINT;
            let id = image.id[v.round() as usize * 1280 + u.round() as usize];
            let covered = inside
                && (-3..=3).any(|d: i64| {
                    let (uu, vv) = (
                        (u.round() as i64 + d).clamp(0, 1279) as usize,
                        (v.round() as i64 + d).clamp(0, 719) as usize,
                    );
                    decode_id(image.id[vv * 1280 + uu]).is_some()
                })
                || decode_id(id).is_some();
            let o = &mapping.landmarks[i];
            if covered {
                scores.covered_frames += 1;
                if o.state != LandmarkState::Tracked {
                    scores.covered_flagged += 1;
                } else {
                    let p = o.pixel.unwrap();
                    let off = ((f64::from(p.0) - u).powi(2) + (f64::from(p.1) - v).powi(2)).sqrt();
                    if std::env::var("DEBUG_FRAMES").is_ok() && off > 0.3 {
                        eprintln!(
                            "cam{cam:02} frame {k}: covered {} trusted {off:.2} px off (err {:.1}, fb {:.3})",
                            l.id, o.error, o.fb_error
                        );
                    }
                    scores.dragged.push(off);
                }
                streak[i] = 0;
            } else if trackable && !disturbed(&image, u, v) && o.state != LandmarkState::Tracked {
                streak[i] += 1;
                if streak[i] > scores.longest_unexplained_loss {
                    scores.longest_unexplained_loss = streak[i];
                    scores.longest_loss_landmark = format!(
                        "{} at ({u:.0}, {v:.0}), {:?}, fb {:.2}, err {:.1}",
                        l.id, o.state, o.fb_error, o.error
                    );
                }
            } else {
                streak[i] = 0;
            }
        }
        let mut frame_max: f64 = 0.0;
        for p in pixel_truth(&rig, k, t, &motions, &image) {
            let (Some(u), Some(v)) = (p.u, p.v) else {
                continue;
            };
            if p.depth_m <= 0.0 || !rig.model.contains(u, v) {
                continue;
            }
            let Some(d) = mapping.map(u, v, [[0.0; 2]; 2]) else {
                continue;
            };
            let (ex, ey) = (d.x - p.truth.x, d.y - p.truth.y);
            let c = d.cov;
            let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
            let m2 = (ex * ex * c[1][1] - 2.0 * ex * ey * c[0][1] + ey * ey * c[0][0]) / det;
            let ground = ((p.truth.x - rig.nominal.position[0]).powi(2)
                + (p.truth.y - rig.nominal.position[1]).powi(2))
            .sqrt();
            scores.points.push((ground, (ex * ex + ey * ey).sqrt(), m2));
            if ground <= 30.0 {
                let e = (ex * ex + ey * ey).sqrt();
                frame_max = frame_max.max(e);
                if debug && e > 0.03 {
                    eprintln!(
                        "cam{cam:02} frame {k}: point at ({:.2}, {:.2}), pixel ({u:.1}, {v:.1}), {ground:.1} m away: error {:.2} cm, m² {m2:.1}",
                        p.truth.x, p.truth.y, e * 100.0
                    );
                }
            }
        }
        if debug && frame_max > 0.004 {
            let f = mapping.fit.as_ref().unwrap();
            let worst = f.residuals.iter().copied().fold(0.0, f64::max);
            eprintln!(
                "cam{cam:02} frame {k}: max near error {:.2} cm, {} trusted, rms {:.3} px, worst inlier residual {:.3} px, sigma {:.3}",
                frame_max * 100.0,
                mapping.trusted.len(),
                f.rms,
                worst,
                f.sigma
            );
        }
    }
    if let Some(m) = &mapper {
        scores.recaptures = (0..cfg.landmarks.len()).map(|i| m.recaptures(i)).sum();
    }
    scores
}

fn run_all(scenario: &str, cams: &[u32], sway: f64, sensor: Sensor) -> Vec<(u32, Scores)> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let out = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                let Some(&c) = cams.get(i) else { break };
                let r = run_with(scenario, c, sway, u64::MAX, MapperParams::default(), sensor);
                out.lock().unwrap().push((c, r));
            });
        }
    });
    let mut v = out.into_inner().unwrap();
    v.sort_by_key(|x| x.0);
    v
}

fn check(scenario: &str, results: &[(u32, Scores)]) {
    let all: Vec<(f64, f64, f64)> = results.iter().flat_map(|(_, s)| s.points.clone()).collect();
    let near: Vec<f64> = all.iter().filter(|p| p.0 <= 30.0).map(|p| p.1).collect();
    let p95 = percentile(near.clone(), 0.95);
    let max = percentile(near.clone(), 1.0);
    eprintln!(
        "{scenario}: {} points within 30 m: p95 {:.2} cm, max {:.2} cm",
        near.len(),
        p95 * 100.0,
        max * 100.0
    );
    for (c, s) in results {
        let near = s.near_errors();
        eprintln!(
            "  cam{c:02}: {} near points, max {:.2} cm; longest unexplained loss {} frames ({}); covered {} landmark-frames, {} still trusted (worst {:.2} px); {} frames not good; {} recaptures",
            near.len(),
            percentile(near, 1.0) * 100.0,
            s.longest_unexplained_loss,
            s.longest_loss_landmark,
            s.covered_frames,
            s.dragged.len(),
            percentile(s.dragged.clone(), 1.0),
            s.not_good_frames,
            s.recaptures
        );
    }
    if std::env::var("DEBUG_BINS").is_ok() {
        for (c, s) in results {
            let line: Vec<String> = (0..8)
                .map(|b| {
                    let bin: Vec<f64> = s
                        .points
                        .iter()
                        .filter(|p| p.0 >= 10.0 * b as f64 && p.0 < 10.0 * (b + 1) as f64)
                        .map(|p| p.2)
                        .collect();
                    let ok = bin.iter().filter(|&&m| m < CHI2_90).count();
                    format!("{ok}/{}", bin.len())
                })
                .collect();
            eprintln!(
                "  cam{c:02} within the 90 % ellipse by 10 m bin: {}",
                line.join(" ")
            );
        }
    }
    let mut failures = Vec::new();
    for lo in (0..80).step_by(10) {
        let bin: Vec<f64> = all
            .iter()
            .filter(|p| p.0 >= lo as f64 && p.0 < lo as f64 + 10.0)
            .map(|p| p.2)
            .collect();
        if bin.len() < 20 {
            continue;
        }
        let share = bin.iter().filter(|&&m| m < CHI2_90).count() as f64 / bin.len() as f64;
        let q90 = percentile(bin.clone(), 0.9);
        eprintln!(
            "  {lo}–{} m: {} points, {:.1} % within the 90 % ellipse (it would take {:.2}× the covariance's σ)",
            lo + 10,
            bin.len(),
            share * 100.0,
            (q90 / CHI2_90).sqrt()
        );
        if share < 0.9 {
            failures.push(format!(
                "{scenario}: at {lo}–{} m only {:.1} % of errors inside the covariance's 90 % ellipse",
                lo + 10,
                share * 100.0
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
    assert!(
        near.len() > 500,
        "{scenario}: too few near points ({})",
        near.len()
    );
    assert!(p95 <= 0.02, "{scenario}: p95 {p95} m");
    assert!(max <= 0.05, "{scenario}: max {max} m");
    for (c, s) in results {
        assert!(
            s.longest_unexplained_loss <= 30,
            "{scenario} cam{c:02}: a landmark was lost {} frames",
            s.longest_unexplained_loss
        );
        assert!(
            s.dragged.iter().all(|&e| e < 1.0),
            "{scenario} cam{c:02}: a covered landmark was trusted {:?} px off",
            s.dragged
        );
    }
}

/// The acceptance test of phase 1 (≈ 2 min on 2 cores), under the rolling
/// shutter of a Pi camera (20 ms readout): the pose is fitted to the
/// landmarks carried to the frame's time by the camera's turn during the
/// readout ([`deckwatch_node::deck::readout`]), and holds the bars of a
/// global shutter.
#[test]
fn t07_all_cameras_with_sway_under_a_rolling_shutter() {
    let cams: Vec<u32> = (0..CAMERA_COUNT as u32).collect();
    let rolling = Sensor::rolling(20.0);
    check("t07", &run_all("t07", &cams, DEFAULT_SWAY_DEG, rolling));
}

/// The acceptance test of phase 1 with a lane change (≈ 4 min on 2 cores).
#[test]
fn t13_all_cameras_with_sway() {
    let cams: Vec<u32> = (0..CAMERA_COUNT as u32).collect();
    check(
        "t13",
        &run_all("t13", &cams, DEFAULT_SWAY_DEG, Sensor::GLOBAL),
    );
}

#[test]
fn without_sway_the_near_range_error_is_below_a_centimetre() {
    let results = run_all("t07", &[4, 6], 0.0, Sensor::GLOBAL);
    let near: Vec<f64> = results
        .iter()
        .flat_map(|(_, s)| s.points.iter().filter(|p| p.0 <= 30.0).map(|p| p.1))
        .collect();
    assert!(near.len() > 100, "{} near points", near.len());
    let max = percentile(near.clone(), 1.0);
    eprintln!(
        "no sway: {} near points, max error {:.3} cm",
        near.len(),
        max * 100.0
    );
    assert!(max < 0.01, "max near-range error {max} m without sway");
}

/// Camera 0 while the truck enters: it drives between the camera and the
/// far (south) row of landmarks and hides all of them for a while, and
/// covers near ones of the north row. The covered landmarks must be flagged,
/// and the mapping from the rest must stay within the near-range bounds.
#[test]
fn a_truck_covering_landmarks_is_flagged_and_the_mapping_holds() {
    let s = run_frames("t07", 0, DEFAULT_SWAY_DEG, 40);
    let near = s.near_errors();
    let (p95, max) = (
        percentile(near.clone(), 0.95),
        percentile(near.clone(), 1.0),
    );
    eprintln!(
        "cam00 frames 0–39: {} covered landmark-frames, {} flagged, {} trusted (worst {:.2} px); {} near points, p95 {:.2} cm, max {:.2} cm",
        s.covered_frames,
        s.covered_flagged,
        s.dragged.len(),
        percentile(s.dragged.clone(), 1.0),
        near.len(),
        p95 * 100.0,
        max * 100.0
    );
    assert!(
        s.covered_frames >= 200,
        "only {} covered landmark-frames",
        s.covered_frames
    );
    assert!(
        s.dragged.iter().all(|&e| e < 1.0),
        "covered landmarks trusted off their place: {:?} px",
        s.dragged
    );
    assert!(near.len() > 100, "{} near points", near.len());
    assert!(p95 <= 0.02, "p95 {p95} m");
    assert!(max <= 0.05, "max {max} m");
}

#[test]
#[ignore = "diagnostic: CAM=4 SWAY=0.35 MAX_LANDMARKS=16 READOUT_MS=20 DEBUG_FRAMES=1 prints per-frame fit quality"]
fn debug_one_camera() {
    let cam: u32 = std::env::var("CAM")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(4);
    let sway: f64 = std::env::var("SWAY")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(0.0);
    let max_landmarks: usize = std::env::var("MAX_LANDMARKS")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let sensor = std::env::var("READOUT_MS")
        .ok()
        .and_then(|c| c.parse().ok())
        .map_or(Sensor::GLOBAL, Sensor::rolling);
    let params = MapperParams {
        max_landmarks,
        ..MapperParams::default()
    };
    let s = run_with("t07", cam, sway, u64::MAX, params, sensor);
    let near = s.near_errors();
    eprintln!(
        "cam{cam:02} (max_landmarks {max_landmarks}): {} near, p95 {:.2} cm, max {:.2} cm",
        near.len(),
        percentile(near.clone(), 0.95) * 100.0,
        percentile(near, 1.0) * 100.0
    );
}
