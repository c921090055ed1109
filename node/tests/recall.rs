#![allow(clippy::unwrap_used)]

//! The models' recall on Table 5.1 test renders, in Rust: `t07` cameras 4
//! and 6 and every camera of `t09` (two trucks passing), rendered with
//! sway, H.264-encoded and decoded; the vehicle model on each frame, the
//! tire model on each vehicle's crop (box grown by 10 %). A visible
//! ground-truth contact point counts as found when a tire box grown by
//! 2 px contains it — the rule of `models/train/recipe.py check`. Bar:
//! ≥ 95 % per camera. Long (≈ 10 min on 2 cores): run with `--ignored`.

mod common;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use common::{tire_model, vehicle_model, DecodedStream};
use deckwatch_node::detect::yolo::DecodeParams;
use deckwatch_node::image::{Region, Rgb};
use deckwatch_sim::record::pixel_truth;
use deckwatch_sim::scene::DEFAULT_SWAY_DEG;

fn recall(scenario: &str, cam: u32) -> (usize, usize) {
    let mut vehicles = vehicle_model();
    let mut tires = tire_model();
    let params = DecodeParams::default();
    let mut stream = DecodedStream::new(scenario, cam, DEFAULT_SWAY_DEG);
    let rig = stream.rig.clone();
    let motions = stream.motions.clone();
    let (mut visible, mut found) = (0, 0);
    for k in 0..stream.frame_count() {
        let image = stream.next(k);
        let truth: Vec<(f64, f64)> = pixel_truth(&rig, k, rig.frame_time(k), &motions, &image)
            .into_iter()
            .filter(|p| p.visible)
            .map(|p| (p.u.unwrap() + 0.5, p.v.unwrap() + 0.5))
            .collect();
        if truth.is_empty() {
            continue;
        }
        let img = Rgb::new(1280, 720, &stream.rgb).unwrap();
        let mut boxes = Vec::new();
        for v in vehicles.detect(&img, Region::whole(&img), &params).unwrap() {
            let Some(region) = Region::around(&v.bbox, 0.1, 1280, 720) else {
                continue;
            };
            if region.width < 8 || region.height < 8 {
                continue;
            }
            boxes.extend(
                tires
                    .detect(&img, region, &params)
                    .unwrap()
                    .into_iter()
                    .map(|t| t.bbox),
            );
        }
        for (u, v) in truth {
            visible += 1;
            let (u, v) = (u as f32, v as f32);
            if boxes
                .iter()
                .any(|b| b.x1 - 2.0 <= u && u <= b.x2 + 2.0 && b.y1 - 2.0 <= v && v <= b.y2 + 2.0)
            {
                found += 1;
            }
        }
    }
    (found, visible)
}

#[test]
#[ignore = "acceptance of the models on Table 5.1 renders (≈ 10 min): run with --ignored"]
fn visible_tires_are_detected_on_t07_and_t09() {
    let jobs: Vec<(&str, u32)> = [("t07", 4), ("t07", 6)]
        .into_iter()
        .chain((0..16).map(|c| ("t09", c)))
        .collect();
    let next = AtomicUsize::new(0);
    let out = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&(scen, cam)) = jobs.get(i) else {
                    break;
                };
                let r = recall(scen, cam);
                out.lock().unwrap().push((scen, cam, r));
            });
        }
    });
    let mut results = out.into_inner().unwrap();
    results.sort();
    let mut failures = Vec::new();
    for (scen, cam, (found, visible)) in &results {
        let r = *found as f64 / (*visible).max(1) as f64;
        eprintln!(
            "{scen} cam{cam:02}: {found}/{visible} visible tires detected ({:.1} %)",
            r * 100.0
        );
        if r < 0.95 {
            failures.push(format!("{scen} cam{cam:02} {:.1} %", r * 100.0));
        }
    }
    assert!(
        failures.is_empty(),
        "recall below 95 %: {}",
        failures.join(", ")
    );
}
