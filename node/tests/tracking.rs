#![allow(clippy::unwrap_used)]

//! Deep SORT with the vehicle model on every Table 5.1 scenario and every
//! camera (rendered with sway, H.264-encoded and decoded): each truck keeps
//! one track id while it is in view (no identity switches), and no track
//! confirmed on something that is not a vehicle lasts more than `n_init`
//! frames. The truth of a track's box is, of the vehicles covering a
//! fifth of it in the render's id buffer, the one whose visible extent it
//! fits best. Long (13 scenarios × 16 cameras):
//! run with `--ignored`; `SCENARIOS=t08,t09` and `CAMERAS=4,6` restrict it.

mod common;

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use common::{vehicle_model, DecodedStream};
use deckwatch_node::detect::yolo::{BoxXyxy, DecodeParams, Region, Rgb};
use deckwatch_node::track::appearance::{ColourHistogram, Embedder};
use deckwatch_node::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};
use deckwatch_sim::mesh::decode_id;
use deckwatch_sim::render::Image;
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{vehicles_at, DEFAULT_SWAY_DEG};

/// Each present vehicle's visible extent in the render's id buffer:
/// (motion index, bounding box of its pixels).
fn visible_extents(image: &Image, present: &[usize]) -> Vec<(usize, BoxXyxy)> {
    let mut ext: HashMap<usize, BoxXyxy> = HashMap::new();
    for y in 0..720 {
        for x in 0..1280 {
            if let Some((v, _)) = decode_id(image.id[y * 1280 + x]) {
                if let Some(&m) = present.get(v) {
                    let (xf, yf) = (x as f32, y as f32);
                    let e = ext.entry(m).or_insert(BoxXyxy {
                        x1: xf,
                        y1: yf,
                        x2: xf + 1.0,
                        y2: yf + 1.0,
                    });
                    e.x1 = e.x1.min(xf);
                    e.y1 = e.y1.min(yf);
                    e.x2 = e.x2.max(xf + 1.0);
                    e.y2 = e.y2.max(yf + 1.0);
                }
            }
        }
    }
    let mut ext: Vec<_> = ext.into_iter().collect();
    ext.sort_by_key(|e| e.0);
    ext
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
        let extents = visible_extents(&image, &present);
        for t in tracker.tracks() {
            if t.state != TrackState::Confirmed || t.time_since_update != 0 {
                continue;
            }
            seen.insert(t.id);
            match truth_of(&image, &present, &extents, &t.bbox) {
                Some(m) => {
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
                    "{scen} cam{cam:02}: {} confirmed tracks, {} identity switches, {} phantoms",
                    o.tracks,
                    o.switches.len(),
                    o.phantoms.len()
                );
                for line in o.switches.iter().chain(&o.phantoms) {
                    eprintln!("  {line}");
                }
                results.lock().unwrap().push(o);
            });
        }
    });
    let results = results.into_inner().unwrap();
    let switches: Vec<&String> = results.iter().flat_map(|o| &o.switches).collect();
    let phantoms: Vec<&String> = results.iter().flat_map(|o| &o.phantoms).collect();
    assert!(
        switches.is_empty() && phantoms.is_empty(),
        "{} identity switches, {} phantoms: {:?} {:?}",
        switches.len(),
        phantoms.len(),
        switches.iter().take(10).collect::<Vec<_>>(),
        phantoms.iter().take(10).collect::<Vec<_>>()
    );
}
