#![allow(clippy::unwrap_used)]

//! Deep SORT with the vehicle model on every Table 5.1 scenario and every
//! camera (rendered with sway, H.264-encoded and decoded): each truck keeps
//! one track id while it is in view (no identity switches), and no track
//! confirmed on something that is not a vehicle lasts more than `n_init`
//! frames. The truth of a track's box is, of the vehicles covering a
//! fifth of it in the render's id buffer, the one whose visible extent it
//! fits best. And no truck goes untracked: on at least 90 % of the frames
//! where it is well in view (its visible extent at least 80 px tall, clear
//! of the frame's edges, and at least a third of that box its own pixels),
//! less the `n_init` that confirm its track, a confirmed track is on it.
//! Long (13 scenarios × 16 cameras):
//! run with `--ignored`; `SCENARIOS=t08,t09` and `CAMERAS=4,6` restrict it.

mod common;

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use common::{vehicle_model, DecodedStream};
use deckwatch_node::detect::yolo::DecodeParams;
use deckwatch_node::image::{BoxXyxy, Region, Rgb};
use deckwatch_node::track::appearance::{ColourHistogram, Embedder};
use deckwatch_node::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};
use deckwatch_sim::mesh::decode_id;
use deckwatch_sim::render::Image;
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{vehicles_at, DEFAULT_SWAY_DEG};

/// Each present vehicle's visible extent in the render's id buffer:
/// (motion index, bounding box of its pixels, how many pixels).
fn visible_pixels(image: &Image, present: &[usize]) -> Vec<(usize, BoxXyxy, usize)> {
    let mut ext: HashMap<usize, (BoxXyxy, usize)> = HashMap::new();
    for y in 0..720 {
        for x in 0..1280 {
            if let Some((v, _)) = decode_id(image.id[y * 1280 + x]) {
                if let Some(&m) = present.get(v) {
                    let (xf, yf) = (x as f32, y as f32);
                    let (e, n) = ext.entry(m).or_insert((
                        BoxXyxy {
                            x1: xf,
                            y1: yf,
                            x2: xf + 1.0,
                            y2: yf + 1.0,
                        },
                        0,
                    ));
                    e.x1 = e.x1.min(xf);
                    e.y1 = e.y1.min(yf);
                    e.x2 = e.x2.max(xf + 1.0);
                    e.y2 = e.y2.max(yf + 1.0);
                    *n += 1;
                }
            }
        }
    }
    let mut ext: Vec<_> = ext.into_iter().map(|(m, (b, n))| (m, b, n)).collect();
    ext.sort_by_key(|e| e.0);
    ext
}

/// A vehicle is well in view when its visible extent is at least this tall
/// (px; a truck within about 30 m of a test camera)…
const IN_VIEW_MIN_HEIGHT_PX: f32 = 80.0;
/// …clear of the frame's edges by this much…
const IN_VIEW_EDGE_PX: f32 = 2.0;
/// …and at least this share of that box is its own pixels (not mostly
/// hidden behind another vehicle).
const IN_VIEW_MIN_FILL: f32 = 1.0 / 3.0;
/// On at least this share of the frames it is well in view, less the
/// `n_init` frames that go to confirming its track, a confirmed track is
/// on it.
const MIN_TRACKED_SHARE: f64 = 0.9;

fn well_in_view(b: &BoxXyxy, pixels: usize) -> bool {
    let area = (b.x2 - b.x1) * (b.y2 - b.y1);
    b.y2 - b.y1 >= IN_VIEW_MIN_HEIGHT_PX
        && b.x1 >= IN_VIEW_EDGE_PX
        && b.y1 >= IN_VIEW_EDGE_PX
        && b.x2 <= 1280.0 - IN_VIEW_EDGE_PX
        && b.y2 <= 720.0 - IN_VIEW_EDGE_PX
        && pixels as f32 >= IN_VIEW_MIN_FILL * area
}

/// The scripted vehicle (motion index) box `b` is on: of the vehicles
/// that cover a fifth of the box, the one whose visible extent it fits
/// best (IoU). Not the one most of its pixels show: a box that fits a
/// truck half hidden behind a nearer one holds more of the nearer one's
/// pixels than of its own.
fn truth_of(
    image: &Image,
    present: &[usize],
    extents: &[(usize, BoxXyxy)],
    b: &BoxXyxy,
) -> Option<usize> {
    let mut votes: HashMap<usize, usize> = HashMap::new();
    let (x0, y0) = (b.x1.max(0.0) as usize, b.y1.max(0.0) as usize);
    let (x1, y1) = (
        (b.x2.max(0.0) as usize).min(1280),
        (b.y2.max(0.0) as usize).min(720),
    );
    let mut n = 0;
    for y in y0..y1 {
        for x in x0..x1 {
            n += 1;
            if let Some((v, _)) = decode_id(image.id[y * 1280 + x]) {
                if let Some(&m) = present.get(v) {
                    *votes.entry(m).or_default() += 1;
                }
            }
        }
    }
    extents
        .iter()
        .filter(|(m, _)| votes.get(m).is_some_and(|&c| c * 5 >= n))
        .map(|(m, e)| (*m, e.iou(b)))
        .max_by(|a, c| a.1.total_cmp(&c.1).then(c.0.cmp(&a.0)))
        .map(|(m, _)| m)
}

#[derive(Debug, Default)]
struct Outcome {
    switches: Vec<String>,
    phantoms: Vec<String>,
    /// Trucks tracked on too few of the frames they are well in view.
    untracked: Vec<String>,
    /// Per vehicle: frames tracked of those it is well in view.
    coverage: Vec<String>,
    tracks: usize,
}

fn run(scenario: &str, cam: u32) -> Outcome {
    let mut vehicles = vehicle_model();
    let params = DecodeParams::default();
    let ds_params = DeepSortParams::default();
    let mut tracker = DeepSort::new(ds_params);
    let mut emb = ColourHistogram::default();
    let mut stream = DecodedStream::new(scenario, cam, DEFAULT_SWAY_DEG);
    let motions = stream.motions.clone();
    let rig = stream.rig.clone();
    let mut owner: HashMap<usize, u64> = HashMap::new();
    let mut phantom_run: HashMap<u64, u32> = HashMap::new();
    let mut out = Outcome::default();
    let mut seen = std::collections::BTreeSet::new();
    // Per vehicle: frames well in view, and of those, frames tracked.
    let mut coverage: std::collections::BTreeMap<usize, (usize, usize)> = Default::default();
    for k in 0..stream.frame_count() {
        let image = stream.next(k);
        let present: Vec<usize> = vehicles_at(&motions, rig.frame_time(k))
            .into_iter()
            .map(|(i, _)| i)
            .collect();
        let img = Rgb::new(1280, 720, &stream.rgb).unwrap();
        let dets = vehicles.detect(&img, Region::whole(&img), &params).unwrap();
        let feats = emb.embed(&img, &dets.iter().map(|d| d.bbox).collect::<Vec<_>>());
        let inputs = TrackInput::from_detections(&dets, feats);
        tracker.update(&inputs);
        let pixels = visible_pixels(&image, &present);
        let extents: Vec<(usize, BoxXyxy)> = pixels.iter().map(|&(m, b, _)| (m, b)).collect();
        let in_view: Vec<usize> = pixels
            .iter()
            .filter(|(_, b, n)| well_in_view(b, *n))
            .map(|&(m, _, _)| m)
            .collect();
        let mut on: std::collections::BTreeSet<usize> = std::collections::BTreeSet::new();
        for t in tracker.tracks() {
            if t.state != TrackState::Confirmed || t.time_since_update != 0 {
                continue;
            }
            seen.insert(t.id);
            match truth_of(&image, &present, &extents, &t.bbox) {
                Some(m) => {
                    on.insert(m);
                    phantom_run.remove(&t.id);
                    let prev = *owner.entry(m).or_insert(t.id);
                    if prev != t.id {
                        out.switches.push(format!(
                            "{scenario} cam{cam:02} frame {k}: vehicle {m} track {prev} -> {}",
                            t.id
                        ));
                        owner.insert(m, t.id);
                    }
                }
                None => {
                    let r = phantom_run.entry(t.id).or_default();
                    *r += 1;
                    if *r == ds_params.n_init + 1 {
                        out.phantoms.push(format!(
                            "{scenario} cam{cam:02} frame {k}: track {} on no vehicle for {} frames",
                            t.id, r
                        ));
                    }
                }
            }
        }
        for m in in_view {
            let c = coverage.entry(m).or_insert((0usize, 0usize));
            c.0 += 1;
            c.1 += usize::from(on.contains(&m));
        }
    }
    for (m, (frames, tracked)) in coverage {
        out.coverage.push(format!("vehicle {m} {tracked}/{frames}"));
        if ((tracked + ds_params.n_init as usize) as f64) < MIN_TRACKED_SHARE * frames as f64 {
            out.untracked.push(format!(
                "{scenario} cam{cam:02}: vehicle {m} tracked on {tracked} of the {frames} frames it is well in view"
            ));
        }
    }
    out.tracks = seen.len();
    out
}

#[test]
#[ignore = "acceptance of Deep SORT on all Table 5.1 scenarios and cameras (long): run with --ignored"]
fn every_truck_keeps_one_track_on_every_scenario_and_camera() {
    let wanted: Option<Vec<String>> = std::env::var("SCENARIOS")
        .ok()
        .map(|s| s.split(',').map(str::to_string).collect());
    let cams: Vec<u32> = std::env::var("CAMERAS").map_or_else(
        |_| (0..16).collect(),
        |s| s.split(',').map(|c| c.trim().parse().unwrap()).collect(),
    );
    let jobs: Vec<(String, u32)> = Scenario::presets()
        .map(|(name, _)| name.to_string())
        .filter(|n| wanted.as_ref().is_none_or(|w| w.contains(n)))
        .flat_map(|n| cams.iter().map(move |&c| (n.clone(), c)))
        .collect();
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some((scen, cam)) = jobs.get(i) else {
                    break;
                };
                let o = run(scen, *cam);
                eprintln!(
                    "{scen} cam{cam:02}: {} confirmed tracks, {} identity switches, {} phantoms, {} trucks untracked (tracked / well in view: {})",
                    o.tracks,
                    o.switches.len(),
                    o.phantoms.len(),
                    o.untracked.len(),
                    o.coverage.join(", ")
                );
                for line in o.switches.iter().chain(&o.phantoms).chain(&o.untracked) {
                    eprintln!("  {line}");
                }
                results.lock().unwrap().push(o);
            });
        }
    });
    let results = results.into_inner().unwrap();
    let switches: Vec<&String> = results.iter().flat_map(|o| &o.switches).collect();
    let phantoms: Vec<&String> = results.iter().flat_map(|o| &o.phantoms).collect();
    let untracked: Vec<&String> = results.iter().flat_map(|o| &o.untracked).collect();
    assert!(
        switches.is_empty() && phantoms.is_empty() && untracked.is_empty(),
        "{} identity switches, {} phantoms, {} trucks untracked: {:?} {:?} {:?}",
        switches.len(),
        phantoms.len(),
        untracked.len(),
        switches.iter().take(10).collect::<Vec<_>>(),
        phantoms.iter().take(10).collect::<Vec<_>>(),
        untracked.iter().take(10).collect::<Vec<_>>()
    );
}
