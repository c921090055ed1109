//! Renders a scenario into recorded streams: one directory per camera in
//! the format of `deckwatch_proto::stream`, plus ground truth.
//!
//! ```text
//! OUT/
//!   scenario.toml              what was rendered: scenario, seed, sway, size
//!   truth.csv                  long table on the scenario clock (30 Hz)
//!   truth12_v<N>.csv           thesis 12-column table per tri-axle vehicle
//!   cam04/                     a recorded stream (manifest, camera.toml,
//!     ...                      video.h264, video.pts, index.csv)
//!     truth_pixels.csv         the truth as this camera saw it
//!     preview_000000.png       with --png-every
//! ```

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use anyhow::{Context, Result};
use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, IntraFramePeriod, QpRange, RateControlMode,
};
use openh264::formats::{RgbSliceU8, YUVBuffer};
use openh264::OpenH264API;

use deckwatch_proto::stream::{
    write_stream_metadata, ClockSource, IndexRecord, StreamManifest, SyncState,
};
use deckwatch_proto::truth::{twelve_from_long, write_pixel_truth, write_truth, write_twelve};
use deckwatch_proto::{PixelTruthRecord, Sensor, TruthRecord, VehicleClass};

use crate::bridge::CAMERA_FPS;
use crate::camera::CameraPose;
use crate::render::{Image, Look, Renderer};
use crate::scenario::Scenario;
use crate::scene::{instances, truth, vehicles_at, Rig};
use crate::vehicle::contact_points;

/// What to render.
#[derive(Debug, Clone)]
pub struct RenderJob {
    pub scenario: Scenario,
    pub cameras: Vec<u32>,
    pub seed: u64,
    pub sway_deg: f64,
    pub width: u32,
    pub height: u32,
    pub look: Look,
    pub out: PathBuf,
    /// Write every Nth frame as PNG beside the stream (0 = none).
    pub png_every: u64,
    pub bitrate_bps: u32,
    /// Worker threads (cameras render in parallel).
    pub threads: usize,
    /// Every camera's row timing (written into its `camera.toml`).
    pub sensor: Sensor,
}

/// A rolling shutter is rendered in bands of rows exposed within this
/// long (ns) of each other, each band from the scene at its middle row's
/// time: at 80 km/h a vehicle moves at most ±1.1 mm from where its row's
/// own time has it.
pub const ROLLING_BAND_NS: f64 = 100_000.0;

/// Rows per band of a rolling-shutter render ([`ROLLING_BAND_NS`]).
pub fn band_rows(rig: &Rig) -> usize {
    let period = rig.sensor.line_period_ns(rig.model.height);
    if period <= 0.0 {
        rig.model.height as usize
    } else {
        ((ROLLING_BAND_NS / period).floor() as usize).max(1)
    }
}

/// A contact point counts as visible when the rendered depth at its pixel
/// is at most this much nearer than the point (the tire's own face, or the
/// deck beside it, is within a few centimetres).
pub const VISIBLE_DEPTH_TOLERANCE_M: f64 = 0.10;

/// H.264 settings shared by every stream the simulator writes: no B-frames,
/// an intra frame every second, quality rate control held to QP 10–16
/// (about 40 dB PSNR against the render, sensor noise and 4:2:0 chroma
/// included; about 5 Mbit/s for `t07`), never skipping a frame, and
/// single-threaded so that the bytes are deterministic. (OpenH264 warns that
/// it cannot hold a bit rate without skipping frames: that is intended.)
pub fn encoder(bitrate_bps: u32) -> Result<Encoder> {
    let cfg = EncoderConfig::new()
        .bitrate(BitRate::from_bps(bitrate_bps))
        .max_frame_rate(FrameRate::from_hz(CAMERA_FPS as f32))
        .rate_control_mode(RateControlMode::Quality)
        .qp(QpRange::new(10, 16))
        .skip_frames(false)
        .intra_frame_period(IntraFramePeriod::from_num_frames(30))
        .num_threads(1);
    Encoder::with_api_config(OpenH264API::from_source(), cfg).context("starting the H.264 encoder")
}

/// Exact pixel truth of every tire of the vehicles in view, judged against
/// the rendered depth buffer, for the frame whose first row was exposed at
/// scenario time `t`. Under a rolling shutter each contact point is taken
/// when its own row was exposed ([`contact_at_its_row`]), and its record's
/// time is that row's.
pub fn pixel_truth(
    rig: &Rig,
    frame: u64,
    t: f64,
    scenario_motions: &[crate::scenario::Motion],
    image: &Image,
) -> Vec<PixelTruthRecord> {
    let mut out = Vec::new();
    for (i, vp) in vehicles_at(scenario_motions, t) {
        let spec = &scenario_motions[i].spec;
        for (j, c) in contact_points(spec, &vp).into_iter().enumerate() {
            let seen = contact_at_its_row(rig, &scenario_motions[i], j, t).unwrap_or(Seen {
                point: c.point,
                offset_s: 0.0,
                pixel: None,
                depth: 0.0,
            });
            let (px, depth) = (seen.pixel, seen.depth);
            let visible = px.is_some_and(|(u, v)| {
                depth > 0.0 && rig.model.contains(u, v) && {
                    let (iu, iv) = (u.round().max(0.0) as usize, v.round().max(0.0) as usize);
                    let p = iv.min(image.height - 1) * image.width + iu.min(image.width - 1);
                    f64::from(image.depth[p]) >= depth - VISIBLE_DEPTH_TOLERANCE_M
                }
            });
            let offset_ns = (seen.offset_s * 1e9).round() as i64;
            out.push(PixelTruthRecord {
                truth: TruthRecord {
                    frame,
                    time_ns: rig.gps_ns(frame) + offset_ns,
                    vehicle: i as u32 + 1,
                    class: spec.class,
                    axle: c.axle,
                    side: c.side,
                    x: seen.point.x,
                    y: seen.point.y,
                },
                u: px.map(|p| p.0),
                v: px.map(|p| p.1),
                depth_m: depth,
                visible,
            });
        }
    }
    out
}

/// A contact point as the camera saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen {
    /// Where it was on the deck when its row was exposed.
    pub point: crate::math::Vec3,
    /// When, after the frame's first row (s).
    pub offset_s: f64,
    pub pixel: Option<(f64, f64)>,
    /// Along the optical axis, m.
    pub depth: f64,
}

/// Contact point `j` of vehicle `motion` as the frame whose first row was
/// exposed at `t` shows it: at the time `t + offset(v)` of the row `v` it
/// appears on, a fixed point found by iteration (it moves a tiny fraction
/// of a row per row); at `t` under a global shutter. `None` when the
/// vehicle is not on the scene at that time.
pub fn contact_at_its_row(
    rig: &Rig,
    motion: &crate::scenario::Motion,
    j: usize,
    t: f64,
) -> Option<Seen> {
    let mut offset = 0.0;
    let mut seen = None;
    for _ in 0..CONTACT_ROW_ITERATIONS {
        let at = t + offset;
        let c = *contact_points(&motion.spec, &motion.pose(at)?).get(j)?;
        let (px, depth) = rig.pixel(&rig.pose_at(at), c.point);
        seen = Some(Seen {
            point: c.point,
            offset_s: offset,
            pixel: px,
            depth,
        });
        let next = px.map_or(0.0, |(_, v)| rig.row_offset_s(v));
        if next == offset {
            break;
        }
        offset = next;
    }
    seen
}

/// Iterations of [`contact_at_its_row`]: each shrinks the error by the
/// row speed of the point times the line period (below 1 %).
const CONTACT_ROW_ITERATIONS: usize = 6;

/// Renders frame `k` of a camera: returns the renderer's image. Under a
/// rolling shutter each band of [`band_rows`] rows shows the scene at its
/// own time.
pub fn render_frame<'r>(
    renderer: &'r mut Renderer,
    rig: &Rig,
    motions: &[crate::scenario::Motion],
    look: &Look,
    seed: u64,
    k: u64,
) -> &'r Image {
    let t = rig.frame_time(k);
    let noise_seed = seed ^ (u64::from(rig.mount.id) << 40) ^ k;
    if rig.sensor.is_global() {
        let pose = CameraPose::from_pose(&rig.pose_at(t));
        let present = vehicles_at(motions, t);
        let inst = instances(motions, &present);
        return renderer.render(&pose, &inst, look, noise_seed);
    }
    renderer.render_rolling(look, noise_seed, band_rows(rig), |row| {
        let at = t + rig.row_offset_s(row);
        let present = vehicles_at(motions, at);
        let inst = instances(motions, &present);
        let pose = CameraPose::from_pose(&rig.pose_at(at));
        (pose, present.iter().map(|p| p.0).zip(inst).collect())
    })
}

/// Writes an RGB image as PNG.
pub fn write_png(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<()> {
    let file = fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .with_context(|| format!("writing {}", path.display()))?;
    w.write_image_data(rgb)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Renders one camera's stream into `dir`. `progress` is called after each
/// frame.
pub fn render_camera(
    job: &RenderJob,
    camera: u32,
    dir: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<()> {
    let rig = Rig::new(camera, job.seed, job.sway_deg, job.width, job.height)
        .with_context(|| format!("camera {camera} does not exist (0–15)"))?
        .with_sensor(job.sensor);
    fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let motions = job.scenario.motions();
    let n = job.scenario.frame_count();
    let mut renderer = Renderer::new(rig.model);
    let mut enc = encoder(job.bitrate_bps)?;
    let mut manifest = StreamManifest::new(job.width, job.height, CAMERA_FPS, n, ClockSource::Sim);
    manifest.recorder = format!(
        "deckwatch-sim {} scenario {} seed {} sway {}°",
        env!("CARGO_PKG_VERSION"),
        job.scenario.name,
        job.seed,
        job.sway_deg
    );
    let video_path = dir.join(&manifest.video);
    let mut video = BufWriter::new(
        fs::File::create(&video_path)
            .with_context(|| format!("creating {}", video_path.display()))?,
    );
    let (w, h) = (job.width as usize, job.height as usize);
    let mut yuv = YUVBuffer::new(w, h);
    let mut index = Vec::with_capacity(n as usize);
    let mut pixels = Vec::new();
    for k in 0..n {
        let image = render_frame(&mut renderer, &rig, &motions, &job.look, job.seed, k);
        pixels.extend(pixel_truth(&rig, k, rig.frame_time(k), &motions, image));
        if job.png_every > 0 && k % job.png_every == 0 {
            write_png(&dir.join(format!("preview_{k:06}.png")), w, h, &image.rgb)?;
        }
        yuv.read_rgb8(RgbSliceU8::new(&image.rgb, (w, h)));
        let bits = enc
            .encode(&yuv)
            .with_context(|| format!("encoding frame {k} of {}", rig.name()))?;
        bits.write(&mut video)
            .with_context(|| format!("writing {}", video_path.display()))?;
        index.push(IndexRecord {
            frame: k,
            capture_ns: rig.capture_ns(k),
            gps_ns: rig.gps_ns(k),
            sync: SyncState::Locked,
            gps_sigma_ns: 0,
        });
        progress();
    }
    video
        .flush()
        .with_context(|| format!("writing {}", video_path.display()))?;
    write_stream_metadata(dir, &manifest, &rig.camera_config(), &index)?;
    write_pixel_truth(&dir.join("truth_pixels.csv"), &pixels)?;
    Ok(())
}

/// The file written beside the streams that records what was rendered.
fn job_summary(job: &RenderJob) -> String {
    let cams: Vec<String> = job.cameras.iter().map(u32::to_string).collect();
    let mut s = String::new();
    s.push_str(
        "# written by deckwatch-sim render; the same values reproduce these files byte for byte\n",
    );
    s.push_str(&format!("scenario = \"{}\"\n", job.scenario.name));
    s.push_str(&format!(
        "description = \"{}\"\n",
        job.scenario.description.replace('"', "'")
    ));
    s.push_str(&format!(
        "seed = {}\nsway_deg = {}\n",
        job.seed, job.sway_deg
    ));
    s.push_str(&format!(
        "width = {}\nheight = {}\nfps = {CAMERA_FPS}\n",
        job.width, job.height
    ));
    s.push_str(&format!(
        "frames = {}\ncameras = [{}]\n",
        job.scenario.frame_count(),
        cams.join(", ")
    ));
    s.push_str(&format!("gps_epoch_ns = {}\n", crate::scene::GPS_EPOCH_NS));
    if !job.sensor.is_global() {
        s.push_str(&format!(
            "# every camera's row timing (its camera.toml [sensor])\nshutter = \"{}\"\nreadout_ms = {}\nfirst_row = \"{}\"\n",
            job.sensor.shutter,
            job.sensor.readout_ns(job.height) * 1e-6,
            job.sensor.first_row
        ));
    }
    if let Some(side) = job.look.sun_side() {
        s.push_str(&format!(
            "# the deck side the sun shines from: the nodes' [tires] sun_side\nsun_side = \"{side}\"\n"
        ));
    }
    s
}

/// Renders every requested camera (in parallel) and writes the truth.
/// `on_frame` is called after every rendered frame of any camera.
pub fn render_job(job: &RenderJob, on_frame: &(dyn Fn() + Sync)) -> Result<()> {
    fs::create_dir_all(&job.out).with_context(|| format!("creating {}", job.out.display()))?;
    fs::write(job.out.join("scenario.toml"), job_summary(job))
        .with_context(|| format!("writing {}", job.out.join("scenario.toml").display()))?;
    let records = truth(&job.scenario);
    write_truth(&job.out.join("truth.csv"), &records)?;
    for (i, m) in job.scenario.motions().iter().enumerate() {
        if m.spec.class == VehicleClass::DumpTruck {
            let v = i as u32 + 1;
            let rows = twelve_from_long(&records, v, job.scenario.frame_count());
            write_twelve(&job.out.join(format!("truth12_v{v}.csv")), &rows)?;
        }
    }
    let next = AtomicU64::new(0);
    let first_error: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..job.threads.max(1).min(job.cameras.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst) as usize;
                let Some(&cam) = job.cameras.get(i) else {
                    break;
                };
                if first_error.lock().map(|e| e.is_some()).unwrap_or(true) {
                    break;
                }
                let dir = job.out.join(crate::bridge::camera_name(cam));
                if let Err(e) = render_camera(job, cam, &dir, on_frame) {
                    if let Ok(mut slot) = first_error.lock() {
                        slot.get_or_insert(e);
                    }
                }
            });
        }
    });
    match first_error.into_inner() {
        Ok(Some(e)) => Err(e),
        Ok(None) => Ok(()),
        Err(_) => anyhow::bail!("a render worker panicked"),
    }
}
