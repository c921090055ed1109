#![allow(clippy::unwrap_used)]

//! Round trips of every format, and the errors bad files must give.

use std::fs;
use std::path::Path;

use deckwatch_proto::camera::general_position_quad;
use deckwatch_proto::stream::{self, RecordedStream};
use deckwatch_proto::truth::{self, twelve_from_long};
use deckwatch_proto::*;

fn camera() -> CameraConfig {
    let landmarks = [
        ([10.0, 4.2], [100.0, 500.0]),
        ([15.0, 4.2], [400.0, 450.0]),
        ([10.0, -4.2], [900.0, 650.0]),
        ([15.0, -4.2], [1000.0, 420.0]),
        ([20.0, 4.2], [600.0, 400.0]),
    ]
    .iter()
    .enumerate()
    .map(|(i, (w, p))| Landmark {
        id: format!("L{i}"),
        world: [w[0], w[1], 0.0],
        pixel: *p,
    })
    .collect();
    CameraConfig::new(
        "ey-sim",
        "cam04",
        1280,
        720,
        30.0,
        Intrinsics {
            fx: 772.0,
            fy: 772.0,
            cx: 639.5,
            cy: 359.5,
        },
        Distortion {
            k1: -0.1,
            k2: 0.01,
            ..Distortion::default()
        },
        Some(Pose {
            position: [10.0, 6.0, 5.0],
            yaw_deg: -30.0,
            pitch_deg: 30.0,
            roll_deg: 0.0,
        }),
        landmarks,
    )
}

fn err_of(text: &str) -> ProtoError {
    CameraConfig::from_toml(text, Path::new("cam.toml")).expect_err("should be rejected")
}

#[test]
fn camera_config_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cam.toml");
    let c = camera();
    c.save(&p).unwrap();
    assert_eq!(CameraConfig::load(&p).unwrap(), c);
}

#[test]
fn camera_config_errors_name_the_field() {
    let good = camera().to_toml();
    // Missing field.
    let e = err_of(&good.replace("fps = 30.0\n", ""));
    assert!(e.to_string().contains("fps"), "{e}");
    assert!(e.to_string().contains("cam.toml"), "{e}");
    // Unknown key.
    let e = err_of(&good.replace("fps = 30.0\n", "fps = 30.0\nfocus = 1\n"));
    assert!(e.to_string().contains("focus"), "{e}");
    // NaN.
    let e = err_of(&good.replace("fx = 772.0", "fx = nan"));
    assert_eq!(e.field(), Some("intrinsics.fx"), "{e}");
    // Pixel outside the image.
    let e = err_of(&good.replace("pixel = [900.0, 650.0]", "pixel = [900.0, 720.0]"));
    assert_eq!(e.field(), Some("landmark[2].pixel"), "{e}");
    // Wrong major version.
    let e = err_of(&good.replace("version = \"1.0\"", "version = \"2.0\""));
    assert!(matches!(e, ProtoError::Version { .. }), "{e}");
    // Bad id for a key expression.
    let e = err_of(&good.replace("camera = \"cam04\"", "camera = \"cam/04\""));
    assert_eq!(e.field(), Some("camera"), "{e}");
}

#[test]
fn a_rows_time_is_frame_start_plus_row_times_line_period_to_the_nanosecond() {
    // 20 ms over 720 rows: 27 777.78 ns a row.
    let s = Sensor::rolling(20.0);
    assert_eq!(s.row_offset_ns(0.0, 720), 0);
    assert_eq!(s.row_offset_ns(1.0, 720), 27_778);
    assert_eq!(s.row_offset_ns(359.5, 720), 9_986_111);
    assert_eq!(s.row_offset_ns(719.0, 720), 19_972_222);
    // Outside the image: the nearest row.
    assert_eq!(s.row_offset_ns(-3.0, 720), 0);
    assert_eq!(s.row_offset_ns(900.0, 720), 19_972_222);
    // Read from the bottom up: the last row first.
    let up = Sensor {
        first_row: FirstRow::Bottom,
        ..s
    };
    assert_eq!(up.row_offset_ns(719.0, 720), 0);
    assert_eq!(up.row_offset_ns(0.0, 720), 19_972_222);
    // A line period in µs (IMX219's 18.904 µs).
    let lp = Sensor {
        readout_ms: None,
        line_period_us: Some(18.904),
        ..s
    };
    assert_eq!(lp.row_offset_ns(719.0, 720), 13_591_976);
    assert_eq!(lp.readout_ns(720), 13_610_880.0);
    // A global shutter: every row at the frame's time.
    assert_eq!(Sensor::GLOBAL.row_offset_ns(719.0, 720), 0);
    // Added to a frame's GPS time, exactly.
    let frame_ns: i64 = 1_780_315_200_123_456_789;
    assert_eq!(
        frame_ns + s.row_offset_ns(719.0, 720),
        1_780_315_200_143_429_011
    );
}

#[test]
fn the_sensor_section_round_trips_and_is_written_only_when_rolling() {
    let global = camera();
    assert!(!global.to_toml().contains("[sensor]"));
    assert!(
        global.to_toml().contains("version = \"1.0\""),
        "readable before 1.1"
    );
    let rolling = camera().with_sensor(Sensor::rolling(20.0));
    let text = rolling.to_toml();
    assert!(
        text.contains("[sensor]\nshutter = \"rolling\"\nreadout_ms = 20.0\nfirst_row = \"top\""),
        "{text}"
    );
    assert!(text.contains("version = \"1.1\""), "{text}");
    assert_eq!(
        CameraConfig::from_toml(&text, Path::new("c.toml")).unwrap(),
        rolling
    );
    // Back to global: 1.0 again.
    let back = rolling.with_sensor(Sensor::GLOBAL);
    assert_eq!(back.to_toml(), global.to_toml());
}

#[test]
fn bad_sensor_timing_is_refused_by_field() {
    let good = camera().to_toml();
    let with = |section: &str| {
        good.replace(
            "[intrinsics]",
            &format!("[sensor]\n{section}\n\n[intrinsics]"),
        )
    };
    let cases = [
        ("shutter = \"rolling\"", "sensor.readout_ms", "needs"),
        (
            "shutter = \"rolling\"\nreadout_ms = 20.0\nline_period_us = 27.0",
            "sensor.readout_ms",
            "not both",
        ),
        (
            "shutter = \"rolling\"\nreadout_ms = -1.0",
            "sensor.readout_ms",
            "positive",
        ),
        (
            "shutter = \"rolling\"\nreadout_ms = nan",
            "sensor.readout_ms",
            "positive",
        ),
        (
            "shutter = \"rolling\"\nline_period_us = 2000.0",
            "sensor.line_period_us",
            "1000 ms",
        ),
        ("readout_ms = 20.0", "sensor.shutter", "global"),
    ];
    for (section, field, says) in cases {
        let e = err_of(&with(section));
        assert_eq!(e.field(), Some(field), "{section}: {e}");
        assert!(e.to_string().contains(says), "{section}: {e}");
    }
    // Unknown shutter names and keys are parse errors that name them.
    let e = err_of(&with("shutter = \"focal-plane\""));
    assert!(e.to_string().contains("focal-plane"), "{e}");
    let e = err_of(&with(
        "shutter = \"rolling\"\nreadout_ms = 20.0\nrow_order = 1",
    ));
    assert!(e.to_string().contains("row_order"), "{e}");
}

#[test]
fn three_landmarks_are_rejected() {
    let mut c = camera();
    c.landmarks.truncate(3);
    let e = c.validate(Path::new("c.toml")).unwrap_err();
    assert_eq!(e.field(), Some("landmark"), "{e}");
    assert!(e.to_string().contains("at least 4"), "{e}");
}

#[test]
fn collinear_landmarks_are_rejected() {
    let mut c = camera();
    for (i, l) in c.landmarks.iter_mut().enumerate() {
        l.world = [10.0 + 5.0 * i as f64, 4.2, 0.0];
    }
    let e = c.validate(Path::new("c.toml")).unwrap_err();
    assert_eq!(e.field(), Some("landmark[*].world"), "{e}");
    // Collinear in the image only.
    let mut c = camera();
    for (i, l) in c.landmarks.iter_mut().enumerate() {
        l.pixel = [100.0 + 50.0 * i as f64, 100.0 + 20.0 * i as f64];
    }
    let e = c.validate(Path::new("c.toml")).unwrap_err();
    assert_eq!(e.field(), Some("landmark[*].pixel"), "{e}");
}

#[test]
fn rows_of_landmarks_are_fine_and_crossing_rows_are_found() {
    // Two rows along the curbs: many collinear triples, but valid.
    let pts: Vec<[f64; 2]> = (0..10)
        .flat_map(|i| [[i as f64 * 5.0, 4.2], [i as f64 * 5.0, -4.2]])
        .collect();
    assert!(general_position_quad(&pts).is_some());
    // Two crossing lines meeting at one end of the farthest pair.
    let mut pts: Vec<[f64; 2]> = (0..6).map(|i| [i as f64, 0.0]).collect();
    pts.extend((1..4).map(|i| [0.0, i as f64 * 0.5]));
    assert!(general_position_quad(&pts).is_some());
    // A line plus one point has no general-position quadruple.
    let mut pts: Vec<[f64; 2]> = (0..6).map(|i| [i as f64, 0.0]).collect();
    pts.push([2.0, 3.0]);
    assert!(general_position_quad(&pts).is_none());
}

#[test]
fn landmarks_off_the_plane_are_rejected() {
    let mut c = camera();
    c.landmarks[3].world[2] = 0.5;
    let e = c.validate(Path::new("c.toml")).unwrap_err();
    assert_eq!(e.field(), Some("landmark[3].world[2]"), "{e}");
}

fn index(n: u64) -> Vec<IndexRecord> {
    (0..n)
        .map(|i| IndexRecord {
            frame: i,
            capture_ns: 5_000_000_000 + i as i64 * 33_333_333,
            gps_ns: 1_780_000_000_000_000_000 + i as i64 * 33_333_333,
            sync: SyncState::Locked,
            gps_sigma_ns: 1_000,
        })
        .collect()
}

#[test]
fn stream_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let idx = index(10);
    let mut m = StreamManifest::new(1280, 720, 30.0, 10, ClockSource::Sim);
    m.recorder = "test".into();
    stream::write_stream_metadata(dir.path(), &m, &camera(), &idx).unwrap();
    fs::write(dir.path().join(&m.video), b"\0\0\0\x01").unwrap();
    let s = RecordedStream::open(dir.path()).unwrap();
    assert_eq!(s.manifest, m);
    assert_eq!(s.camera, camera());
    assert_eq!(s.index, idx);
    // The pts file is what rpicam-vid writes, and rebuilds the capture times.
    let pts = stream::read_pts(&s.pts_path()).unwrap();
    assert_eq!(pts.len(), 10);
    assert!((pts[1] - 33.333).abs() < 1e-9);
    let rebuilt = stream::index_from_pts(&pts, 0, SyncState::Unsynced, 0);
    for (a, b) in rebuilt.iter().zip(&idx) {
        assert!(
            (a.capture_ns - (b.capture_ns - idx[0].capture_ns)).abs() <= 500,
            "{a:?} {b:?}"
        );
    }
}

#[test]
fn truncated_index_keeps_what_was_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("index.csv");
    stream::write_index(&p, &index(10)).unwrap();
    let text = fs::read_to_string(&p).unwrap();
    let cut = &text[..text.len() - 12];
    fs::write(&p, cut).unwrap();
    let (rows, err) = stream::read_index_partial(&p);
    assert_eq!(rows.len(), 9);
    let e = err.expect("truncation is an error");
    let msg = e.to_string();
    assert!(matches!(e, ProtoError::Line { line: 11, .. }), "{msg}");
    assert!(msg.contains("truncated"), "{msg}");
    assert!(stream::read_index(&p).is_err());
}

#[test]
fn index_gaps_and_clock_steps_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("index.csv");
    let mut idx = index(5);
    idx[3].frame = 7;
    stream::write_index(&p, &idx).unwrap();
    let e = stream::read_index(&p).unwrap_err();
    assert!(matches!(e, ProtoError::Line { line: 5, .. }), "{e}");
    let mut idx = index(5);
    idx[2].capture_ns = idx[1].capture_ns;
    stream::write_index(&p, &idx).unwrap();
    assert!(stream::read_index(&p)
        .unwrap_err()
        .to_string()
        .contains("does not increase"));
    fs::write(
        &p,
        "frame,capture_ns,gps_ns,sync,gps_sigma_ns\n0,1,2,lokked,3\n",
    )
    .unwrap();
    assert!(stream::read_index(&p)
        .unwrap_err()
        .to_string()
        .contains("lokked"));
}

#[test]
fn manifest_frame_count_must_match_index() {
    let dir = tempfile::tempdir().unwrap();
    let m = StreamManifest::new(1280, 720, 30.0, 11, ClockSource::Sim);
    stream::write_stream_metadata(dir.path(), &m, &camera(), &index(10)).unwrap();
    let e = RecordedStream::open(dir.path()).unwrap_err();
    assert_eq!(e.field(), Some("frame_count"), "{e}");
    let mut m = m;
    m.video = "../escape.h264".into();
    assert_eq!(
        m.validate(Path::new("m")).unwrap_err().field(),
        Some("video")
    );
}

fn truth_records() -> Vec<TruthRecord> {
    let mut out = Vec::new();
    for frame in 0..4u64 {
        for axle in 0..3 {
            for side in [Side::N, Side::S] {
                out.push(TruthRecord {
                    frame,
                    time_ns: frame as i64 * 33_333_333,
                    vehicle: 1,
                    class: VehicleClass::DumpTruck,
                    axle,
                    side,
                    x: 0.1 + frame as f64 * 0.740_740_740_7 - axle as f64 * 2.0,
                    y: if side == Side::N { 1.4 } else { -1.4 },
                });
            }
        }
    }
    out
}

#[test]
fn truth_tables_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("truth.csv");
    let recs = truth_records();
    truth::write_truth(&p, &recs).unwrap();
    let back = truth::read_truth(&p).unwrap();
    assert_eq!(back.len(), recs.len());
    for (a, b) in back.iter().zip(&recs) {
        assert!((a.x - b.x).abs() < 1e-9 && (a.y - b.y).abs() < 1e-9);
        assert_eq!(
            (a.frame, a.vehicle, a.axle, a.side, a.class),
            (b.frame, b.vehicle, b.axle, b.side, b.class)
        );
    }
    let twelve = twelve_from_long(&recs, 1, 6);
    assert!(twelve[3].is_some() && twelve[4].is_none());
    let t = dir.path().join("t12.csv");
    truth::write_twelve(&t, &twelve).unwrap();
    let back = truth::read_twelve(&t).unwrap();
    assert_eq!(back.len(), 6);
    let row = back[2].unwrap();
    assert!((row[0] - recs[12].x).abs() < 1e-9);
    assert!((row[11] - -1.4).abs() < 1e-9);
    // A half-filled line is an error naming the line.
    let text = fs::read_to_string(&t).unwrap().replacen("\n,,", "\n1,,", 1);
    fs::write(&t, text).unwrap();
    assert!(matches!(
        truth::read_twelve(&t).unwrap_err(),
        ProtoError::Line { line: 6, .. }
    ));
}

#[test]
fn pixel_truth_round_trips_and_rejects_nan() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("px.csv");
    let recs = vec![
        PixelTruthRecord {
            truth: TruthRecord {
                frame: 0,
                time_ns: 1,
                vehicle: 2,
                class: VehicleClass::Car,
                axle: 1,
                side: Side::S,
                x: 3.0,
                y: -1.0,
            },
            u: Some(100.25),
            v: Some(200.5),
            depth_m: 12.5,
            visible: true,
        },
        PixelTruthRecord {
            truth: TruthRecord {
                frame: 1,
                time_ns: 2,
                vehicle: 2,
                class: VehicleClass::Car,
                axle: 0,
                side: Side::N,
                x: 3.0,
                y: 1.0,
            },
            u: None,
            v: None,
            depth_m: -3.0,
            visible: false,
        },
    ];
    truth::write_pixel_truth(&p, &recs).unwrap();
    assert_eq!(truth::read_pixel_truth(&p).unwrap(), recs);
    let text = fs::read_to_string(&p)
        .unwrap()
        .replace("3.000000000,-1.000000000", "NaN,-1.0");
    fs::write(&p, text).unwrap();
    let e = truth::read_pixel_truth(&p).unwrap_err().to_string();
    assert!(e.contains("x_m") && e.contains(":2:"), "{e}");
}

#[test]
fn pose_rotation_is_orthonormal_and_looks_where_it_says() {
    let p = Pose {
        position: [0.0, 0.0, 5.0],
        yaw_deg: -30.0,
        pitch_deg: 30.0,
        roll_deg: 2.0,
    };
    let r = p.world_from_camera();
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-12);
        }
    }
    // Forward points east-south-east and 30° down.
    let f = [r[0][2], r[1][2], r[2][2]];
    assert!((f[2] + 0.5).abs() < 1e-12);
    assert!((f[1] / f[0] - (-30f64).to_radians().tan()).abs() < 1e-12);
}
