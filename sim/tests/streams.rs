#![allow(clippy::unwrap_used)]

//! Rendered streams: byte-identical on re-render, readable as recorded
//! streams, decodable H.264, and their pixel truth agrees with the pixels.

mod common;
use common::tree;

use std::fs;
use std::path::Path;

use openh264::decoder::Decoder;
use openh264::formats::YUVSource;
use openh264::nal_units;

use deckwatch_proto::stream::{read_pts, RecordedStream};
use deckwatch_proto::truth::{read_pixel_truth, read_truth, read_twelve};
use deckwatch_sim::record::{render_frame, render_job};
use deckwatch_sim::render::{Look, Renderer};
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{Rig, DEFAULT_SWAY_DEG};
use deckwatch_testkit::default_job;

fn decode_all(path: &Path) -> Vec<Vec<u8>> {
    let bytes = fs::read(path).unwrap();
    let mut dec = Decoder::new().unwrap();
    let mut frames = Vec::new();
    for nal in nal_units(&bytes) {
        if let Some(yuv) = dec.decode(nal).unwrap() {
            let (w, h) = yuv.dimensions();
            let mut rgb = vec![0; w * h * 3];
            yuv.write_rgb8(&mut rgb);
            frames.push(rgb);
        }
    }
    frames
}

#[test]
fn t07_camera_4_renders_byte_identically_twice() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    render_job(&default_job("t07", vec![4], a.path(), 1), &|| {}).unwrap();
    render_job(&default_job("t07", vec![4], b.path(), 2), &|| {}).unwrap();
    let (fa, fb) = (tree(a.path(), &[]), tree(b.path(), &[]));
    assert!(fa.iter().any(|(n, _)| n.ends_with("video.h264")));
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two renders");
    }
}

#[test]
fn rendered_stream_is_a_valid_recorded_stream_with_consistent_truth() {
    let dir = tempfile::tempdir().unwrap();
    render_job(&default_job("t07", vec![4, 6], dir.path(), 2), &|| {}).unwrap();
    let n = Scenario::preset("t07").unwrap().frame_count();
    for cam in ["cam04", "cam06"] {
        let s = RecordedStream::open(&dir.path().join(cam)).unwrap();
        assert_eq!(s.index.len() as u64, n);
        assert_eq!(s.manifest.frame_count, n);
        assert!(s.camera.landmarks.len() >= 24);
        let pts = read_pts(&s.pts_path()).unwrap();
        assert_eq!(pts.len() as u64, n);
        // GPS times advance by one frame period, ±1 ns of rounding.
        for w in s.index.windows(2) {
            assert!((w[1].gps_ns - w[0].gps_ns - 33_333_333).abs() <= 1);
        }
        // H.264 decodes to every frame, close to what was rendered.
        let frames = decode_all(&s.video_path());
        assert_eq!(frames.len() as u64, n, "{cam}: decoded frames");
        let rig = Rig::new(cam[3..].parse().unwrap(), 1, DEFAULT_SWAY_DEG, 1280, 720).unwrap();
        let mut r = Renderer::new(rig.model);
        let motions = Scenario::preset("t07").unwrap().motions();
        for k in [0u64, 60, 120] {
            let img = render_frame(&mut r, &rig, &motions, &Look::default(), 1, k);
            let mse: f64 = img
                .rgb
                .iter()
                .zip(&frames[k as usize])
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
                .sum::<f64>()
                / img.rgb.len() as f64;
            let psnr = 10.0 * (255.0f64 * 255.0 / mse.max(1e-9)).log10();
            assert!(psnr > 36.0, "{cam} frame {k}: PSNR {psnr:.1} dB");
        }
        // Pixel truth: visible points are inside the image, in front, and the
        // truck is in view of these cameras for a good part of the run.
        let px = read_pixel_truth(&dir.path().join(cam).join("truth_pixels.csv")).unwrap();
        // Cameras expose up to one frame period after the scenario clock, so
        // their last frame may come after the truck has left.
        assert!(
            px.len() as u64 <= n * 6 && px.len() as u64 >= (n - 1) * 6,
            "{} rows",
            px.len()
        );
        let visible: Vec<_> = px.iter().filter(|p| p.visible).collect();
        assert!(
            visible.len() > 100,
            "{cam}: {} visible tire points",
            visible.len()
        );
        for p in &visible {
            let (u, v) = (p.u.unwrap(), p.v.unwrap());
            assert!(p.depth_m > 0.0 && (-0.5..=1279.5).contains(&u) && (-0.5..=719.5).contains(&v));
        }
        // The N camera sees N tires far more than S tires (and vice versa).
        let near = if cam == "cam04" {
            deckwatch_proto::Side::N
        } else {
            deckwatch_proto::Side::S
        };
        let n_near = visible.iter().filter(|p| p.truth.side == near).count();
        assert!(
            n_near * 2 > visible.len(),
            "{cam}: {n_near} of {} visible on its own side",
            visible.len()
        );
    }
    let truth = read_truth(&dir.path().join("truth.csv")).unwrap();
    assert_eq!(truth.len() as u64, n * 6);
    let twelve = read_twelve(&dir.path().join("truth12_v1.csv")).unwrap();
    assert_eq!(twelve.len() as u64, n);
    assert!(twelve.iter().all(Option::is_some));
}
