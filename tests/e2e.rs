//! End to end on loopback: `t07` rendered on cameras 4 (N) and 6 (S),
//! which look at the same stretch of deck from the two shoulders, replayed
//! by two real `deckwatch-node` processes, over real Zenoh, into a real
//! `deckwatch-aggregator`; the fused output scored against the truth.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use deckwatch_aggregator::score::{score, ScoreParams};
use deckwatch_proto::fused::read_fused;
use deckwatch_proto::stream::RecordedStream;
use deckwatch_proto::truth::read_truth;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A binary of this build of the workspace, built here if missing (a
/// build with other features: slow, so not done when it exists).
fn workspace_binary(package: &str, name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let bin = dir.join(name);
    if !bin.is_file() {
        let profile = if dir.file_name().is_some_and(|n| n == "release") {
            "release"
        } else {
            "test"
        };
        let st = Command::new(env!("CARGO"))
            .args(["build", "--profile", profile, "-p", package, "--bin", name])
            .current_dir(repo())
            .status()
            .unwrap();
        assert!(st.success(), "building {name}");
    }
    assert!(bin.is_file(), "{} missing", bin.display());
    bin
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait(c: &mut Kill, limit: Duration) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = c.0.try_wait().unwrap() {
            return s;
        }
        assert!(t.elapsed() < limit, "process did not exit within {limit:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Renders, replays and aggregates; returns what came out.
fn run_t07_cameras_4_and_6() -> Outcome {
    let node = workspace_binary("deckwatch-node", "deckwatch-node");
    let aggregator = workspace_binary("deckwatch-aggregator", "deckwatch-aggregator");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("render");
    let job = deckwatch_sim::record::RenderJob {
        scenario: deckwatch_sim::scenario::Scenario::preset("t07").unwrap(),
        cameras: vec![4, 6],
        seed: 1,
        sway_deg: deckwatch_sim::scene::DEFAULT_SWAY_DEG,
        width: 1280,
        height: 720,
        look: deckwatch_sim::render::Look::default(),
        out: out.clone(),
        png_every: 0,
        bitrate_bps: 8_000_000,
        threads: 2,
    };
    deckwatch_sim::record::render_job(&job, &|| {}).unwrap();
    let streams: Vec<PathBuf> = ["cam04", "cam06"].iter().map(|c| out.join(c)).collect();
    let cams: Vec<_> = streams
        .iter()
        .map(|s| RecordedStream::open(s).unwrap().camera)
        .collect();
    let bridge = cams[0].bridge.clone();

    let port = free_port();
    let agg_out = dir.path().join("agg");
    let agg_cfg = dir.path().join("aggregator.toml");
    std::fs::write(
        &agg_cfg,
        format!(
            "[aggregator]\nbridge = \"{bridge}\"\ncameras = [\"{}\", \"{}\"]\nout = \"{}\"\n[zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{port}\"]\n[log]\nformat = \"json\"\n",
            cams[0].camera,
            cams[1].camera,
            agg_out.display()
        ),
    )
    .unwrap();
    let check = Command::new(&aggregator)
        .arg("check-config")
        .arg(&agg_cfg)
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let mut agg = Kill(
        Command::new(&aggregator)
            .args(["run", "--config"])
            .arg(&agg_cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let ort = std::env::var_os("DECKWATCH_ORT_LIB").map_or_else(
        || repo().join(".deps/onnxruntime/libonnxruntime.so.1.31.1"),
        PathBuf::from,
    );
    let mut nodes = Vec::new();
    for (cam, stream) in cams.iter().zip(&streams) {
        let cfg = dir.path().join(format!("node-{}.toml", cam.camera));
        std::fs::write(
            &cfg,
            format!(
                "[node]\nbridge = \"{bridge}\"\ncamera = \"{}\"\n[models]\nvehicle = \"{}\"\ntire = \"{}\"\nonnxruntime = \"{}\"\n[zenoh]\nmode = \"peer\"\nconnect = [\"tcp/127.0.0.1:{port}\"]\n[log]\nformat = \"json\"\n",
                cam.camera,
                repo().join("models/vehicle-det.onnx").display(),
                repo().join("models/tire-seg.onnx").display(),
                ort.display()
            ),
        )
        .unwrap();
        nodes.push(Kill(
            Command::new(&node)
                .args(["replay", "--pace", "fast", "--config"])
                .arg(&cfg)
                .arg("--stream")
                .arg(stream)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        ));
    }
    for n in &mut nodes {
        assert!(wait(n, Duration::from_secs(600)).success(), "a node failed");
    }
    // Let the last messages arrive, then stop the aggregator: it writes
    // what it holds.
    std::thread::sleep(Duration::from_millis(1500));
    let pid = agg.0.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let st = wait(&mut agg, Duration::from_secs(30));
    let mut log = String::new();
    if let Some(mut e) = agg.0.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut log);
    }
    assert!(st.success(), "aggregator: {st}\n{log}");

    let truth = read_truth(&out.join("truth.csv")).unwrap();
    let fused = read_fused(&agg_out.join("tires.csv")).unwrap();
    let passages = std::fs::read_to_string(agg_out.join("passages.csv")).unwrap();
    let s = score(&truth, &fused, &ScoreParams::default());
    eprintln!("{}\n{passages}", s.table());
    if std::env::var_os("DECKWATCH_E2E_KEEP").is_some() {
        // Diagnostic: keep the streams, configs and outputs.
        eprintln!("kept {}", dir.keep().display());
    }
    Outcome {
        fused: fused.len(),
        passages: passages.lines().count() - 1,
        score: s,
        log,
    }
}

struct Outcome {
    fused: usize,
    passages: usize,
    score: deckwatch_aggregator::score::Score,
    log: String,
}

/// The chain works: every process exits cleanly, the aggregator's messages
/// were all decoded and none was late, its passages are in `tires.csv`,
/// and the truck is among them.
#[test]
fn t07_cameras_4_and_6_reach_the_aggregator_and_are_written() {
    let o = run_t07_cameras_4_and_6();
    let done = o
        .log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["message"] == "done")
        .expect("the aggregator's done line");
    // 176 frames from each camera, every one decoded, none late.
    assert_eq!(done["messages"], 352, "{}", o.log);
    assert_eq!(done["bad"], 0);
    assert_eq!(done["late"], 0);
    assert!(
        o.fused > 100 && o.passages >= 1,
        "{} points, {} passages",
        o.fused,
        o.passages
    );
    assert_eq!(o.score.truth_vehicles, 1);
    assert!(o.score.scored_frames > 50, "{}", o.score.table());
}

/// The end-to-end bars (one vehicle, no identity switch, per-frame maximum
/// tire error ≤ 10 cm, p95 ≤ 5 cm). Not met yet: the perception's contact
/// points are not good enough (see node/README.md), so this runs on demand.
#[test]
#[ignore = "the end-to-end accuracy bars are not met yet; run with --ignored"]
fn t07_cameras_4_and_6_meet_the_end_to_end_bars() {
    let o = run_t07_cameras_4_and_6();
    let s = &o.score;
    assert_eq!(
        s.output_vehicles,
        1,
        "one truck, one vehicle\n{}",
        s.table()
    );
    assert_eq!(s.identity_switches, 0);
    assert!(s.max_m <= 0.10 && s.p95_m <= 0.05, "{}", s.table());
}
