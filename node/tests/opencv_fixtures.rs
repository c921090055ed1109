#![allow(clippy::unwrap_used, clippy::needless_range_loop)]

//! Phase 1 against OpenCV: the fixtures in `tests/fixtures/` were produced
//! once by `make_fixtures.py` with OpenCV (see its docstring); these tests
//! need only the committed files.

use std::fs;
use std::path::{Path, PathBuf};

use serde_json::Value;

use deckwatch_node::deck::homography::{fit, from_four, FitOptions};
use deckwatch_node::deck::lk::{track, LkParams, PointTemplate};
use deckwatch_node::deck::pyramid::Pyramid;
use deckwatch_node::deck::undistort::undistort_pixel;
use deckwatch_node::image::Gray;
use deckwatch_proto::{Distortion, Intrinsics};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
        .join(name)
}

fn json(name: &str) -> Value {
    serde_json::from_str(&fs::read_to_string(fixture(name)).unwrap()).unwrap()
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

fn matrix(v: &Value) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| v[i][j].as_f64().unwrap()))
}

#[test]
fn homographies_match_opencv_to_1e9_relative() {
    let cases = json("homography.json");
    let mut n = 0;
    for case in cases["cases"].as_array().unwrap() {
        let (src, dst) = (points(&case["src"]), points(&case["dst"]));
        let expected = matrix(&case["h"]);
        let h = match case["kind"].as_str().unwrap() {
            "four" => from_four(
                &[src[0], src[1], src[2], src[3]],
                &[dst[0], dst[1], dst[2], dst[3]],
            )
            .unwrap(),
            _ => {
                let opts = FitOptions {
                    reject_sigmas: 0.0,
                    ..FitOptions::default()
                };
                fit(&src, &dst, &opts).unwrap().h
            }
        };
        // Relative to the largest entry of its row, so that entries that are
        // near zero compare at the row's scale.
        for i in 0..3 {
            let scale = expected[i].iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for j in 0..3 {
                let (a, b) = (h.0[(i, j)], expected[i][j]);
                assert!(
                    (a - b).abs() <= 1e-9 * scale,
                    "{} case: h[{i}][{j}] = {a:e}, OpenCV {b:e}",
                    case["kind"]
                );
            }
        }
        n += 1;
    }
    assert!(n >= 9);
}

#[test]
fn undistorted_points_match_opencv_to_a_micro_pixel() {
    let cases = json("undistort.json");
    for case in cases["cases"].as_array().unwrap() {
        let k = &case["k"];
        let k = Intrinsics {
            fx: k[0].as_f64().unwrap(),
            fy: k[1].as_f64().unwrap(),
            cx: k[2].as_f64().unwrap(),
            cy: k[3].as_f64().unwrap(),
        };
        let d = &case["d"];
        let d = Distortion {
            k1: d[0].as_f64().unwrap(),
            k2: d[1].as_f64().unwrap(),
            p1: d[2].as_f64().unwrap(),
            p2: d[3].as_f64().unwrap(),
            k3: d[4].as_f64().unwrap(),
        };
        let px = points(&case["pixels"]);
        for (key, iters) in [("default_5", 5), ("converged", 200)] {
            let expected = points(&case[key]);
            for (p, e) in px.iter().zip(&expected) {
                let (u, v) = undistort_pixel(&k, &d, p[0], p[1], iters);
                let err = ((u - e[0]).powi(2) + (v - e[1]).powi(2)).sqrt();
                assert!(
                    err <= 1e-6,
                    "{key}: ({}, {}) → ({u}, {v}), OpenCV ({}, {}): {err:e} px",
                    p[0],
                    p[1],
                    e[0],
                    e[1]
                );
            }
        }
    }
}

fn load_gray(name: &str) -> (usize, usize, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(
        fs::File::open(fixture(name)).unwrap(),
    ));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Grayscale);
    buf.truncate(info.buffer_size());
    (info.width as usize, info.height as usize, buf)
}

#[test]
fn optical_flow_matches_opencv_within_005_px() {
    let (w, h, a) = load_gray("lk_frame_a.png");
    let (_, _, b) = load_gray("lk_frame_b.png");
    let (ia, ib) = (Gray::new(w, h, &a).unwrap(), Gray::new(w, h, &b).unwrap());
    let (mut pa, mut pb) = (Pyramid::new(3, 16), Pyramid::new(3, 16));
    let cases = json("lk.json");
    for case in cases["cases"].as_array().unwrap() {
        let params = LkParams {
            win: case["win"].as_u64().unwrap() as usize,
            max_level: case["max_level"].as_u64().unwrap() as usize,
            ..LkParams::default()
        };
        let pts = points(&case["points"]);
        let next = points(&case["next"]);
        let status: Vec<u64> = case["status"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_u64().unwrap())
            .collect();
        let (mut compared, mut worst) = (0, 0.0f64);
        for ((p, e), &st) in pts.iter().zip(&next).zip(&status) {
            let t = PointTemplate::new(
                &mut pa.frame(ia.into()),
                (p[0] as f32, p[1] as f32),
                &params,
            );
            let r = track(&t, &mut pb.frame(ib.into()), None);
            assert_eq!(
                r.status.is_ok(),
                st == 1,
                "win {} point {p:?}: status differs from OpenCV's",
                params.win
            );
            if st == 1 {
                let err = ((f64::from(r.point.0) - e[0]).powi(2)
                    + (f64::from(r.point.1) - e[1]).powi(2))
                .sqrt();
                worst = worst.max(err);
                compared += 1;
            }
        }
        eprintln!(
            "win {} levels {}: {compared} points, worst difference {worst:.4} px",
            params.win, params.max_level
        );
        assert!(
            compared >= 20,
            "too few tracked points to compare ({compared})"
        );
        assert!(worst <= 0.05, "win {}: {worst} px from OpenCV", params.win);
    }
}
