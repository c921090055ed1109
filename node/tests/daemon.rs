//! The `deckwatch-node` daemon as a real process: replay into Zenoh,
//! shutdown on SIGTERM, `check-config` on broken configs; and `record`.

#![allow(clippy::unwrap_used)]

mod common;

use common::{replay, t07_cam4};

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use deckwatch_node::capture::replay::Replay;
use deckwatch_node::capture::Capture;
use deckwatch_node::clock::Clock;
use deckwatch_node::config::NodeConfig;
use deckwatch_node::daemon::load_models;
use deckwatch_node::pipeline::Pipeline;
use deckwatch_node::record::record_frames;
use deckwatch_proto::message::{status_key, tires_key, StageTimings, StatusMessage, TiresMessage};
use deckwatch_proto::stream::{ClockSource, RecordedStream};
use deckwatch_testkit::{free_port, ort_library, run_exit, run_ok, workspace_root};
use zenoh::Wait;

const NODE: &str = env!("CARGO_BIN_EXE_deckwatch-node");

/// Subscribes to `key` and collects decoded messages in arrival order.
fn collect(
    session: &zenoh::Session,
    key: &str,
) -> (zenoh::pubsub::Subscriber<()>, mpsc::Receiver<Vec<u8>>) {
    let (tx, rx) = mpsc::channel();
    let sub = session
        .declare_subscriber(key.to_string())
        .callback(move |s| {
            let _ = tx.send(s.payload().to_bytes().to_vec());
        })
        .wait()
        .unwrap();
    (sub, rx)
}

/// The library pipeline on the same stream with the same config.
fn library_messages(config: &Path, stream: &Path) -> Vec<TiresMessage> {
    let cfg = NodeConfig::load(config).unwrap();
    let (v, t) = load_models(&cfg).unwrap();
    let (mut replay, cam) = Replay::open(stream, None).unwrap();
    let params = cfg.pipeline_params(&v.layout().classes).unwrap();
    let mut p = Pipeline::new(cam, v, t, params);
    let mut out = Vec::new();
    while let Some(f) = replay.next_frame().unwrap() {
        let msg = p.process(&f).unwrap();
        out.push(msg);
    }
    out
}

fn untimed(mut m: TiresMessage) -> TiresMessage {
    m.timings_ms = StageTimings::default();
    m
}

#[test]
fn replay_publishes_every_frame_in_order_with_the_library_pipelines_tire_points() {
    let stream = t07_cam4();
    let rec = RecordedStream::open(stream).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let (bridge, camera) = (rec.camera.bridge.as_str(), rec.camera.camera.as_str());
    let config = common::node_config(dir.path(), bridge, camera, port, "");
    let session = common::zenoh_listener(port);
    let key = tires_key(bridge, camera);
    let (_sub, rx) = collect(&session, &key);
    let (_status_sub, status_rx) = collect(&session, &status_key(bridge, camera));

    let mut child = replay(&config, stream, "fast", Stdio::piped());
    let status = child.wait_exit(Duration::from_secs(300));
    let mut log = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut log);
    }
    assert!(status.success(), "node failed: {status}\n{log}");
    // JSON log lines, one of them the final summary.
    assert!(
        log.lines().any(|l| l.contains("\"message\":\"summary\"")),
        "no summary line in\n{log}"
    );

    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = Vec::new();
    while got.len() < rec.index.len() && Instant::now() < deadline {
        if let Ok(b) = rx.recv_timeout(Duration::from_millis(100)) {
            got.push(TiresMessage::decode(&key, &b).unwrap());
        }
    }
    assert_eq!(got.len(), rec.index.len(), "messages received vs frames");
    for (m, r) in got.iter().zip(&rec.index) {
        assert_eq!((m.frame, m.gps_ns, m.sync), (r.frame, r.gps_ns, r.sync));
        assert_eq!(m.capture_ns, r.capture_ns);
    }
    let statuses: Vec<StatusMessage> = status_rx
        .try_iter()
        .map(|b| StatusMessage::decode("status", &b).unwrap())
        .collect();
    let last = statuses.last().expect("a status message");
    assert_eq!(last.frames_out, rec.index.len() as u64);
    assert_eq!(last.frames_dropped, 0);

    let lib = library_messages(&config, stream);
    assert_eq!(lib.len(), got.len());
    // The last message says the stream ended.
    let ends: Vec<bool> = got.iter().map(|m| m.end_of_stream).collect();
    assert_eq!(ends.iter().filter(|e| **e).count(), 1);
    assert_eq!(ends.last(), Some(&true));
    // Numbered by the recording's start (high 32 bits) and the frame.
    let base = got[0].seq.unwrap() & !0xffff_ffff;
    assert_eq!(base >> 32, (rec.index[0].gps_ns / 1_000_000_000) as u64);
    assert!(got.iter().all(|m| m.seq == Some(base | m.frame)));
    if let Some(m) = got.last_mut() {
        m.end_of_stream = false;
    }
    let mut tires = 0;
    for (mut a, b) in got.into_iter().zip(lib) {
        tires += b.vehicles.iter().map(|v| v.tires.len()).sum::<usize>();
        // The library numbers by frame alone (checked above).
        a.seq = b.seq;
        assert_eq!(untimed(a), untimed(b));
    }
    assert!(
        tires > 50,
        "only {tires} tire points: the comparison would be empty"
    );
    eprintln!(
        "{} frames, {tires} tire points equal to the library's; {} static frames",
        rec.index.len(),
        last.frames_static
    );
}

#[test]
fn sigterm_drains_flushes_and_exits_0() {
    let stream = t07_cam4();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cam = RecordedStream::open(stream).unwrap().camera;
    let config = common::node_config(dir.path(), &cam.bridge, &cam.camera, port, "");
    let session = common::zenoh_listener(port);
    let key = tires_key(&cam.bridge, &cam.camera);
    let (_sub, rx) = collect(&session, &key);
    let mut child = replay(&config, stream, "realtime", Stdio::null());
    // Wait for the first messages, then stop it mid-stream.
    let first = rx
        .recv_timeout(Duration::from_secs(120))
        .expect("a first message");
    let mut got = vec![TiresMessage::decode(&key, &first).unwrap()];
    std::thread::sleep(Duration::from_millis(1000));
    child.terminate();
    let t = Instant::now();
    let status = child.wait_exit(Duration::from_secs(30));
    assert!(status.success(), "exit status after SIGTERM: {status}");
    assert!(
        t.elapsed() < Duration::from_secs(10),
        "stop took {:?}",
        t.elapsed()
    );
    std::thread::sleep(Duration::from_millis(300));
    got.extend(
        rx.try_iter()
            .map(|b| TiresMessage::decode(&key, &b).unwrap()),
    );
    let frames: Vec<u64> = got.iter().map(|m| m.frame).collect();
    assert!(
        frames.len() > 5 && frames.len() < 176,
        "{} frames",
        frames.len()
    );
    assert_eq!(
        frames,
        (0..frames.len() as u64).collect::<Vec<_>>(),
        "gapless from 0"
    );
}

/// One broken config: what to change, and what the error must name.
fn broken(
    dir: &Path,
    name: &str,
    edit: &dyn Fn(&str) -> String,
    camera: Option<String>,
) -> PathBuf {
    let d = dir.join(name);
    std::fs::create_dir_all(&d).unwrap();
    let base = common::node_config(&d, "b1", "cam04", 7447, "");
    let mut text = std::fs::read_to_string(&base).unwrap();
    if let Some(cam) = camera {
        std::fs::write(d.join("camera.toml"), cam).unwrap();
        text = text.replace(
            "camera = \"cam04\"\n",
            "camera = \"cam04\"\ncamera_config = \"camera.toml\"\n",
        );
    }
    std::fs::write(&base, edit(&text)).unwrap();
    base
}

#[test]
fn check_config_names_what_is_wrong_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let stream = t07_cam4();
    let cam_text = std::fs::read_to_string(stream.join("camera.toml")).unwrap();
    let cam_text = cam_text
        .replace("bridge = \"", "bridge = \"b1\" #")
        .replace("camera = \"", "camera = \"cam04\" #");
    let landmarks_at = cam_text.find("[[landmark]]").unwrap();
    let no_landmarks = cam_text[..landmarks_at].to_string();
    let three: String = {
        let blocks: Vec<&str> = cam_text[landmarks_at..]
            .split("[[landmark]]")
            .skip(1)
            .take(3)
            .collect();
        let mut s = no_landmarks.clone();
        for b in blocks {
            s.push_str("[[landmark]]");
            s.push_str(b);
        }
        s
    };
    let same = |t: &str| t.to_string();
    let cases: Vec<(&str, PathBuf, &str)> = vec![
        (
            "missing landmarks",
            broken(dir.path(), "a", &same, Some(no_landmarks)),
            "0 landmarks",
        ),
        (
            "3 landmarks",
            broken(dir.path(), "b", &same, Some(three)),
            "3 landmarks",
        ),
        (
            "NaN",
            broken(
                dir.path(),
                "c",
                &|t| format!("{t}\n[detect]\nvehicle_confidence = nan\n"),
                None,
            ),
            "detect.vehicle_confidence",
        ),
        (
            "unknown key",
            broken(
                dir.path(),
                "d",
                &|t| t.replace("[log]\n", "[log]\nverbosity = 3\n"),
                None,
            ),
            "verbosity",
        ),
        (
            "missing model",
            broken(
                dir.path(),
                "e",
                &|t| t.replace("tire-seg.onnx", "tire-seg-v9.onnx"),
                None,
            ),
            "models.tire",
        ),
        (
            "missing ORT library",
            broken(
                dir.path(),
                "f",
                &|t| t.replace("libonnxruntime.so", "libonnxruntime-gone.so"),
                None,
            ),
            "models.onnxruntime",
        ),
        (
            "not an ORT library",
            broken(
                dir.path(),
                "g",
                &|t| {
                    let fake = dir.path().join("g/libfake.so");
                    std::fs::write(&fake, b"not a library").unwrap();
                    let ort = ort_library().display().to_string();
                    t.replace(&ort, &fake.display().to_string())
                },
                None,
            ),
            "libfake.so",
        ),
    ];
    for (what, path, must_name) in &cases {
        let out = run_exit(Command::new(NODE).arg("check-config").arg(path), 2);
        let err = String::from_utf8_lossy(&out.stderr);
        let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{what}: one line expected:\n{err}");
        assert!(lines[0].contains(must_name), "{what}: {err}");
        assert!(out.stdout.is_empty(), "{what}");
        eprintln!("{what}: {}", lines[0]);
    }
    // The unbroken config prints itself resolved and exits 0.
    let good = broken(dir.path(), "ok", &same, None);
    let out = run_ok(Command::new(NODE).arg("check-config").arg(&good));
    let printed = String::from_utf8(out.stdout).unwrap();
    assert!(printed.contains("max_cosine_distance = 0.3"), "{printed}");
}

#[test]
fn record_writes_a_stream_that_replays_with_its_times() {
    let stream = t07_cam4();
    let (replay, cam) = Replay::open(stream, None).unwrap();
    let out = tempfile::tempdir().unwrap();
    let n = record_frames(
        Box::new(replay),
        &cam,
        &Clock::System,
        out.path(),
        8_000_000,
        ClockSource::System,
        None,
        &std::sync::atomic::AtomicBool::new(false),
    )
    .unwrap();
    let src = RecordedStream::open(stream).unwrap();
    assert_eq!(n, src.index.len() as u64);
    let rec = RecordedStream::open(out.path()).unwrap();
    assert_eq!(rec.index.len(), src.index.len());
    // A replayed frame already has its GPS time: recording keeps it.
    for (a, b) in rec.index.iter().zip(&src.index) {
        assert_eq!(
            (a.frame, a.capture_ns, a.gps_ns, a.sync),
            (b.frame, b.capture_ns, b.gps_ns, b.sync)
        );
    }
    let (mut again, _) = Replay::open(out.path(), None).unwrap();
    let mut frames = 0;
    while again.next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert_eq!(frames, src.index.len());
}

#[test]
fn the_deploy_template_is_a_valid_config() {
    let template = std::fs::read_to_string(workspace_root().join("deploy/node.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let real = with_checkout_paths;
    let cfg = NodeConfig::from_toml(&real(&template), &dir.path().join("node.toml")).unwrap();
    // The values it shows are the defaults.
    let defaults = NodeConfig::from_toml(
        &real(
            "[node]\nbridge = \"mybridge\"\ncamera = \"cam04\"\n[models]\nvehicle = \"/usr/share/deckwatch/models/vehicle-det.onnx\"\ntire = \"/usr/share/deckwatch/models/tire-seg.onnx\"\nonnxruntime = \"/usr/lib/deckwatch/libonnxruntime.so.1.31.1\"\n",
        ),
        &dir.path().join("node.toml"),
    )
    .unwrap();
    let mut cfg2 = cfg.clone();
    cfg2.zenoh.mode = None;
    cfg2.zenoh.connect.clear();
    // The certificates come from systemd's credentials directory.
    let tls = cfg2.zenoh.tls.take().expect("[zenoh.tls]");
    assert!(tls.key.is_some_and(|k| k.ends_with("node.key")));
    // The one value the template sets that has no default: where the
    // spool lives (a path of the installation).
    assert_eq!(
        cfg2.publish.spool.take().as_deref(),
        Some(std::path::Path::new("/var/lib/deckwatch/spool"))
    );
    assert_eq!(cfg2, defaults);
    deckwatch_proto::transport::zenoh_config(&cfg.zenoh).unwrap();
}

/// `text` (a deploy/ config) with the installed paths turned into this
/// checkout's.
fn with_checkout_paths(text: &str) -> String {
    text.replace(
        "/usr/share/deckwatch/models/",
        &format!("{}/", workspace_root().join("models").display()),
    )
    .replace(
        "/usr/lib/deckwatch/libonnxruntime.so.1.31.1",
        &ort_library().display().to_string(),
    )
    .replace("camera_config = \"camera-cam04.toml\"", "")
}

#[test]
fn the_pi_presets_are_valid_configs_that_change_only_the_budget() {
    let dir = tempfile::tempdir().unwrap();
    let load = |name: &str| {
        let text = std::fs::read_to_string(workspace_root().join(name)).unwrap();
        NodeConfig::from_toml(&with_checkout_paths(&text), &dir.path().join("node.toml"))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let template = load("deploy/node.toml");
    for name in ["deploy/presets/pi4.toml", "deploy/presets/pi5.toml"] {
        let mut p = load(name);
        assert!(p.models.intra_threads > 1, "{name}: more than one core");
        // Everything else is the template's.
        assert!(
            p.models.vehicle.to_string_lossy().ends_with("-int8.onnx")
                && p.models.tire.to_string_lossy().ends_with("-int8.onnx"),
            "{name}: the int8 models"
        );
        p.models.intra_threads = template.models.intra_threads;
        p.models.vehicle = template.models.vehicle.clone();
        p.models.tire = template.models.tire.clone();
        p.track = template.track;
        p.motion = template.motion;
        p.queue = template.queue.clone();
        assert_eq!(p, template, "{name}");
    }
}

#[test]
fn an_rpicam_vid_recording_replays_with_the_nodes_camera_config() {
    // What `rpicam-vid --codec h264 --inline -o video.h264 --save-pts
    // video.pts` leaves on a Pi: the video and its timestamp file only.
    let src = RecordedStream::open(t07_cam4()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for f in ["video.h264", "video.pts"] {
        std::fs::copy(t07_cam4().join(f), dir.path().join(f)).unwrap();
    }
    assert!(
        Replay::open(dir.path(), None).is_err(),
        "no camera config: an error"
    );
    let (mut r, _) = Replay::open(dir.path(), Some(&src.camera)).unwrap();
    let mut n = 0u64;
    let t0 = src.index[0].capture_ns;
    while let Some(f) = r.next_frame().unwrap() {
        // Capture times from the timestamp file (ms, 3 decimals), relative to the first frame.
        let want = src.index[f.frame as usize].capture_ns - t0;
        assert!(
            (f.capture_ns - want).abs() <= 500,
            "frame {}: {} vs {want}",
            f.frame,
            f.capture_ns
        );
        assert!(f.gps.is_none(), "no GPS time in an rpicam-vid recording");
        n += 1;
    }
    assert_eq!(n, src.index.len() as u64);
}
