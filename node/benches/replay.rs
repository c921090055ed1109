//! Replay throughput: frames per second of `deckwatch-node replay --pace
//! fast` on `t07` camera 4 (1280×720, one intra-op thread unless said), the real
//! binary publishing into a real Zenoh subscriber on loopback; with the
//! motion gate on (the default) and off, and with two intra-op threads. Then, from the library, where the
//! time goes per frame: decoding, and the pipeline on frames with a vehicle
//! in view and on frames of an empty deck, gate on and off.
//!
//! `cargo bench -p deckwatch-node --bench replay` (prints medians).

// A benchmark harness: a failure should stop it loudly.
#![allow(clippy::unwrap_used)]

#[path = "../tests/common/mod.rs"]
mod common;

use std::process::{Command, Stdio};
use std::time::Instant;

use deckwatch_node::capture::replay::Replay;
use deckwatch_node::capture::Capture;
use deckwatch_node::config::NodeConfig;
use deckwatch_node::daemon::load_models;
use deckwatch_node::pipeline::Pipeline;
use deckwatch_proto::message::TiresMessage;
use deckwatch_proto::stream::RecordedStream;
use deckwatch_testkit::{free_port, render_stream, run_ok};
use zenoh::Wait;

const NODE: &str = env!("CARGO_BIN_EXE_deckwatch-node");
const RUNS: usize = 3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One `replay --pace fast`: frames per second from the node's own "done"
/// line (first frame to last message, model loading excluded), and over
/// the stretch of frames with a vehicle in view (from the arrival times of
/// their messages at the subscriber).
fn replay_fps(config: &std::path::Path, stream: &std::path::Path, port: u16) -> (f64, f64) {
    let session = common::zenoh_listener(port);
    let cam = RecordedStream::open(stream).unwrap().camera;
    let key = deckwatch_proto::message::tires_key(&cam.bridge, &cam.camera);
    let arrivals = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let a2 = arrivals.clone();
    let k2 = key.clone();
    let _sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            let m = TiresMessage::decode(&k2, &s.payload().to_bytes()).unwrap();
            a2.lock()
                .unwrap()
                .push((Instant::now(), !m.vehicles.is_empty()));
        })
        .wait()
        .unwrap();
    let out = run_ok(
        Command::new(NODE)
            .args(["replay", "--pace", "fast", "--config"])
            .arg(config)
            .arg("--stream")
            .arg(stream)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    let log = String::from_utf8_lossy(&out.stderr);
    let done = log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["message"] == "done")
        .expect("a done line");
    let whole = done["frames_out"].as_f64().unwrap() / done["seconds"].as_f64().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let a = arrivals.lock().unwrap();
    let first = a.iter().position(|x| x.1).unwrap();
    let last = a.iter().rposition(|x| x.1).unwrap();
    let span = a[last].0.duration_since(a[first].0).as_secs_f64();
    (whole, (last - first) as f64 / span)
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let stream = dir.path().join("t07-cam04");
    eprintln!("rendering t07 camera 4 …");
    render_stream("t07", 4, &stream);
    let cam = RecordedStream::open(&stream).unwrap().camera;
    for (label, extra, threads) in [
        ("motion gate on ", "", 1),
        ("motion gate off", "\n[motion]\nenabled = false\n", 1),
        ("gate on, 2 intra-op threads", "", 2),
    ] {
        let cfg_dir = tempfile::tempdir().unwrap();
        let port = free_port();
        let config = common::node_config(cfg_dir.path(), &cam.bridge, &cam.camera, port, extra);
        let text = std::fs::read_to_string(&config).unwrap();
        let text = text.replace(
            "[models]\n",
            &format!("[models]\nintra_threads = {threads}\n"),
        );
        std::fs::write(&config, text).unwrap();
        let runs: Vec<(f64, f64)> = (0..RUNS)
            .map(|_| replay_fps(&config, &stream, port))
            .collect();
        let show = |v: Vec<f64>| {
            format!(
                "median {:.1} fps (runs: {})",
                median(v.clone()),
                v.iter()
                    .map(|f| format!("{f:.1}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        };
        println!(
            "replay --pace fast, t07 cam 4, {label}: whole stream {}; truck in view {}",
            show(runs.iter().map(|r| r.0).collect()),
            show(runs.iter().map(|r| r.1).collect()),
        );
    }

    // Where the time goes, per frame (library, one thread).
    let cfg_dir = tempfile::tempdir().unwrap();
    let config = common::node_config(cfg_dir.path(), &cam.bridge, &cam.camera, 1, "");
    let cfg = NodeConfig::load(&config).unwrap();
    let (mut replay, camera) = Replay::open(&stream, None).unwrap();
    let mut frames = Vec::new();
    let mut decode = Vec::new();
    loop {
        let t = Instant::now();
        let Some(f) = replay.next_frame().unwrap() else {
            break;
        };
        decode.push(t.elapsed().as_secs_f64() * 1e3);
        frames.push(f);
    }
    println!(
        "decode (OpenH264, 1280x720): median {:.2} ms/frame",
        median(decode)
    );
    let mut busy = Vec::new();
    for gate in [true, false] {
        let (v, t) = load_models(&cfg).unwrap();
        let mut params = cfg.pipeline_params(&v.layout().classes).unwrap();
        if !gate {
            params.motion.enabled = false;
        }
        let mut p = Pipeline::new(camera.clone(), v, t, params);
        let (mut with_vehicle, mut empty) = (Vec::new(), Vec::new());
        for (k, f) in frames.iter().enumerate() {
            let t0 = Instant::now();
            let m = p.process(f).unwrap();
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            if gate {
                busy.push(!m.static_deck);
            }
            if !m.vehicles.is_empty() {
                with_vehicle.push(ms);
            } else if !busy[k] {
                // Frames the gate judged still (the same set in both runs).
                empty.push(ms);
            }
        }
        let label = if gate { "gate on " } else { "gate off" };
        println!(
            "pipeline, {label}: median {:.2} ms/frame with a vehicle in view ({} frames), {:.2} ms/frame on an empty deck ({} frames)",
            median(with_vehicle.clone()),
            with_vehicle.len(),
            median(empty.clone()),
            empty.len()
        );
    }
}
