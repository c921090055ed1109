//! What the workspace's integration tests and benches share: running the
//! binaries as processes, loopback ports, and scenarios rendered to disk.
//! Every helper panics, with a message naming what failed, where a test
//! would otherwise unwrap: a failure is the test's failure.
//!
//! - [`workspace_root`]: the repository's root directory.
//! - [`workspace_binary`]: the path of a binary of this build, after building
//!   the workspace once per process the way `cargo test --workspace` does.
//! - [`ort_library`]: `$DECKWATCH_ORT_LIB`, else the ONNX Runtime that
//!   `deploy/install-deps.sh` puts in `.deps/onnxruntime/`.
//! - [`free_port`]: a TCP port on 127.0.0.1 that was free a moment ago.
//! - [`zenoh_loopback`]: the `insert_json5` settings of a Zenoh peer that
//!   listens on, or connects to, a loopback port, multicast scouting off.
//! - [`run_ok`]: runs a command to its end; panics with its stderr unless it
//!   exits 0.
//! - [`run_exit`]: the same, for a command that must exit with a given code.
//! - [`KillOnDrop`]: a spawned process, killed and reaped when dropped (a
//!   failed test leaves no process behind); waits with a deadline, sends
//!   SIGTERM.
//! - [`render_stream`]: one camera of a preset rendered as a recorded stream
//!   into a directory, as the node replays it.
//! - [`render_scenario`]: a preset on several cameras with its truth tables,
//!   as `deckwatch-sim render` writes it.
//! - [`messages`]: scripted camera messages of trucks, without rendering.

pub mod messages;

use std::ffi::OsStr;
use std::ops::{Deref, DerefMut};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output};
use std::time::{Duration, Instant};

use deckwatch_sim::record::{render_camera, render_job, RenderJob};
use deckwatch_sim::render::Look;
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::DEFAULT_SWAY_DEG;

/// The repository's root: the directory above this crate's.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("testkit/ has a parent directory")
        .to_path_buf()
}

/// The binary `name` of this build of the workspace, beside the running
/// test's own directory (`target/<profile>/`). The workspace is built (or
/// found up to date) once per process the way `cargo test --workspace`
/// builds it: `cargo test -p <one package>` alone would not rebuild the
/// binaries, and any other build (one package, `--bins` alone) would unify
/// features differently and rebuild Zenoh.
pub fn workspace_binary(name: &str) -> PathBuf {
    static BUILD: std::sync::Once = std::sync::Once::new();
    let exe = std::env::current_exe().expect("the test's own path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test binary lies in target/<profile>/deps/");
    BUILD.call_once(|| {
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["test", "--workspace", "--no-run", "--locked"]);
        // What cargo sets for this test process, not set where `cargo
        // test` was typed: build scripts that watch them (ring's does)
        // would otherwise see them change and rebuild half the workspace.
        for (key, _) in std::env::vars_os() {
            let k = key.to_string_lossy();
            if k == "OUT_DIR"
                || [
                    "CARGO_PKG_",
                    "CARGO_MANIFEST_",
                    "CARGO_CRATE_",
                    "CARGO_BIN_",
                    "CARGO_PRIMARY_",
                    "CARGO_TARGET_TMPDIR",
                ]
                .iter()
                .any(|p| k.starts_with(p))
            {
                cmd.env_remove(&key);
            }
        }
        if dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        let st = cmd
            .current_dir(workspace_root())
            .status()
            .expect("cargo runs");
        assert!(st.success(), "building the workspace");
    });
    let bin = dir.join(name);
    assert!(bin.is_file(), "{} missing", bin.display());
    bin
}

/// `$DECKWATCH_ORT_LIB`, by default the library `deploy/install-deps.sh`
/// puts in `.deps/onnxruntime/`.
pub fn ort_library() -> PathBuf {
    std::env::var_os("DECKWATCH_ORT_LIB").map_or_else(
        || workspace_root().join(".deps/onnxruntime/libonnxruntime.so.1.31.1"),
        PathBuf::from,
    )
}

/// A free TCP port on 127.0.0.1 (bound and released; good enough for a
/// test that binds it right away).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a loopback port")
        .port()
}

/// Which side of a loopback Zenoh link a session is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Link {
    Listen,
    Connect,
}

/// The settings of a Zenoh peer that listens on (or connects to)
/// `tcp/127.0.0.1:port`, multicast scouting off, as `(key, JSON5 value)`
/// pairs for `zenoh::Config::insert_json5` on a default config. Pairs, not
/// a config: this crate does not depend on Zenoh.
pub fn zenoh_loopback(link: Link, port: u16) -> [(&'static str, String); 3] {
    let endpoints = match link {
        Link::Listen => "listen/endpoints",
        Link::Connect => "connect/endpoints",
    };
    [
        ("mode", "\"peer\"".to_string()),
        (endpoints, format!("[\"tcp/127.0.0.1:{port}\"]")),
        ("scouting/multicast/enabled", "false".to_string()),
    ]
}

/// Runs `cmd` to its end and returns what it wrote; panics, showing the
/// command and its stderr, if it cannot start or does not exit 0.
pub fn run_ok(cmd: &mut Command) -> Output {
    run_exit(cmd, 0)
}

/// Runs `cmd` to its end and returns what it wrote; panics, showing the
/// command and its stderr, if it cannot start or exits other than `code`.
pub fn run_exit(cmd: &mut Command, code: i32) -> Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{cmd:?} did not start: {e}"));
    assert_eq!(
        out.status.code(),
        Some(code),
        "{cmd:?}: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A child process that is killed and reaped when this is dropped, so a
/// test that fails before the process exits leaves none behind. Derefs to
/// the [`Child`] (its pipes, its id).
pub struct KillOnDrop {
    child: Child,
    name: String,
}

impl KillOnDrop {
    /// Spawns `cmd`; panics, naming the program, if it cannot start.
    pub fn spawn(cmd: &mut Command) -> Self {
        let name = Path::new(cmd.get_program())
            .file_name()
            .unwrap_or(OsStr::new("process"))
            .to_string_lossy()
            .into_owned();
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("{cmd:?} did not start: {e}"));
        Self { child, name }
    }

    /// Waits for the process to exit, polling every 50 ms; panics if it has
    /// not within `limit`.
    pub fn wait_exit(&mut self, limit: Duration) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().expect("the child's status") {
                return s;
            }
            assert!(
                start.elapsed() < limit,
                "{} did not exit within {limit:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Sends SIGTERM (through `kill`: this workspace has no unsafe code) and
    /// returns at once; panics if `kill` fails.
    pub fn terminate(&self) {
        let st = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .expect("kill runs");
        assert!(st.success(), "kill -TERM {}: {st}", self.name);
    }
}

impl Deref for KillOnDrop {
    type Target = Child;

    fn deref(&self) -> &Child {
        &self.child
    }
}

impl DerefMut for KillOnDrop {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.child
    }
}

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The job `deckwatch-sim render` runs with its defaults: seed 1, default
/// sway, 1280×720, the default look, 8 Mbit/s, no PNGs. `scenario`: a
/// preset's name or a scenario file.
pub fn default_job(scenario: &str, cameras: Vec<u32>, out: &Path, threads: usize) -> RenderJob {
    RenderJob {
        scenario: Scenario::resolve(scenario).unwrap_or_else(|e| panic!("{scenario:?}: {e}")),
        cameras,
        seed: 1,
        sway_deg: DEFAULT_SWAY_DEG,
        width: 1280,
        height: 720,
        look: Look::default(),
        out: out.to_path_buf(),
        png_every: 0,
        bitrate_bps: 8_000_000,
        threads,
        sensor: deckwatch_proto::Sensor::GLOBAL,
    }
}

/// Renders camera `camera` of preset `scenario` as a recorded stream
/// (video, index, camera config) directly into `dir`; no truth tables.
pub fn render_stream(scenario: &str, camera: u32, dir: &Path) {
    let job = default_job(scenario, vec![camera], dir, 1);
    render_camera(&job, camera, dir, &|| {})
        .unwrap_or_else(|e| panic!("rendering {scenario} camera {camera}: {e:#}"));
}

/// Renders `scenario` (a preset, or a scenario file) on `cameras` into `out` as `deckwatch-sim
/// render` does: `truth.csv` (and the 12-column tables) in `out`, each
/// camera's stream in `out/camNN/`; two cameras at a time.
pub fn render_scenario(scenario: &str, cameras: &[u32], out: &Path) {
    render_scenario_with(scenario, cameras, out, deckwatch_proto::Sensor::GLOBAL);
}

/// [`render_scenario`] with every camera's row timing `sensor`.
pub fn render_scenario_with(
    scenario: &str,
    cameras: &[u32],
    out: &Path,
    sensor: deckwatch_proto::Sensor,
) {
    let job = RenderJob {
        sensor,
        ..default_job(scenario, cameras.to_vec(), out, 2)
    };
    render_job(&job, &|| {})
        .unwrap_or_else(|e| panic!("rendering {scenario} on {cameras:?}: {e:#}"));
}
