#![allow(clippy::unwrap_used)]

//! The contact rule on the renderer's exact tire masks (its object-id
//! buffer), on `t07` cameras 4 and 6 (and, `--ignored`, on chosen
//! cameras): what the rule itself gets wrong, apart from what the tire
//! model gets wrong. Needs no models.
//!
//! It also holds the simulator to its truth: the truth's contact point is
//! under the axle on a round tire, so a tire drawn with too few facets
//! (16 gave a flat bottom 20 cm long, touching the road up to 10 cm ahead
//! of or behind the axle) fails here, within 10 m of the camera first.

mod common;

use std::collections::BTreeMap;

use common::chosen_cameras;

use deckwatch_node::image::{Mask, Region, Rgb};
use deckwatch_node::tires::contact::{contact_point_on, EdgeSnap};
use deckwatch_sim::math::v3;
use deckwatch_sim::mesh::decode_id;
use deckwatch_sim::record::{pixel_truth, render_frame};
use deckwatch_sim::render::{Image, Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

/// The binary mask of every tire id in the image.
fn tire_masks(img: &Image) -> BTreeMap<u16, Mask> {
    let mut bounds: BTreeMap<u16, (usize, usize, usize, usize)> = BTreeMap::new();
    for (p, &id) in img.id.iter().enumerate() {
        if !matches!(decode_id(id), Some((_, Some(_)))) {
            continue;
        }
        let (x, y) = (p % img.width, p / img.width);
        let b = bounds.entry(id).or_insert((x, y, x, y));
        *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
    }
    bounds
        .into_iter()
        .map(|(id, (x0, y0, x1, y1))| {
            // One pixel of background around the tire.
            let (x0, y0) = (x0.saturating_sub(1), y0.saturating_sub(1));
            let (x1, y1) = ((x1 + 1).min(img.width - 1), (y1 + 1).min(img.height - 1));
            let region = Region {
                x: x0,
                y: y0,
                width: x1 - x0 + 1,
                height: y1 - y0 + 1,
            };
            let mut prob = Vec::with_capacity(region.width * region.height);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    prob.push(if img.id[y * img.width + x] == id {
                        1.0
                    } else {
                        0.0
                    });
                }
            }
            (id, Mask { region, prob })
        })
        .collect()
}

/// Distance (px, OpenCV convention) from `(u, v)` to the nearest pixel of the mask.
fn distance(mask: &Mask, u: f64, v: f64) -> f64 {
    let r = &mask.region;
    let mut best = f64::INFINITY;
    for j in 0..r.height {
        for i in 0..r.width {
            if mask.prob[j * r.width + i] >= 0.5 {
                let d = ((r.x + i) as f64 - u).hypot((r.y + j) as f64 - v);
                best = best.min(d);
            }
        }
    }
    best
}

/// Per 10 m of ground distance with at least 20 points, the rule on the
/// masks alone: pixel error p95 ≤ 3 px within 10 m and ≤ 1.5 px beyond,
/// and a mean signed error (the bias no averaging removes) within 0.3 px
/// on each axis beyond 10 m, 1 px within (where a pixel is a few
/// millimetres of deck: 64 facets leave +0.4–0.6 px down the image there,
/// 1 cm towards the camera).
///
/// With the outline snapped to the rendered image's edge ([`EdgeSnap`],
/// which the pipeline does to the model's coarse masks), an exact mask
/// gets somewhat worse, and this holds it there: p95 ≤ 3.5 px within
/// 10 m and ≤ 2.5 px beyond, bias within 1.2 and 0.8 px. Along the deck
/// at 10–50 m (where a pixel is 5–20 cm of it), the snapped points' mean
/// error is within ±3 cm where the camera sees the tires' faces in shade
/// (camera 6), and within ±10 cm where it sees them in the sun (camera 4):
/// there the snap follows the tire's own shadow beside the contact, which
/// puts the points 4–9 cm towards the camera (the rule that stopped it was
/// not adopted end to end: `docs/experiments.md`, the sunlit face).
#[test]
fn t07_contact_rule_on_exact_masks_is_sharp_and_unbiased() {
    let failures = exact_masks("t07", &[4, 6]);
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

/// The same bars on chosen cameras, each vehicle apart:
/// `DECKWATCH_CONTACT_CAMERAS="t09:5,t09:7"` (scenario:camera, comma
/// separated; default `t07:4,t07:6`, the test above). `t09:5` fails them
/// today: its westbound truck's faces are seen nearly edge-on, where the
/// rule is biased along the road (`docs/node.md`).
#[test]
#[ignore = "a report on chosen cameras, under a minute each: run with --ignored"]
fn chosen_cameras_contact_rule_on_exact_masks() {
    let mut failures = Vec::new();
    for (preset, cam) in chosen_cameras("DECKWATCH_CONTACT_CAMERAS", "t07:4,t07:6") {
        failures.extend(exact_masks(&preset, &[cam]));
    }
    assert!(failures.is_empty(), "{}", failures.join("; "));
}

/// The checks above on scenario `preset`'s `cams`, per vehicle; the failures.
fn exact_masks(preset: &str, cams: &[u32]) -> Vec<String> {
    let mut failures = Vec::new();
    for &cam in cams {
        let scenario = Scenario::preset(preset).unwrap();
        let motions = scenario.motions();
        let rig = Rig::new(cam, 1, DEFAULT_SWAY_DEG, 1280, 720).unwrap();
        let mut renderer = Renderer::new(rig.model);
        let look = Look::default();
        // Per way (mask alone, snapped), vehicle and 10 m of ground
        // distance: signed (du, dv) px and (ex, ey) m.
        let mut bins: BTreeMap<(&str, u32, u32), Vec<[f64; 4]>> = BTreeMap::new();
        // As the pipeline snaps by default.
        let snap = EdgeSnap::default();
        // Whether the tire faces this camera sees are in the sun.
        let sunlit = look.sun_side() == Some(rig.mount.side);
        let along_bar = if sunlit { 0.10 } else { 0.03 };
        for k in 0..scenario.frame_count() {
            let img = render_frame(&mut renderer, &rig, &motions, &look, 1, k).clone();
            let t = rig.frame_time(k);
            let pose = rig.pose_at(t);
            let masks = tire_masks(&img);
            let rgb = Rgb::new(img.width, img.height, &img.rgb).unwrap();
            for p in pixel_truth(&rig, k, t, &motions, &img) {
                // The node keeps the tires facing the camera only.
                if !p.visible || p.truth.side != rig.mount.side {
                    continue;
                }
                let (u, v) = (p.u.unwrap(), p.v.unwrap());
                let Some((_, mask)) = masks
                    .iter()
                    .map(|(id, m)| (id, m, distance(m, u, v)))
                    .filter(|x| x.2 < 3.0)
                    .min_by(|a, b| a.2.total_cmp(&b.2))
                    .map(|x| (x.0, x.1))
                else {
                    continue;
                };
                let c = v3(p.truth.x, p.truth.y, 0.0);
                let px = |q| rig.pixel(&pose, q).0.unwrap();
                let (a, b) = (px(c + v3(-0.5, 0.0, 0.0)), px(c + v3(0.5, 0.0, 0.0)));
                let road = ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
                // The pixel error's deck error, through the local Jacobian.
                let j = {
                    let h = 0.01;
                    let (ax, bx) = (px(c + v3(h, 0.0, 0.0)), px(c + v3(0.0, h, 0.0)));
                    [
                        [(ax.0 - u) / h, (bx.0 - u) / h],
                        [(ax.1 - v) / h, (bx.1 - v) / h],
                    ]
                };
                let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
                let to_deck = |du: f64, dv: f64| {
                    (
                        (j[1][1] * du - j[0][1] * dv) / det,
                        (-j[1][0] * du + j[0][0] * dv) / det,
                    )
                };
                for (way, image) in [("mask", None), ("snapped", Some((&rgb, &snap)))] {
                    let Some(cp) = contact_point_on(mask, road, image) else {
                        continue;
                    };
                    let (gu, gv) = cp.opencv();
                    let (du, dv) = (f64::from(gu) - u, f64::from(gv) - v);
                    let (ex, ey) = to_deck(du, dv);
                    let ground = (p.truth.x - rig.nominal.position[0])
                        .hypot(p.truth.y - rig.nominal.position[1]);
                    bins.entry((way, p.truth.vehicle, (ground / 10.0) as u32))
                        .or_default()
                        .push([du, dv, ex, ey]);
                }
            }
        }
        // Every visible near-side tire of the truck's pass, nearly: not a
        // test that passes by scoring nothing.
        let scored: usize = bins
            .iter()
            .filter(|((way, _, _), _)| *way == "mask")
            .map(|(_, e)| e.len())
            .sum();
        if scored < 200 {
            failures.push(format!("cam{cam:02}: only {scored} points scored"));
        }
        for ((way, vehicle, bin), e) in &bins {
            let n = e.len() as f64;
            let mean = |i: usize| e.iter().map(|s| s[i]).sum::<f64>() / n;
            let mut px: Vec<f64> = e.iter().map(|s| s[0].hypot(s[1])).collect();
            px.sort_by(f64::total_cmp);
            let p95 = px[(px.len() * 95 / 100).min(px.len() - 1)];
            eprintln!(
                "cam{cam:02} v{vehicle} {way:>14} {:>2}–{:<2} m: {} points; pixel p50 {:.2} p95 {:.2}, mean ({:+.2}, {:+.2}) px; world mean ({:+.3}, {:+.3}) m",
                bin * 10,
                bin * 10 + 10,
                e.len(),
                px[px.len() / 2],
                p95,
                mean(0),
                mean(1),
                mean(2),
                mean(3)
            );
            let (bar, bias) = match (*way, *bin) {
                ("mask", 0) => (3.0, 1.0),
                ("mask", _) => (1.5, 0.3),
                (_, 0) => (3.5, 1.2),
                _ => (2.5, 0.8),
            };
            if e.len() >= 20 && (p95 > bar || mean(0).abs() > bias || mean(1).abs() > bias) {
                failures.push(format!(
                    "cam{cam:02} v{vehicle} {way} {}–{} m: p95 {p95:.2} px (≤ {bar}), mean ({:+.2}, {:+.2}) px (within ±{bias})",
                    bin * 10,
                    bin * 10 + 10,
                    mean(0),
                    mean(1)
                ));
            }
            // Snapped, the bias along the deck at 10–50 m (see the test's
            // doc).
            if *way == "snapped"
                && (1..5).contains(bin)
                && e.len() >= 20
                && mean(2).abs() > along_bar
            {
                failures.push(format!(
                    "cam{cam:02} v{vehicle} {way} {}–{} m: mean error along the deck {:+.3} m (within ±{along_bar})",
                    bin * 10,
                    bin * 10 + 10,
                    mean(2)
                ));
            }
        }
    }
    failures
}
