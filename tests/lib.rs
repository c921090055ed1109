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
use std::time::{Duration, Instant};

use deckwatch_proto::stream::RecordedStream;
use deckwatch_testkit::{
    free_port, ort_library, render_scenario_with, workspace_binary, workspace_root, KillOnDrop,
};

/// A scenario rendered on some cameras in a temporary directory, a
/// loopback port for the aggregator to listen on, and optionally the
/// certificates of a TLS link.
pub struct Rig {
    pub dir: tempfile::TempDir,
    /// `<dir>/render`: `truth.csv` and one stream per camera.
    pub render: PathBuf,
    pub streams: Vec<PathBuf>,
    /// The cameras' ids, in `streams`' order.
    pub cameras: Vec<String>,
    pub bridge: String,
    pub port: u16,
    /// With [`Rig::with_tls`]: the bridge's CA and certificates (the
    /// aggregator's, for 127.0.0.1, and each camera's), and the links are
    /// `tls/`; plaintext `tcp/` (`allow_plaintext`) otherwise.
    pub pki: Option<PathBuf>,
}

impl Rig {
    /// Renders `scenario` (a preset or a scenario file) on `cameras`.
    pub fn render(scenario: &str, cameras: &[u32]) -> Self {
        Self::render_in(&std::env::temp_dir(), scenario, cameras)
    }

    /// [`Rig::render`] with every camera's row timing `sensor`.
    pub fn render_with(scenario: &str, cameras: &[u32], sensor: deckwatch_proto::Sensor) -> Self {
        Self::render_in_with(&std::env::temp_dir(), scenario, cameras, sensor)
    }

    /// [`Rig::render`] in a temporary directory under `parent` (created).
    pub fn render_in(parent: &Path, scenario: &str, cameras: &[u32]) -> Self {
        Self::render_in_with(parent, scenario, cameras, deckwatch_proto::Sensor::GLOBAL)
    }

    fn render_in_with(
        parent: &Path,
        scenario: &str,
        cameras: &[u32],
        sensor: deckwatch_proto::Sensor,
    ) -> Self {
        std::fs::create_dir_all(parent)
            .unwrap_or_else(|e| panic!("creating {}: {e}", parent.display()));
        let dir = tempfile::tempdir_in(parent).expect("a temporary directory");
        let render = dir.path().join("render");
        render_scenario_with(scenario, cameras, &render, sensor);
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
            pki: None,
        }
    }

    /// The rig with mutual TLS: `<dir>/pki` made by `deckwatch-aggregator
    /// certs` (CA, `aggregator` for 127.0.0.1, one per camera, and one
    /// for each of `others`).
    pub fn with_tls(mut self, others: &[&str]) -> Self {
        let pki = self.dir.path().join("pki");
        certs(&["init", "--bridge", &self.bridge], &pki);
        certs(
            &["issue", "--name", "aggregator", "--san", "127.0.0.1"],
            &pki,
        );
        for name in self
            .cameras
            .iter()
            .map(String::as_str)
            .chain(others.iter().copied())
        {
            certs(&["issue", "--name", name], &pki);
        }
        self.pki = Some(pki);
        self
    }

    /// The `[zenoh]` lines of `name`'s link: `endpoints` (`listen` or
    /// `connect`) on the rig's port, TLS with `name`'s certificate or
    /// plaintext.
    pub fn zenoh_section(&self, endpoints: &str, name: &str) -> String {
        match &self.pki {
            Some(pki) => format!(
                "[zenoh]\nmode = \"peer\"\n{endpoints} = [\"tls/127.0.0.1:{}\"]\n\
                 [zenoh.tls]\nca = \"{}\"\ncert = \"{}\"\nkey = \"{}\"\n",
                self.port,
                pki.join("ca.crt").display(),
                pki.join(format!("{name}.crt")).display(),
                pki.join(format!("{name}.key")).display(),
            ),
            None => format!(
                "[zenoh]\nmode = \"peer\"\nallow_plaintext = true\n{endpoints} = [\"tcp/127.0.0.1:{}\"]\n",
                self.port
            ),
        }
    }

    /// Writes `<dir>/<name>.toml`: an aggregator waiting for every camera,
    /// listening on the rig's port, writing into `out` and recording the
    /// messages it receives.
    pub fn aggregator_config(&self, name: &str, out: &Path) -> PathBuf {
        let cameras: Vec<String> = self.cameras.iter().map(|c| format!("\"{c}\"")).collect();
        let text = format!(
            "[aggregator]\nbridge = \"{}\"\ncameras = [{}]\nout = \"{}\"\nrecord_messages = true\n\
             {}[log]\nformat = \"json\"\n",
            self.bridge,
            cameras.join(", "),
            out.display(),
            self.zenoh_section("listen", "aggregator"),
        );
        let path = self.dir.path().join(format!("{name}.toml"));
        std::fs::write(&path, text).expect("writing the aggregator's config");
        path
    }

    /// Writes `<dir>/node-<camera>.toml` for camera `i`: the workspace's
    /// models, connecting to the rig's port.
    pub fn node_config(&self, i: usize) -> PathBuf {
        self.node_config_with(i, &ort_library())
    }

    /// [`Rig::node_config`] with the ONNX Runtime library `onnxruntime`.
    pub fn node_config_with(&self, i: usize, onnxruntime: &Path) -> PathBuf {
        let text = format!(
            "[node]\nbridge = \"{}\"\ncamera = \"{}\"\n[models]\nvehicle = \"{}\"\ntire = \"{}\"\n\
             onnxruntime = \"{}\"\n{}[log]\nformat = \"json\"\n",
            self.bridge,
            self.cameras[i],
            workspace_root().join("models/vehicle-det.onnx").display(),
            workspace_root().join("models/tire-seg.onnx").display(),
            onnxruntime.display(),
            self.zenoh_section("connect", &self.cameras[i]),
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

impl Rig {
    /// The aggregator of `config` started for run `name`, writing into
    /// `out`, once its journal is there; its log is
    /// `<dir>/<name>-aggregator.log`.
    pub fn start_aggregator(&self, name: &str, config: &Path, out: &Path) -> (KillOnDrop, PathBuf) {
        let log = self.dir.path().join(format!("{name}-aggregator.log"));
        let agg = self.spawn_aggregator(config, &log);
        until("the aggregator's journal", Duration::from_secs(60), || {
            out.join("journal.redb").is_file()
        });
        (agg, log)
    }

    /// A node per camera replaying its stream for run `name`, each with
    /// its log `<dir>/<name>-node-<camera>.log`.
    pub fn spawn_nodes(&self, name: &str) -> Vec<(KillOnDrop, PathBuf)> {
        (0..self.cameras.len())
            .map(|i| {
                let log = self
                    .dir
                    .path()
                    .join(format!("{name}-node-{}.log", self.cameras[i]));
                (self.spawn_node(i, &log), log)
            })
            .collect()
    }
}

/// Waits for every node of [`Rig::spawn_nodes`] to end, each successfully.
pub fn wait_nodes(name: &str, nodes: &mut [(KillOnDrop, PathBuf)]) {
    for (n, log) in nodes {
        let st = n.wait_exit(Duration::from_secs(600));
        assert!(st.success(), "{name}: node {st}\n{}", tail(log, 20));
    }
}

/// Stops the aggregator of [`Rig::start_aggregator`] (SIGTERM), which
/// must exit successfully.
pub fn stop_aggregator(name: &str, agg: &mut KillOnDrop, log: &Path) {
    agg.terminate();
    let st = agg.wait_exit(Duration::from_secs(30));
    assert!(st.success(), "{name}: aggregator {st}\n{}", tail(log, 20));
}

/// Waits until `done` holds, for at most `limit`.
pub fn until(what: &str, limit: Duration, done: impl Fn() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "waited {limit:?} for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `deckwatch-aggregator certs ARGS --dir DIR`, which must succeed.
pub fn certs(args: &[&str], dir: &Path) {
    let out = Command::new(workspace_binary("deckwatch-aggregator"))
        .arg("certs")
        .args(args)
        .arg("--dir")
        .arg(dir)
        .output()
        .expect("running deckwatch-aggregator certs");
    assert!(
        out.status.success(),
        "certs {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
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
