//! `deckwatch-sim`: render Table 5.1 scenarios into recorded camera streams
//! with exact ground truth, and write randomised training data.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use deckwatch_proto::{FirstRow, Sensor, Shutter};
use deckwatch_sim::bridge::{camera_mount, camera_name, CAMERA_COUNT, PAIR_X};
use deckwatch_sim::labels::{self, LabelJob};
use deckwatch_sim::record::{render_job, RenderJob};
use deckwatch_sim::render::Look;
use deckwatch_sim::scenario::Scenario;
use deckwatch_sim::scene::{DEFAULT_READOUT_MS, DEFAULT_SWAY_DEG};

#[derive(Parser)]
#[command(
    name = "deckwatch-sim",
    version,
    about = "The virtual test bridge: renders what the 16 shoulder cameras see of scripted truck traffic, with exact ground truth",
    long_about = "The virtual test bridge (thesis §4.2): a 122 m × 9.8 m deck with landmarks and 16 cameras.\n\n\
        `render` writes one recorded stream per camera (H.264 + index, the format a field node records) and the exact \
        ground truth of every tire's contact point. `labels` writes randomised training images with YOLO segmentation \
        labels. `list` shows the scenario presets (thesis Table 5.1) and the cameras.\n\n\
        Example: deckwatch-sim render --scenario t07 --cameras 4,6 --out out/t07"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the scenario presets (thesis Table 5.1) and the camera layout.
    List,
    /// Render a scenario into recorded streams and ground truth.
    Render {
        /// A preset (t01…t13, see `list`) or a scenario .toml file.
        #[arg(long, default_value = "t07")]
        scenario: String,
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// Cameras to render, e.g. `4,6` (default: all 16).
        #[arg(long, value_delimiter = ',')]
        cameras: Option<Vec<u32>>,
        /// Seed for sway, clocks and sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Peak wind sway of each camera in degrees (0 = rock steady).
        #[arg(long, default_value_t = DEFAULT_SWAY_DEG)]
        sway: f64,
        /// Image width in pixels.
        #[arg(long, default_value_t = 1280)]
        width: u32,
        /// Image height in pixels.
        #[arg(long, default_value_t = 720)]
        height: u32,
        /// Also write every Nth frame as PNG (0 = none).
        #[arg(long, default_value_t = 0)]
        png_every: u64,
        /// H.264 bit rate in bits per second.
        #[arg(long, default_value_t = 8_000_000)]
        bitrate: u32,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// `rolling`: each image row is exposed at its own time, one line
        /// period after the row before (CMOS sensors, the Pi cameras);
        /// `global`: every row at the frame's time.
        #[arg(long, default_value = "global", value_parser = parse_text::<Shutter>)]
        shutter: Shutter,
        /// A rolling shutter's readout, first row to one past the last (ms);
        /// the default is the Pi Camera Module 2's (IMX219) for 1280×720.
        #[arg(long, default_value_t = DEFAULT_READOUT_MS)]
        readout_ms: f64,
        /// Which row a rolling shutter reads first: `top` or `bottom`.
        #[arg(long, default_value = "top", value_parser = parse_text::<FirstRow>)]
        first_row: FirstRow,
    },
    /// Write randomised training images with YOLO segmentation labels.
    Labels {
        /// Output directory (created).
        #[arg(long)]
        out: PathBuf,
        /// Number of full-frame scenes.
        #[arg(long)]
        count: u64,
        /// Seed of the training domain (never shared with test renders).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Image width of the full frames.
        #[arg(long, default_value_t = 1280)]
        width: u32,
        /// Image height of the full frames.
        #[arg(long, default_value_t = 720)]
        height: u32,
        /// Every Nth scene goes to the validation split.
        #[arg(long, default_value_t = 10)]
        val_every: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
    },
}

fn bar(total: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(total);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} {msg} (eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    pb.set_prefix(what.to_string());
    pb
}

/// Parses a value by its text name (`text_enum!`).
fn parse_text<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse()
}

fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::List => {
            println!("Scenario presets (thesis Table 5.1):");
            for (name, desc) in Scenario::presets() {
                let s = Scenario::preset(name).context("preset")?;
                println!(
                    "  {name}  {desc:<70} {:>5} frames ({:.1} s)",
                    s.frame_count(),
                    s.duration()
                );
            }
            println!("\nCameras (5 m above the deck, pitched 30° down, 50° vertical FOV, 30 fps):");
            for x in PAIR_X {
                let ids: Vec<String> = (0..CAMERA_COUNT as u32)
                    .filter_map(camera_mount)
                    .filter(|m| m.position.x == x)
                    .map(|m| format!("{} ({}, yaw {:+}°)", camera_name(m.id), m.side, m.yaw_deg))
                    .collect();
                println!("  X = {x:>5.1} m: {}", ids.join("  "));
            }
            Ok(())
        }
        Command::Render {
            scenario,
            out,
            cameras,
            seed,
            sway,
            width,
            height,
            png_every,
            bitrate,
            threads: t,
            shutter,
            readout_ms,
            first_row,
        } => {
            let scenario = Scenario::resolve(&scenario)?;
            let cameras = cameras.unwrap_or_else(|| (0..CAMERA_COUNT as u32).collect());
            if let Some(bad) = cameras.iter().find(|&&c| camera_mount(c).is_none()) {
                bail!("--cameras: camera {bad} does not exist (0–15; see `deckwatch-sim list`)");
            }
            if !(sway.is_finite() && (0.0..=5.0).contains(&sway)) {
                bail!("--sway {sway}: must be between 0 and 5 degrees");
            }
            if width < 64
                || height < 64
                || width % 2 == 1
                || height % 2 == 1
                || width > 4096
                || height > 4096
            {
                bail!("--width/--height {width}x{height}: must be even and between 64 and 4096");
            }
            let sensor = match shutter {
                Shutter::Global => Sensor::GLOBAL,
                Shutter::Rolling => Sensor {
                    first_row,
                    ..Sensor::rolling(readout_ms)
                },
            };
            if let Err((_, e)) = sensor.check(height) {
                bail!("--readout-ms {readout_ms}: {e}");
            }
            let job = RenderJob {
                sensor,
                cameras: cameras.clone(),
                seed,
                sway_deg: sway,
                width,
                height,
                look: Look::default(),
                out: out.clone(),
                png_every,
                bitrate_bps: bitrate,
                threads: threads(t),
                scenario,
            };
            let frames = job.scenario.frame_count();
            eprintln!(
                "rendering {} ({}): {} frames × {} cameras at {width}x{height}",
                job.scenario.name,
                job.scenario.description,
                frames,
                cameras.len()
            );
            let pb = bar(frames * cameras.len() as u64, "render");
            let start = Instant::now();
            render_job(&job, &|| pb.inc(1))?;
            pb.finish_and_clear();
            eprintln!("done in {:.1} s", start.elapsed().as_secs_f64());
            println!("{}", out.display());
            for c in &cameras {
                println!("  {}", out.join(camera_name(*c)).display());
            }
            println!("  {}", out.join("truth.csv").display());
            Ok(())
        }
        Command::Labels {
            out,
            count,
            seed,
            width,
            height,
            val_every,
            threads: t,
        } => {
            if count == 0 {
                bail!("--count must be at least 1");
            }
            let job = LabelJob {
                out: out.clone(),
                count,
                seed,
                width,
                height,
                val_every: val_every.max(2),
                threads: threads(t),
            };
            let pb = bar(count, "labels");
            let stats = labels::write_labels(&job, &|| pb.inc(1))?;
            pb.finish_and_clear();
            println!("{}", out.display());
            println!(
                "  {}  ({} scenes, {} vehicles)",
                out.join("vehicles").display(),
                stats.scenes,
                stats.vehicles
            );
            println!(
                "  {}  ({} crops, {} tires)",
                out.join("tires").display(),
                stats.crops,
                stats.tires
            );
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
