#![allow(clippy::unwrap_used)]

//! The scene's geometry as the cameras see it: landmarks where the
//! projection says, nothing from behind a camera, full coverage of the lanes.

use deckwatch_sim::bridge::{
    camera_mount, landmark_bars, CAMERA_COUNT, DECK_HALF_WIDTH, DECK_LENGTH,
};
use deckwatch_sim::camera::CameraPose;
use deckwatch_sim::math::{v3, Vec3};
use deckwatch_sim::mesh::{decode_id, VehicleInstance};
use deckwatch_sim::render::{Image, Look, Renderer};
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};
use deckwatch_sim::vehicle::{VehiclePose, VehicleSpec};

fn rig(id: u32, sway: f64) -> Rig {
    Rig::new(id, 1, sway, 1280, 720).expect("camera exists")
}

fn render_empty(rig: &Rig, t: f64) -> Image {
    let mut r = Renderer::new(rig.model);
    r.render(
        &CameraPose::from_pose(&rig.pose_at(t)),
        &[],
        &Look::default(),
        3,
    )
    .clone()
}

fn is_white(img: &Image, p: usize) -> bool {
    let c = &img.rgb[p * 3..p * 3 + 3];
    c[0] >= 170 && c[1] >= 160 && c[2] >= 130
}

/// Pixel centres at least half a pixel inside a convex quadrilateral.
fn interior_pixels(q: &[(f64, f64); 4], w: usize, h: usize) -> Vec<usize> {
    let area: f64 = (0..4)
        .map(|i| {
            let (a, b) = (q[i], q[(i + 1) % 4]);
            a.0 * b.1 - b.0 * a.1
        })
        .sum();
    let sign = area.signum();
    let (u0, u1) = q
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (v0, v1) = q
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let mut out = Vec::new();
    for v in (v0.floor().max(0.0) as usize)..=(v1.ceil().min(h as f64 - 1.0) as usize) {
        for u in (u0.floor().max(0.0) as usize)..=(u1.ceil().min(w as f64 - 1.0) as usize) {
            let inside = (0..4).all(|i| {
                let (a, b) = (q[i], q[(i + 1) % 4]);
                let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
                let cross = (b.0 - a.0) * (v as f64 - a.1) - (b.1 - a.1) * (u as f64 - a.0);
                sign * cross / len >= 0.5
            });
            if inside {
                out.push(v * w + u);
            }
        }
    }
    out
}

#[test]
fn landmarks_are_white_where_the_camera_projects_them_on_every_camera() {
    for id in 0..CAMERA_COUNT as u32 {
        let rig = rig(id, DEFAULT_SWAY_DEG);
        let t = rig.frame_time(17);
        let img = render_empty(&rig, t);
        let pose = rig.pose_at(t);
        let mut tested = 0;
        for bar in landmark_bars() {
            let px: Vec<Option<(f64, f64)>> = bar
                .corners()
                .iter()
                .map(|&c| rig.pixel(&pose, c).0)
                .collect();
            if px
                .iter()
                .any(|p| p.is_none_or(|(u, v)| !rig.model.contains(u, v)))
            {
                continue;
            }
            let q: [(f64, f64); 4] = std::array::from_fn(|i| px[i].unwrap());
            let pixels = interior_pixels(&q, img.width, img.height);
            if pixels.len() < 4 {
                continue;
            }
            tested += 1;
            let white = pixels.iter().filter(|&&p| is_white(&img, p)).count();
            assert!(
                white as f64 >= 0.9 * pixels.len() as f64,
                "camera {id}, landmark {}: {white} of {} pixels white",
                bar.name(),
                pixels.len()
            );
        }
        assert!(
            tested >= 6,
            "camera {id}: only {tested} landmarks large enough to test"
        );
    }
}

#[test]
fn every_camera_sees_at_least_six_landmarks() {
    for id in 0..CAMERA_COUNT as u32 {
        let r = rig(id, 0.0);
        let corners = r.landmarks_in_view(&r.nominal, 3.0);
        assert!(
            corners.len() >= 24,
            "camera {id}: {} landmark corners in view",
            corners.len()
        );
        // The config built from them is valid (≥4, general position, inside).
        let cfg = r.camera_config();
        cfg.validate(std::path::Path::new("generated"))
            .expect("valid camera config");
    }
}

#[test]
fn every_point_of_both_lanes_is_seen_by_two_cameras() {
    let rigs: Vec<Rig> = (0..CAMERA_COUNT as u32).map(|i| rig(i, 0.0)).collect();
    let mut worst = usize::MAX;
    let mut x = 0.0;
    while x <= DECK_LENGTH + 1e-9 {
        let mut y = -DECK_HALF_WIDTH;
        while y <= DECK_HALF_WIDTH + 1e-9 {
            let p = v3(x, y, 0.0);
            let n = rigs
                .iter()
                .filter(|r| {
                    let (px, depth) = r.pixel(&r.nominal, p);
                    depth > 0.0 && px.is_some_and(|(u, v)| r.model.contains(u, v))
                })
                .count();
            assert!(n >= 2, "deck point ({x}, {y}) is seen by {n} cameras");
            worst = worst.min(n);
            y += 0.35;
        }
        x += 0.5;
    }
    assert!(worst >= 2);
}

fn truck_at(x: f64, y: f64) -> (VehicleSpec, VehiclePose) {
    (
        VehicleSpec::dump_truck(),
        VehiclePose {
            x,
            y,
            heading: 0.0,
            rolled: 0.0,
        },
    )
}

#[test]
fn nothing_behind_a_camera_is_drawn() {
    let rig = rig(4, 0.0);
    let cam = camera_mount(4).unwrap().position;
    let pose = CameraPose::from_pose(&rig.nominal);
    // Entirely behind the camera, and one straddling the camera's plane.
    for (x, y, expect_visible) in [(cam.x - 15.0, 2.0, false), (cam.x, 3.0, true)] {
        let (spec, vp) = truck_at(x, y);
        let inst = [VehicleInstance {
            spec: &spec,
            pose: vp,
            paint: spec.default_paint(),
        }];
        let mut r = Renderer::new(rig.model);
        let img = r.render(&pose, &inst, &Look::default(), 0).clone();
        let mut drawn = 0;
        for (p, &id) in img.id.iter().enumerate() {
            if decode_id(id).is_some() {
                drawn += 1;
                assert!(
                    img.depth[p] > 0.0,
                    "a vehicle pixel with depth {}",
                    img.depth[p]
                );
            }
        }
        if expect_visible {
            assert!(
                drawn > 1000,
                "the straddling truck should be partly in view ({drawn} px)"
            );
        } else {
            assert_eq!(drawn, 0, "a truck behind the camera was drawn");
        }
    }
}

#[test]
fn depth_buffer_agrees_with_projection() {
    // The depth the renderer stores for a deck pixel is the depth of the deck
    // point that the projection puts there.
    let rig = rig(6, 0.0);
    let img = render_empty(&rig, 0.0);
    let pose = CameraPose::from_pose(&rig.nominal);
    for p in [v3(40.0, 0.0, 0.0), v3(35.0, -3.0, 0.0), v3(60.0, 3.5, 0.0)] {
        let c: Vec3 = pose.to_cam(p);
        let (u, v) = rig.model.project_cam(c).unwrap();
        let i = v.round() as usize * img.width + u.round() as usize;
        let rel = (f64::from(img.depth[i]) - c.z).abs() / c.z;
        assert!(rel < 0.02, "depth {} vs {}", img.depth[i], c.z);
    }
}

#[test]
fn default_sway_moves_landmarks_several_pixels_and_zero_sway_none() {
    for (sway, lo, hi) in [(DEFAULT_SWAY_DEG, 3.0, 15.0), (0.0, 0.0, 1e-9)] {
        let r = rig(4, sway);
        let first = r.landmarks_in_view(&r.pose_at(r.frame_time(0)), 3.0);
        let mut max_move: f64 = 0.0;
        for k in (0..176).step_by(5) {
            let pose = r.pose_at(r.frame_time(k));
            for l in &first {
                let (px, _) = r.pixel(&pose, v3(l.world[0], l.world[1], l.world[2]));
                let (u, v) = px.unwrap();
                max_move =
                    max_move.max(((u - l.pixel[0]).powi(2) + (v - l.pixel[1]).powi(2)).sqrt());
            }
        }
        assert!(
            max_move >= lo && max_move <= hi,
            "sway {sway}°: landmarks moved up to {max_move:.2} px"
        );
    }
}
