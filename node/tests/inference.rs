#![allow(clippy::unwrap_used)]

//! The node's YOLOv8 inference against Python onnxruntime: the same
//! rendered frames through the same models must give the same detections
//! (boxes within 0.5 px, scores within 1e-4). The reference is
//! `fixtures/inference.json`, made by `fixtures/make_inference_fixtures.py`
//! with the training recipe's own pre- and post-processing. Needs the ONNX
//! Runtime library (`deploy/install-deps.sh` fetches it; the path is
//! `$DECKWATCH_ORT_LIB`, by default `.deps/onnxruntime/` of the repository).

mod common;

use common::{ort_library, repo, runtime, tire_model, vehicle_model};
use serde_json::Value;
use sha2::{Digest, Sha256};

use deckwatch_node::detect::onnx::{Runtime, YoloModel};
use deckwatch_node::detect::yolo::{DecodeParams, Detection, Task};
use deckwatch_node::detect::DetectError;
use deckwatch_node::image::{BoxXyxy, Region, Rgb};
use deckwatch_sim::record::render_frame;
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn fbox(v: &Value) -> BoxXyxy {
    let b: Vec<f32> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect();
    BoxXyxy {
        x1: b[0],
        y1: b[1],
        x2: b[2],
        y2: b[3],
    }
}

fn box_gap(a: &BoxXyxy, b: &BoxXyxy) -> f32 {
    [a.x1 - b.x1, a.y1 - b.y1, a.x2 - b.x2, a.y2 - b.y2]
        .iter()
        .fold(0f32, |m, d| m.max(d.abs()))
}

#[test]
fn rust_inference_equals_python_onnxruntime() {
    let fixture: Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("node/tests/fixtures/inference.json")).unwrap(),
    )
    .unwrap();
    for (name, digest) in fixture["models"].as_object().unwrap() {
        let bytes = std::fs::read(repo().join("models").join(name)).unwrap();
        assert_eq!(
            sha256_hex(&bytes),
            digest.as_str().unwrap(),
            "models/{name} is not the model the fixture was made with: rerun node/tests/fixtures/make_inference_fixtures.py"
        );
    }
    let mut vehicles = vehicle_model();
    let mut tires = tire_model();
    let margin = fixture["crop_margin"].as_f64().unwrap() as f32;
    let params = DecodeParams::default();
    let scen = Scenario::preset("t07").unwrap();
    let motions = scen.motions();
    let look = Look::default();
    let (mut n_vehicles, mut n_tires, mut worst_box, mut worst_score) = (0, 0, 0f32, 0f32);
    for f in fixture["frames"].as_array().unwrap() {
        let cam = f["camera"].as_u64().unwrap() as u32;
        let k = f["frame"].as_u64().unwrap();
        let rig = Rig::new(cam, 1, DEFAULT_SWAY_DEG, 1280, 720).unwrap();
        let mut renderer = Renderer::new(rig.model);
        let image = render_frame(&mut renderer, &rig, &motions, &look, 1, k);
        assert_eq!(
            sha256_hex(&image.rgb),
            f["rgb_sha256"].as_str().unwrap(),
            "cam{cam:02} frame {k}: the simulator draws another picture than the fixture's: rerun make_inference_fixtures.py"
        );
        let img = Rgb::new(1280, 720, &image.rgb).unwrap();
        let got = vehicles.detect(&img, Region::whole(&img), &params).unwrap();
        let want = f["vehicles"].as_array().unwrap();
        assert_eq!(got.len(), want.len(), "cam{cam:02} frame {k}: vehicles");
        // A detection against Python's: box within 0.5 px, score within 1e-4.
        let mut same = |what: &str, got: &Detection, want: &Value| {
            let wb = fbox(&want["box"]);
            let ds = (got.score - want["score"].as_f64().unwrap() as f32).abs();
            worst_box = worst_box.max(box_gap(&got.bbox, &wb));
            worst_score = worst_score.max(ds);
            assert!(
                box_gap(&got.bbox, &wb) <= 0.5 && ds <= 1e-4,
                "cam{cam:02} frame {k}: {what} {:?} score {} vs Python {wb:?} score {}",
                got.bbox,
                got.score,
                want["score"]
            );
        };
        for (g, w) in got.iter().zip(want) {
            same("vehicle", g, w);
            assert_eq!(g.class as u64, w["class"].as_u64().unwrap());
            n_vehicles += 1;
            // The crop: the same rule as Python's, from the same box.
            let r: Vec<usize> = w["region"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as usize)
                .collect();
            let region = Region {
                x: r[0],
                y: r[1],
                width: r[2],
                height: r[3],
            };
            let mine = Region::around(&g.bbox, margin, 1280, 720).unwrap();
            assert!(
                mine.x.abs_diff(region.x) <= 1
                    && mine.y.abs_diff(region.y) <= 1
                    && (mine.x + mine.width).abs_diff(region.x + region.width) <= 1
                    && (mine.y + mine.height).abs_diff(region.y + region.height) <= 1,
                "crop {mine:?} vs Python {region:?}"
            );
            let got_t = tires.segment(&img, region, &params).unwrap();
            let want_t = w["tires"].as_array().unwrap();
            assert_eq!(got_t.len(), want_t.len(), "cam{cam:02} frame {k}: tires");
            for ((gt, mask), wt) in got_t.iter().zip(want_t) {
                same("tire", gt, wt);
                let m = mask.as_ref().expect("a tire mask");
                assert!(
                    m.prob.iter().any(|&p| p > 0.5),
                    "cam{cam:02} frame {k}: empty tire mask"
                );
                n_tires += 1;
            }
        }
    }
    eprintln!(
        "{n_vehicles} vehicles and {n_tires} tires as Python onnxruntime has them: worst box gap {worst_box:.2e} px, worst score gap {worst_score:.2e}"
    );
    assert!(
        n_vehicles >= 6 && n_tires >= 6,
        "the fixture has too little in it"
    );
}

#[test]
fn a_bad_library_or_model_is_an_error_that_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("libonnxruntime.so");
    let e = Runtime::load(&missing).unwrap_err();
    assert!(matches!(e, DetectError::Runtime { .. }));
    assert!(e.to_string().contains("libonnxruntime.so"), "{e}");
    let text = dir.path().join("not-a-library.so");
    std::fs::write(&text, "hello").unwrap();
    let e = Runtime::load(&text).unwrap_err();
    assert!(e.to_string().contains("not-a-library.so"), "{e}");

    let rt = runtime();
    let e = YoloModel::load(rt, &dir.path().join("none.onnx"), Task::Detect, 1).unwrap_err();
    assert!(
        e.to_string().contains("none.onnx") && e.to_string().contains("no such file"),
        "{e}"
    );
    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, [0u8, 1, 2, 3, 4, 5, 6, 7]).unwrap();
    let e = YoloModel::load(rt, &garbage, Task::Detect, 1).unwrap_err();
    assert!(e.to_string().contains("garbage.onnx"), "{e}");
    // The detector where a segmenter is wanted, and the other way round.
    let e = YoloModel::load(
        rt,
        &repo().join("models/vehicle-det.onnx"),
        Task::Segment,
        1,
    )
    .unwrap_err();
    assert!(
        e.to_string()
            .contains("a detect model where a segment model is expected"),
        "{e}"
    );
    let e = YoloModel::load(rt, &repo().join("models/tire-seg.onnx"), Task::Detect, 1).unwrap_err();
    assert!(
        e.to_string()
            .contains("a segment model where a detect model is expected"),
        "{e}"
    );
    // A library other than the one loaded is refused while it is loaded.
    let other = dir.path().join("other.so");
    std::fs::copy(ort_library(), &other).unwrap();
    assert!(Runtime::load(&other)
        .unwrap_err()
        .to_string()
        .contains("already loaded"));
}
