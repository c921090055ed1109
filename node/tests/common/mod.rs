//! Shared by the node's tests: a scenario rendered, H.264-encoded and
//! decoded frame by frame, as a camera node would receive it; the ONNX
//! Runtime and the committed models; percentiles; node configs and a Zenoh
//! listener. What is not the node's own comes from `deckwatch-testkit`.

#![allow(dead_code)] // each test crate uses its own part

use std::path::{Path, PathBuf};

use deckwatch_node::detect::onnx::{Runtime, YoloModel};
use deckwatch_node::detect::yolo::Task;
use openh264::decoder::Decoder;
use openh264::encoder::Encoder;
use openh264::formats::{RgbSliceU8, YUVBuffer};
use openh264::nal_units;

use deckwatch_sim::record::{encoder, render_frame};
use deckwatch_sim::render::{Image, Look, Renderer};
use deckwatch_sim::scenario::{Motion, Scenario};
use deckwatch_sim::scene::Rig;

/// The t07 camera 4 stream (`deckwatch_testkit::render_stream`), rendered
/// once per test process.
pub fn t07_cam4() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let d = tempfile::tempdir().expect("a temporary directory");
        deckwatch_testkit::render_stream("t07", 4, d.path());
        d
    })
    .path()
}

/// A `deckwatch-node replay` process (this build's binary) of `stream`
/// with `config`, paced `pace` (`fast` or `realtime`).
pub fn replay(
    config: &Path,
    stream: &Path,
    pace: &str,
    stderr: std::process::Stdio,
) -> deckwatch_testkit::KillOnDrop {
    deckwatch_testkit::KillOnDrop::spawn(
        std::process::Command::new(env!("CARGO_BIN_EXE_deckwatch-node"))
            .args(["replay", "--config"])
            .arg(config)
            .arg("--stream")
            .arg(stream)
            .args(["--pace", pace])
            .stdout(std::process::Stdio::null())
            .stderr(stderr),
    )
}

/// Frames of one camera: the render (with its truth buffers) and the RGB
/// the decoder gives back.
pub struct DecodedStream {
    pub scenario: Scenario,
    pub motions: Vec<Motion>,
    pub rig: Rig,
    look: Look,
    renderer: Renderer,
    enc: Encoder,
    dec: Decoder,
    yuv: YUVBuffer,
    pub rgb: Vec<u8>,
}

impl DecodedStream {
    /// Camera `cam` of preset `scenario` (seed 1) with `sway` degrees.
    pub fn new(scenario: &str, cam: u32, sway: f64) -> Self {
        let scenario = Scenario::preset(scenario).unwrap();
        let rig = Rig::new(cam, 1, sway, 1280, 720).unwrap();
        Self {
            motions: scenario.motions(),
            scenario,
            renderer: Renderer::new(rig.model),
            rig,
            look: Look::default(),
            enc: encoder(8_000_000).unwrap(),
            dec: Decoder::new().unwrap(),
            yuv: YUVBuffer::new(1280, 720),
            rgb: vec![0u8; 1280 * 720 * 3],
        }
    }

    /// The same camera with `sensor`'s row timing.
    #[allow(dead_code)] // each test crate uses its own part
    pub fn with_sensor(mut self, sensor: deckwatch_proto::Sensor) -> Self {
        self.rig = self.rig.with_sensor(sensor);
        self
    }

    pub fn frame_count(&self) -> u64 {
        self.scenario.frame_count()
    }

    /// Renders, encodes and decodes frame `k` (frames must come in order);
    /// the decoded picture is in `self.rgb`, the render is returned.
    pub fn next(&mut self, k: u64) -> Image {
        let image = render_frame(
            &mut self.renderer,
            &self.rig,
            &self.motions,
            &self.look,
            1,
            k,
        )
        .clone();
        self.yuv.read_rgb8(RgbSliceU8::new(&image.rgb, (1280, 720)));
        let bits = self.enc.encode(&self.yuv).unwrap().to_vec();
        let mut decoded = false;
        for nal in nal_units(&bits) {
            if let Some(frame) = self.dec.decode(nal).unwrap() {
                frame.write_rgb8(&mut self.rgb);
                decoded = true;
            }
        }
        assert!(decoded, "frame {k} did not decode");
        image
    }
}

#[allow(unused_imports)] // as above: each test crate uses its own part
pub use deckwatch_testkit::{free_port, ort_library, workspace_root as repo};

/// The process's ONNX Runtime.
pub fn runtime() -> &'static Runtime {
    Runtime::load(&ort_library()).unwrap_or_else(|e| {
        panic!("{e}\n(run deploy/install-deps.sh, or point DECKWATCH_ORT_LIB at libonnxruntime.so)")
    })
}

/// The committed model `models/<file>`, or the candidate the environment
/// variable `env` names (to compare it with the committed one on the same
/// checks).
fn model(env: &str, file: &str, task: Task) -> YoloModel {
    let path =
        std::env::var_os(env).map_or_else(|| repo().join("models").join(file), PathBuf::from);
    YoloModel::load(runtime(), &path, task, 1).unwrap()
}

/// The committed vehicle detector, or `$DECKWATCH_TEST_VEHICLE_MODEL`.
pub fn vehicle_model() -> YoloModel {
    model(
        "DECKWATCH_TEST_VEHICLE_MODEL",
        "vehicle-det.onnx",
        Task::Detect,
    )
}

/// The committed tire segmenter, or `$DECKWATCH_TEST_TIRE_MODEL`.
pub fn tire_model() -> YoloModel {
    model("DECKWATCH_TEST_TIRE_MODEL", "tire-seg.onnx", Task::Segment)
}

/// The `q` quantile (nearest rank) of `v`; 0 for none.
pub fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A node config in `dir` for bridge `bridge`, camera `camera`, with the
/// committed models, connecting to Zenoh at `tcp/127.0.0.1:port`; `extra`
/// is appended (more sections).
pub fn node_config(dir: &Path, bridge: &str, camera: &str, port: u16, extra: &str) -> PathBuf {
    let path = dir.join("node.toml");
    let text = format!(
        r#"[node]
bridge = "{bridge}"
camera = "{camera}"

[models]
vehicle = "{vehicle}"
tire = "{tire}"
onnxruntime = "{ort}"

[zenoh]
mode = "peer"
allow_plaintext = true
connect = ["tcp/127.0.0.1:{port}"]

[publish]
wait_for_subscriber_s = 20

[log]
format = "json"
summary_every_s = 2
{extra}"#,
        vehicle = repo().join("models/vehicle-det.onnx").display(),
        tire = repo().join("models/tire-seg.onnx").display(),
        ort = ort_library().display(),
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// A Zenoh peer listening on `tcp/127.0.0.1:port`, multicast off.
pub fn zenoh_listener(port: u16) -> zenoh::Session {
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    for (key, value) in deckwatch_testkit::zenoh_loopback(deckwatch_testkit::Link::Listen, port) {
        c.insert_json5(key, &value).unwrap();
    }
    zenoh::open(c).wait().unwrap()
}

/// The cameras named in environment variable `var` (`scenario:camera`,
/// comma separated), or in `default` when it is unset; panics on an item
/// of another form, naming it.
pub fn chosen_cameras(var: &str, default: &str) -> Vec<(String, u32)> {
    let list = std::env::var(var).unwrap_or_else(|_| default.to_string());
    list.split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|item| {
            item.split_once(':')
                .and_then(|(s, c)| Some((s.to_string(), c.parse::<u32>().ok()?)))
                .unwrap_or_else(|| panic!("{var} item {item:?}: want scenario:camera"))
        })
        .collect()
}
