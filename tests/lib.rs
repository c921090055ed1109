//! deckwatch's workspace-level end-to-end tests: recorded streams replayed
//! by real `deckwatch-node` processes, over real Zenoh on loopback, into a
//! real `deckwatch-aggregator` — scored against ground truth (`e2e.rs`),
//! and with the processes killed, stopped and starved along the way
//! (`faults.rs`). The binaries are the workspace's own: `cargo test
//! --workspace` builds them first (a lone `cargo test -p deckwatch-e2e`
//! builds any that are missing).
//!
//! This library is what both share: a [`Rig`] of rendered streams with the
//! configs of the aggregator and the nodes that replay them.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use deckwatch_proto::stream::RecordedStream;
use deckwatch_testkit::{
    free_port, ort_library, render_scenario, workspace_binary, workspace_root, KillOnDrop,
};

/// A scenario rendered on some cameras in a temporary directory, and a
/// loopback port for the aggregator to listen on.
pub struct Rig {
    pub dir: tempfile::TempDir,
    /// `<dir>/render`: `truth.csv` and one stream per camera.
    pub render: PathBuf,
    pub streams: Vec<PathBuf>,
    /// The cameras' ids, in `streams`' order.
    pub cameras: Vec<String>,
    pub bridge: String,
    pub port: u16,
}

impl Rig {
    /// Renders `scenario` (a preset or a scenario file) on `cameras`.
    pub fn render(scenario: &str, cameras: &[u32]) -> Self {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let render = dir.path().join("render");
        render_scenario(scenario, cameras, &render);
        let streams: Vec<PathBuf> = cameras
            .iter()
            .map(|c| render.join(format!("cam{c:02}")))
            .collect();
        let configs: Vec<_> = streams
            .iter()
            .map(|s| {
                RecordedStream::open(s)
                    .unwrap_or_else(|e| panic!("{}: {e}", s.display()))
                    .camera
            })
            .collect();
        Self {
            bridge: configs[0].bridge.clone(),
            cameras: configs.into_iter().map(|c| c.camera).collect(),
            dir,
            render,
            streams,
            port: free_port(),
        }
    }

    /// Writes `<dir>/<name>.toml`: an aggregator waiting for every camera,
    /// listening on the rig's port, writing into `out` and recording the
    /// messages it receives.
    pub fn aggregator_config(&self, name: &str, out: &Path) -> PathBuf {
        let cameras: Vec<String> = self.cameras.iter().map(|c| format!("\"{c}\"")).collect();
        let text = format!(
            "[aggregator]\nbridge = \"{}\"\ncameras = [{}]\nout = \"{}\"\nrecord_messages = true\n\
             [zenoh]\nmode = \"peer\"\nlisten = [\"tcp/127.0.0.1:{}\"]\n[log]\nformat = \"json\"\n",
            self.bridge,
            cameras.join(", "),
            out.display(),
            self.port
        );
        let path = self.dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, text).expect("writing the aggregator's config");
        path
    }

    /// Writes `<dir>/node-<camera>.toml` for camera `i`: the workspace's
    /// models, connecting to the rig's port.
    pub fn node_config(&self, i: usize) -> PathBuf {
        let text = format!(
            "[node]\nbridge = \"{}\"\ncamera = \"{}\"\n[models]\nvehicle = \"{}\"\ntire = \"{}\"\n\
             onnxruntime = \"{}\"\n[zenoh]\nmode = \"peer\"\nconnect = [\"tcp/127.0.0.1:{}\"]\n\
             listen = [\"tcp/127.0.0.1:0\"]\n\
             [log]\nformat = \"json\"\n",
            self.bridge,
            self.cameras[i],
            workspace_root().join("models/vehicle-det.onnx").display(),
            workspace_root().join("models/tire-seg.onnx").display(),
            ort_library().display(),
            self.port
        );
        let path = self
            .dir
            .path()
            .join(format!("node-{}.toml", self.cameras[i]));
        std::fs::write(&path, text).expect("writing a node's config");
        path
    }

    /// `deckwatch-aggregator run` on `config`, its log appended to `log`
    /// (a pipe read only at the end could fill up).
    pub fn spawn_aggregator(&self, config: &Path, log: &Path) -> KillOnDrop {
        KillOnDrop::spawn(
            Command::new(workspace_binary("deckwatch-aggregator"))
                .args(["run", "--config"])
                .arg(config)
                .stdout(Stdio::null())
                .stderr(append(log)),
        )
    }

    /// `deckwatch-node replay --pace fast` of camera `i`'s stream, its log
    /// appended to `log`.
    pub fn spawn_node(&self, i: usize, log: &Path) -> KillOnDrop {
        KillOnDrop::spawn(
            Command::new(workspace_binary("deckwatch-node"))
                .args(["replay", "--pace", "fast", "--config"])
                .arg(self.node_config(i))
                .arg("--stream")
                .arg(&self.streams[i])
                .stdout(Stdio::null())
                .stderr(append(log)),
        )
    }
}

/// `path` opened to append (created if missing): a log several runs of a
/// process share.
pub fn append(path: &Path) -> std::fs::File {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The last `n` lines of the file at `path`, for a failure's message.
pub fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Every output file under an aggregator's `out` but its journal and its
/// recording of the messages (their order is the network's), by path
/// below `out`: what two runs must agree on byte for byte.
pub fn outputs(out: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    for dir in [out.to_path_buf(), out.join("passages")] {
        let entries = std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for e in entries {
            let p = e.expect("a directory entry").path();
            let name = p
                .file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            if p.is_file() && name != "journal.redb" && name != "messages.jsonl" {
                let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                files.insert(p.strip_prefix(out).unwrap_or(&p).to_path_buf(), bytes);
            }
        }
    }
    files
}
