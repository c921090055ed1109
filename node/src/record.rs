//! `deckwatch-node record`: the live camera written as a stream in the
//! project's format (`proto::stream`), H.264 with an IDR every second,
//! GPS-stamped.

use std::future::Future;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use deckwatch_proto::stream::{index_line, write_stream_metadata, ClockSource, INDEX_HEADER};
use deckwatch_proto::{CameraConfig, IndexRecord, StreamManifest};

use crate::capture::Capture;
use crate::clock::Clock;
use crate::config::NodeConfig;
use crate::daemon::{open_source, stamp, Source};

/// Records the live camera into a stream directory (`out`), for `duration`
/// or until `shutdown`. Frames are H.264-encoded as they come; the index
/// is appended and flushed every frame, so a recording cut by power loss
/// keeps every frame it indexed (`read_index_partial` reads it back).
pub async fn record(
    cfg: NodeConfig,
    out: PathBuf,
    duration: Option<Duration>,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<u64> {
    let (capture, camera) = open_source(&cfg, &Source::Live)?;
    let clock = Clock::start(&cfg.clock).context("starting the GPS clock")?;
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let bitrate = cfg.record.bitrate;
    let source = match cfg.clock.source {
        crate::clock::ClockSourceKind::Gpsd => ClockSource::GpsdPps,
        crate::clock::ClockSourceKind::System => ClockSource::System,
    };
    let worker = tokio::task::spawn_blocking(move || {
        record_frames(
            capture, &camera, &clock, &out, bitrate, source, duration, &s2,
        )
    });
    tokio::pin!(worker);
    tokio::select! {
        r = &mut worker => return r.context("recording")?,
        _ = shutdown => stop.store(true, Ordering::Relaxed),
    }
    worker.await.context("recording")?
}

/// The recording loop, also used by tests with a replayed stream as the
/// "camera".
#[allow(clippy::too_many_arguments)]
pub fn record_frames(
    mut capture: Box<dyn Capture>,
    camera: &CameraConfig,
    clock: &Clock,
    out: &Path,
    bitrate: u32,
    clock_source: ClockSource,
    duration: Option<Duration>,
    stop: &AtomicBool,
) -> Result<u64> {
    use openh264::encoder::{
        BitRate, Encoder, EncoderConfig, FrameRate, IntraFramePeriod, RateControlMode,
    };
    use openh264::formats::{RgbSliceU8, YUVBuffer};
    use openh264::OpenH264API;

    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (w, h, fps) = capture.format();
    let mut manifest = StreamManifest::new(w, h, fps, 0, clock_source);
    manifest.recorder = format!("deckwatch-node {} record", env!("CARGO_PKG_VERSION"));
    let video_path = out.join(&manifest.video);
    let mut video = std::io::BufWriter::new(
        std::fs::File::create(&video_path)
            .with_context(|| format!("creating {}", video_path.display()))?,
    );
    let index_path = out.join(&manifest.index);
    let mut index_file = std::fs::File::create(&index_path)
        .with_context(|| format!("creating {}", index_path.display()))?;
    writeln!(index_file, "{}", INDEX_HEADER.join(","))?;
    let cfg = EncoderConfig::new()
        .bitrate(BitRate::from_bps(bitrate))
        .max_frame_rate(FrameRate::from_hz(fps as f32))
        .rate_control_mode(RateControlMode::Bitrate)
        .skip_frames(false)
        .intra_frame_period(IntraFramePeriod::from_num_frames(
            fps.round().max(1.0) as u32
        ));
    let mut enc = Encoder::with_api_config(OpenH264API::from_source(), cfg)
        .map_err(|e| anyhow!("starting the H.264 encoder: {e}"))?;
    let mut yuv = YUVBuffer::new(w as usize, h as usize);
    let mut records: Vec<IndexRecord> = Vec::new();
    let start = Instant::now();
    while !stop.load(Ordering::Relaxed) && duration.is_none_or(|d| start.elapsed() < d) {
        let Some(mut f) = capture.next_frame()? else {
            break;
        };
        stamp(&mut f, Some(clock));
        let gps = f.stamp();
        yuv.read_rgb8(RgbSliceU8::new(&f.rgb, (w as usize, h as usize)));
        let bits = enc
            .encode(&yuv)
            .map_err(|e| anyhow!("frame {}: H.264 encoding: {e}", records.len()))?;
        bits.write(&mut video)?;
        video.flush()?;
        let capture_ns = match records.last() {
            // The index needs strictly increasing capture times.
            Some(p) if f.capture_ns <= p.capture_ns => p.capture_ns + 1,
            _ => f.capture_ns,
        };
        let r = IndexRecord {
            frame: records.len() as u64,
            capture_ns,
            gps_ns: gps.gps_ns,
            sync: gps.sync,
            gps_sigma_ns: gps.sigma_ns,
        };
        writeln!(index_file, "{}", index_line(&r))?;
        index_file.flush()?;
        records.push(r);
    }
    video.flush()?;
    manifest.frame_count = records.len() as u64;
    write_stream_metadata(out, &manifest, camera, &records)?;
    tracing::info!(frames = records.len(), out = %out.display(), "recorded");
    Ok(records.len() as u64)
}
