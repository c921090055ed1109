//! The daemon: capture → clock → pipeline → Zenoh, as threads around the
//! pure pipeline, and `record`.
//!
//! [`run`] is what `deckwatch-node run` and `replay` call: it loads the
//! models, opens the capture and Zenoh, tells systemd it is ready, and then
//! runs three threads — capture (frames decoded or grabbed, stamped with
//! GPS time, mapped by the pipeline's [`DeckStage`], into the
//! [`FrameQueue`]), detection (the pipeline's [`Detection`]: the vehicle
//! model and Deep SORT, into a one-frame queue) and processing (the
//! pipeline's [`TireWork`]: the tires, then the [`Outbox`]), so that the
//! two models run side by side on consecutive frames — until the stream
//! ends or `shutdown` resolves. On shutdown capture stops, the queues are
//! drained, the last messages are sent and the Zenoh session is closed,
//! all within [`STOP_TIMEOUT`] (the daemon then exits without a thread
//! that has not ended, with an error naming it); the processing loop pings
//! the systemd watchdog. A thread ending closes the queues it reads and
//! writes: when processing ends (a failure, such as no subscriber within
//! `wait_for_subscriber_s`), detection and capture stop within
//! [`CAPTURE_STOP`] and `run` returns processing's error; when capture
//! ends, detection and processing drain the queues. Frames the source
//! skipped or lacked are counted in the [`RunReport`]. `record` (the
//! [`crate::record`] module) writes a stream from the live camera.

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use deckwatch_proto::message::{
    status_key, tires_key, MappingInfo, StageTimings, StatusMessage, TiresMessage,
};
use deckwatch_proto::service::{notify, NotifyState};
use deckwatch_proto::{CameraConfig, SyncState};

use crate::capture::queue::{FrameQueue, Policy};
use crate::capture::replay::Replay;
use crate::capture::Capture;
use crate::clock::gpsd::now_ns;
use crate::clock::Clock;
use crate::config::{CaptureSection, NodeConfig};
use crate::detect::onnx::{Runtime, YoloModel};
use crate::detect::yolo::Task;
use crate::frame::Frame;
use crate::pipeline::{DeckStage, Detected, Detection, Mapped, Pipeline, TireWork};
use crate::publish::{Acks, Hold, Outbox};
use crate::spool::Spool;
use deckwatch_proto::transport::zenoh_config;

/// How a replay is paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// At the recorded capture times.
    Realtime,
    /// As fast as processing goes.
    Fast,
}

/// What the daemon reads frames from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// The live camera of `[capture]`.
    Live,
    /// A recorded stream.
    Replay { stream: PathBuf, pace: Pace },
}

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunReport {
    pub frames_in: u64,
    pub frames_out: u64,
    pub frames_dropped: u64,
    /// Frames the source skipped: they could not be decoded or read.
    pub frames_skipped: u64,
    /// Frames of a recording's index beyond the end of its video.
    pub frames_missing: u64,
    pub frames_static: u64,
    pub messages_sent: u64,
    pub publish_dropped: u64,
    /// Wall time from the first frame to the last message.
    pub seconds: f64,
}

/// The two models, loaded with the configured runtime.
pub fn load_models(cfg: &NodeConfig) -> Result<(YoloModel, YoloModel)> {
    let rt = Runtime::load(&cfg.models.onnxruntime)
        .with_context(|| format!("{}: `models.onnxruntime`", cfg.source.display()))?;
    let t = cfg.models.intra_threads;
    let v = YoloModel::load(rt, &cfg.models.vehicle, Task::Detect, t)
        .with_context(|| format!("{}: `models.vehicle`", cfg.source.display()))?;
    let tire = YoloModel::load(rt, &cfg.models.tire, Task::Segment, t)
        .with_context(|| format!("{}: `models.tire`", cfg.source.display()))?;
    Ok((v, tire))
}

/// Opens the source; returns it with the camera config to use.
pub(crate) fn open_source(
    cfg: &NodeConfig,
    source: &Source,
) -> Result<(Box<dyn Capture>, CameraConfig)> {
    let node_camera = cfg.camera();
    match source {
        Source::Replay { stream, .. } => {
            let (r, cam) = Replay::open(stream, node_camera)?;
            cfg.check_camera(&cam, stream)?;
            tracing::info!(stream = %stream.display(), frames = r.frame_count(), "replaying");
            Ok((Box::new(r), cam))
        }
        Source::Live => {
            let cam = node_camera.cloned().ok_or_else(|| {
                anyhow!(
                    "{}: `node.camera_config` is required with a live camera",
                    cfg.source.display()
                )
            })?;
            let capture = open_live(cfg, &cam)?;
            let (sensor, note) = crate::capture::timing::sensor_timing(
                cam.sensor,
                capture.line_period_ns(),
                cam.height,
            );
            if let Some(note) = note {
                tracing::info!(camera = %cam.camera, "{note}");
            }
            Ok((capture, CameraConfig { sensor, ..cam }))
        }
    }
}

fn open_live(cfg: &NodeConfig, cam: &CameraConfig) -> Result<Box<dyn Capture>> {
    match &cfg.capture {
        #[cfg(feature = "v4l2")]
        CaptureSection::V4l2 { device } => Ok(Box::new(crate::capture::v4l2::V4l2::open(
            device, cam.width, cam.height, cam.fps, cam.sensor,
        )?)),
        #[cfg(not(feature = "v4l2"))]
        CaptureSection::V4l2 { device } => {
            let _ = cam;
            anyhow::bail!(
                "capture.kind = \"v4l2\" ({}): this build has no V4L2 back-end (cargo feature `v4l2`)",
                device.display()
            )
        }
        #[cfg(feature = "libcamera")]
        CaptureSection::Libcamera(options) => Ok(Box::new(
            crate::capture::libcamera::Libcamera::open(options, cam.width, cam.height, cam.fps)?,
        )),
        #[cfg(not(feature = "libcamera"))]
        CaptureSection::Libcamera(_) => {
            let _ = cam;
            anyhow::bail!(
                "{}: capture.kind = \"libcamera\": this build has no libcamera back-end (cargo feature `libcamera`: libcamera >= 0.4, e.g. the Pi build of deploy/pi.sh); use kind = \"v4l2\" here",
                cfg.source.display()
            )
        }
    }
}

/// Counters shared by the threads, and the status/summary builder.
#[derive(Default)]
struct Counters {
    frames_in: AtomicU64,
    frames_skipped: AtomicU64,
    frames_missing: AtomicU64,
    stop: AtomicBool,
}

impl Counters {
    fn losses(&self, capture: &dyn Capture) {
        let l = capture.losses();
        self.frames_skipped.store(l.skipped, Ordering::Relaxed);
        self.frames_missing.store(l.missing, Ordering::Relaxed);
    }
}

/// How long a stop request (SIGTERM) leaves the threads to drain the
/// queue, send the last messages and end; then the daemon exits without
/// them, with an error. Well under the units' `TimeoutStopSec` (20 s), so
/// that systemd never has to kill the node.
pub const STOP_TIMEOUT: Duration = Duration::from_secs(10);

/// How long capture may take to notice that processing has ended (its next
/// push into the closed queue fails, a paced wait ends at once).
pub const CAPTURE_STOP: Duration = Duration::from_secs(1);

/// How long closing the Zenoh session may take at the end.
const SESSION_CLOSE: Duration = Duration::from_millis(500);

/// Moves `deadline` to `after` from now, unless it is sooner already.
fn tighten(deadline: &mut Option<(Instant, String)>, after: Duration, since: &str) {
    let at = Instant::now() + after;
    if deadline.as_ref().is_none_or(|(d, _)| at < *d) {
        *deadline = Some((at, format!("{} s of {since}", after.as_secs_f64())));
    }
}

/// The result of `thread` if it has ended (taking it), `None` while it runs.
fn finished<T>(
    thread: &mut Option<std::thread::JoinHandle<Result<T>>>,
    name: &str,
) -> Option<Result<T>> {
    if !thread.as_ref()?.is_finished() {
        return None;
    }
    let h = thread.take()?;
    Some(
        h.join()
            .unwrap_or_else(|_| Err(anyhow!("the {name} thread panicked"))),
    )
}

struct Period {
    start: Instant,
    frames_in: u64,
    frames_out: u64,
    timings: StageTimings,
    timed: u64,
}

impl Period {
    fn new(frames_in: u64, frames_out: u64) -> Self {
        Self {
            start: Instant::now(),
            frames_in,
            frames_out,
            timings: StageTimings::default(),
            timed: 0,
        }
    }

    fn add(&mut self, t: &StageTimings) {
        let s = &mut self.timings;
        s.mapping += t.mapping;
        s.preprocess += t.preprocess;
        s.vehicle_model += t.vehicle_model;
        s.nms += t.nms;
        s.tracking += t.tracking;
        s.tire_model += t.tire_model;
        s.masks += t.masks;
        s.contact += t.contact;
        s.world += t.world;
        self.timed += 1;
    }

    fn mean(&self) -> StageTimings {
        let n = self.timed.max(1) as f64;
        let t = &self.timings;
        StageTimings {
            mapping: t.mapping / n,
            preprocess: t.preprocess / n,
            vehicle_model: t.vehicle_model / n,
            nms: t.nms / n,
            tracking: t.tracking / n,
            tire_model: t.tire_model / n,
            masks: t.masks / n,
            contact: t.contact / n,
            world: t.world / n,
        }
    }
}

/// Runs the node on `source` until it ends or `shutdown` resolves.
pub async fn run(
    cfg: NodeConfig,
    source: Source,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<RunReport> {
    let mode = match source {
        Source::Live => "live",
        Source::Replay { .. } => "replay",
    };
    let (capture, camera) = open_source(&cfg, &source)?;
    let cfg2 = cfg.clone();
    let (vehicles, tires) = tokio::task::spawn_blocking(move || load_models(&cfg2))
        .await
        .context("loading the models")??;
    let params = cfg.pipeline_params(&vehicles.layout().classes)?;
    // Phase 1 runs in the capture thread (it must see every frame, also
    // those a live queue drops), phase 2 (vehicles) in the detection
    // thread, phases 3–4 (tires, publishing) in the processing thread: with
    // a truck in view the two models run side by side on different frames.
    let (deck, perception) = Pipeline::new(camera.clone(), vehicles, tires, params).into_stages();
    let (detection, tire_work) = perception.into_parts();
    tracing::info!(
        vehicle = %cfg.models.vehicle.display(),
        tire = %cfg.models.tire.display(),
        "models loaded"
    );

    let clock = match source {
        Source::Live => Some(Clock::start(&cfg.clock).context("starting the GPS clock")?),
        Source::Replay { .. } => None,
    };

    let zc = zenoh_config(&cfg.zenoh)?;
    let session = zenoh::open(zc)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let (bridge, cam_id) = (cfg.node.bridge.clone(), cfg.node.camera.clone());
    let hold = match source {
        Source::Replay { .. } => Hold::Replay {
            first_wait: Duration::from_secs_f64(cfg.publish.wait_for_subscriber_s),
        },
        Source::Live => Hold::Live {
            n: cfg.publish.backlog,
        },
    };
    let acks = Acks::subscribe(
        &session,
        &bridge,
        &cam_id,
        Duration::from_secs_f64(cfg.publish.resend_after_s),
    )?;
    let mut outbox = Outbox::declare(&session, &tires_key(&bridge, &cam_id), hold, Some(acks))?;
    if let (Source::Live, Some(dir)) = (&source, &cfg.publish.spool) {
        let (spool, held) = Spool::open(dir, &cam_id)?;
        outbox = outbox.with_spool(spool, held, Duration::from_secs_f64(cfg.publish.max_age_s));
    }
    let status = Outbox::declare(
        &session,
        &status_key(&bridge, &cam_id),
        Hold::Live { n: 1 },
        None,
    )?;
    notify(&[NotifyState::Ready]);
    tracing::info!(key = %tires_key(&bridge, &cam_id), mode, "ready");

    let live = capture.live();
    let queue = Arc::new(FrameQueue::new(
        cfg.queue.capacity,
        if live {
            Policy::NewestWins
        } else {
            Policy::Block
        },
    ));
    // Between detection and tires: one frame, waited for (a live queue's
    // drops happen before detection, where they are counted).
    let detected = Arc::new(FrameQueue::new(1, Policy::Block));
    let counters = Arc::new(Counters::default());
    let pace = match source {
        Source::Replay { pace, .. } => pace,
        Source::Live => Pace::Fast,
    };
    let clock = Arc::new(clock);

    let capture_thread = {
        let (q, c, clock) = (queue.clone(), counters.clone(), clock.clone());
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || capture_loop(capture, deck, &q, &c, clock.as_ref().as_ref(), pace))?
    };
    let detection_thread = {
        let (q, d) = (queue.clone(), detected.clone());
        std::thread::Builder::new()
            .name("detect".into())
            .spawn(move || detection_loop(detection, &q, &d))?
    };
    let processing_thread = {
        let (q, d, c, clock) = (
            queue.clone(),
            detected.clone(),
            counters.clone(),
            clock.clone(),
        );
        let cfg = cfg.clone();
        std::thread::Builder::new()
            .name("process".into())
            .spawn(move || {
                let mut outbox = outbox;
                let stop = c.clone();
                outbox.stop_when(move || stop.stop.load(Ordering::Relaxed));
                process_loop(
                    tire_work,
                    &d,
                    &q,
                    &c,
                    outbox,
                    status,
                    clock.as_ref().as_ref(),
                    &cfg,
                    mode,
                )
            })?
    };

    tokio::pin!(shutdown);
    let mut capture_thread = Some(capture_thread);
    let mut detection_thread = Some(detection_thread);
    let mut processing_thread = Some(processing_thread);
    let mut capture_result: Option<Result<()>> = None;
    let mut detection_result: Option<Result<()>> = None;
    let mut processing_result: Option<Result<RunReport>> = None;
    // By when the threads must have ended, and since what.
    let mut deadline: Option<(Instant, String)> = None;
    let mut stopping = false;
    while capture_thread.is_some() || detection_thread.is_some() || processing_thread.is_some() {
        tokio::select! {
            () = &mut shutdown, if !stopping => {
                stopping = true;
                tracing::info!("shutting down: draining the queue");
                notify(&[NotifyState::Stopping]);
                counters.stop.store(true, Ordering::Relaxed);
                queue.close();
                detected.close();
                tighten(&mut deadline, STOP_TIMEOUT, "the stop request");
            }
            () = tokio::time::sleep(Duration::from_millis(20)) => {}
        }
        if let Some(r) = finished(&mut processing_thread, "processing") {
            // However processing ended, detection and capture have no one
            // to deliver to.
            detected.close();
            queue.close();
            processing_result = Some(r);
            tighten(&mut deadline, CAPTURE_STOP, "the end of processing");
        }
        if let Some(r) = finished(&mut detection_thread, "detection") {
            // Capture has no one to deliver to; processing drains what
            // detection delivered.
            queue.close();
            detected.close();
            detection_result = Some(r);
        }
        if let Some(r) = finished(&mut capture_thread, "capture") {
            // Processing drains what is left (also after a panic).
            queue.close();
            capture_result = Some(r);
        }
        if deadline
            .as_ref()
            .is_some_and(|(at, _)| Instant::now() >= *at)
        {
            break;
        }
    }
    let late: Vec<&str> = [
        capture_thread.as_ref().map(|_| "capture"),
        detection_thread.as_ref().map(|_| "detection"),
        processing_thread.as_ref().map(|_| "processing"),
    ]
    .into_iter()
    .flatten()
    .collect();
    let late = (!late.is_empty()).then(|| {
        let since = deadline.as_ref().map_or("", |(_, since)| since.as_str());
        anyhow!(
            "the {} thread did not end within {since}; exiting without it",
            late.join(" and ")
        )
    });
    if matches!(processing_result, Some(Ok(_))) {
        // Let the last batches leave before the session goes.
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    match tokio::time::timeout(SESSION_CLOSE, session.close()).await {
        Ok(Ok(())) => {}
        Ok(Err(e)) => tracing::warn!(error = %e, "closing the Zenoh session"),
        Err(_) => tracing::warn!(
            seconds = SESSION_CLOSE.as_secs_f64(),
            "the Zenoh session did not close in time"
        ),
    }
    if let Ok(Some(c)) = Arc::try_unwrap(clock) {
        c.stop();
    }
    // The first cause wins: processing's error, detection's, capture's,
    // then a thread that did not end; the others are logged as warnings.
    let mut errors: Vec<anyhow::Error> = Vec::new();
    let report = match processing_result {
        Some(Ok(r)) => Some(r),
        Some(Err(e)) => {
            errors.push(e);
            None
        }
        None => None,
    };
    if let Some(Err(e)) = detection_result {
        errors.push(e);
    }
    if let Some(Err(e)) = capture_result {
        errors.push(e);
    }
    errors.extend(late);
    let mut errors = errors.into_iter();
    if let Some(first) = errors.next() {
        for e in errors {
            tracing::warn!(error = format!("{e:#}"), "also");
        }
        return Err(first);
    }
    let report = report.ok_or_else(|| anyhow!("the processing thread gave no report"))?;
    tracing::info!(
        frames_in = report.frames_in,
        frames_out = report.frames_out,
        dropped = report.frames_dropped,
        skipped = report.frames_skipped,
        missing = report.frames_missing,
        static_frames = report.frames_static,
        sent = report.messages_sent,
        seconds = report.seconds,
        "done"
    );
    Ok(report)
}

/// A frame on its way from capture to detection, GPS-stamped, with its
/// phase-1 result.
type Item = (Frame, Mapped);

/// A frame on its way from detection to processing, with its phase-2
/// result.
type DetectedItem = (Frame, Mapped, Detected);

/// Phase 2 (the motion test, the vehicle model, Deep SORT) on every frame
/// of `input`, into `output`. Either queue closing ends it; it closes
/// both when it ends, so that capture stops and processing drains.
fn detection_loop(
    mut detection: Detection,
    input: &FrameQueue<Item>,
    output: &FrameQueue<DetectedItem>,
) -> Result<()> {
    let result = (|| {
        while let Some((f, mapped)) = input.pop() {
            let d = detection
                .detect(&f, &mapped.mapping)
                .with_context(|| format!("frame {}", f.frame))?;
            if !output.push((f, mapped, d)) {
                break;
            }
        }
        Ok(())
    })();
    input.close();
    output.close();
    result
}

/// Stamps `f` with GPS time unless its source already did.
pub(crate) fn stamp(f: &mut Frame, clock: Option<&Clock>) {
    if f.gps.is_none() {
        f.gps = clock.map(|c| c.stamp(f.host_time_ns()));
    }
}

/// Reads frames into the queue until the source ends, a stop is asked for
/// or the queue is closed (processing has ended). Closes the queue when it
/// ends, so processing drains what is left.
fn capture_loop(
    mut capture: Box<dyn Capture>,
    mut deck: DeckStage,
    queue: &FrameQueue<Item>,
    counters: &Counters,
    clock: Option<&Clock>,
    pace: Pace,
) -> Result<()> {
    let start = Instant::now();
    let mut first: Option<i64> = None;
    let result = loop {
        if counters.stop.load(Ordering::Relaxed) || queue.is_closed() {
            break Ok(());
        }
        let next = capture.next_frame();
        counters.losses(capture.as_ref());
        let mut f = match next {
            Ok(Some(f)) => f,
            Ok(None) => break Ok(()),
            Err(e) => break Err(anyhow!(e).context("capture")),
        };
        if pace == Pace::Realtime {
            let c0 = *first.get_or_insert(f.capture_ns);
            let due = Duration::from_nanos((f.capture_ns - c0).max(0) as u64);
            let now = start.elapsed();
            if due > now && queue.wait_closed(due - now) {
                break Ok(());
            }
        }
        stamp(&mut f, clock);
        counters.frames_in.fetch_add(1, Ordering::Relaxed);
        let mapped = match deck.process(&f.image(), f.frame) {
            Ok(m) => m,
            Err(e) => break Err(anyhow!(e).context("mapping")),
        };
        if !queue.push((f, mapped)) {
            break Ok(());
        }
    };
    counters.losses(capture.as_ref());
    queue.close();
    result
}

#[allow(clippy::too_many_arguments)]
fn process_loop(
    mut tire_work: TireWork,
    input: &FrameQueue<DetectedItem>,
    queue: &FrameQueue<Item>,
    counters: &Counters,
    mut outbox: Outbox,
    mut status_box: Outbox,
    clock: Option<&Clock>,
    cfg: &NodeConfig,
    mode: &str,
) -> Result<RunReport> {
    let started = Instant::now();
    let health = Health {
        cfg,
        mode,
        clock,
        started,
        queue,
        counters,
    };
    let mut report = RunReport::default();
    let mut period = Period::new(0, 0);
    let mut last_status = Instant::now();
    let mut last_watchdog = Instant::now();
    let mut last_mapping: Option<MappingInfo> = None;
    let mut vehicles_in_view = 0u32;
    let summary_every = Duration::from_secs_f64(cfg.log.summary_every_s);
    let status_every = Duration::from_secs_f64(cfg.publish.status_every_s);
    let mut last_summary = Instant::now();
    let mut first_frame: Option<Instant> = None;
    let live_base = (mode == "live").then(|| seq_base(now_ns()));
    let mut replay_base = None;
    // A replay holds each message back one frame, to mark the last.
    let mut held: Option<TiresMessage> = None;
    let result: Result<()> = (|| {
        while let Some((f, mapped, d)) = input.pop() {
            first_frame.get_or_insert_with(Instant::now);
            let mut msg = tire_work
                .process(&f, mapped, d)
                .with_context(|| format!("frame {}", f.frame))?;
            msg.seq = Some(match live_base {
                Some(base) => base | report.frames_out,
                None => *replay_base.get_or_insert_with(|| seq_base(f.stamp().gps_ns)) | f.frame,
            });
            report.frames_out += 1;
            if msg.static_deck {
                report.frames_static += 1;
            }
            period.add(&msg.timings_ms);
            vehicles_in_view = msg.vehicles.len() as u32;
            last_mapping = Some(msg.mapping.clone());
            if mode == "replay" {
                if let Some(m) = held.replace(msg) {
                    outbox.put(m.sequence(), m.encode())?;
                }
            } else {
                outbox.put(msg.sequence(), msg.encode())?;
            }
            if last_watchdog.elapsed() >= Duration::from_secs(1) {
                notify(&[NotifyState::Watchdog]);
                last_watchdog = Instant::now();
            }
            let frames_in = counters.frames_in.load(Ordering::Relaxed);
            let due_status = last_status.elapsed() >= status_every;
            let due_summary = last_summary.elapsed() >= summary_every;
            if due_status || due_summary {
                let s = status_message(
                    &health,
                    &period,
                    frames_in,
                    &report,
                    &outbox,
                    last_mapping.clone(),
                    vehicles_in_view,
                );
                if due_status {
                    status_box.put(0, s.encode())?;
                    last_status = Instant::now();
                }
                if due_summary {
                    log_summary(&s);
                    last_summary = Instant::now();
                    period = Period::new(frames_in, report.frames_out);
                }
            }
        }
        let stopped = counters.stop.load(Ordering::Relaxed);
        if let Some(mut m) = held.take() {
            // The recording's end, not a stop.
            m.end_of_stream = !stopped;
            outbox.put(m.sequence(), m.encode())?;
        }
        // Wait for the acknowledgements: a replay all of them (what is not
        // acknowledged is not known to be merged), a stop or a live node
        // a moment (it is sent again at the next start).
        if mode == "replay" && !stopped {
            outbox.drain(Duration::from_secs_f64(cfg.publish.wait_for_subscriber_s))?;
        } else if let Err(e) = outbox.drain(Duration::from_secs(2)) {
            tracing::warn!(error = %e, "stopping with messages not acknowledged");
        }
        outbox.sync()?;
        Ok(())
    })();
    // Whatever happened, detection and capture have no one to deliver to now.
    input.close();
    queue.close();
    // Say what was done.
    report.frames_in = counters.frames_in.load(Ordering::Relaxed);
    report.frames_skipped = counters.frames_skipped.load(Ordering::Relaxed);
    report.frames_missing = counters.frames_missing.load(Ordering::Relaxed);
    report.frames_dropped = queue.dropped();
    report.messages_sent = outbox.sent;
    report.publish_dropped = outbox.dropped;
    report.seconds = first_frame.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let s = status_message(
        &health,
        &period,
        report.frames_in,
        &report,
        &outbox,
        last_mapping,
        vehicles_in_view,
    );
    log_summary(&s);
    let _ = status_box.put(0, s.encode());
    result.map(|()| report)
}

/// The base of a stream's sequence numbers ([`TiresMessage::seq`]): a
/// time (ns; its Unix seconds) in the high 32 bits, for the low 32 to
/// count from. Live, the start time and the messages counted: never reused
/// across restarts (the clock does not run back between them), consecutive
/// within a run. A replay, the GPS time of its recording's first frame and
/// the frame number: a replay started again sends the same numbers (the
/// aggregator drops what it has), another recording of the camera others.
fn seq_base(time_ns: i64) -> u64 {
    ((time_ns.max(0) as u64 / 1_000_000_000) & 0xffff_ffff) << 32
}

/// What the status message and the summary line are made of, besides
/// the period's counters.
struct Health<'a> {
    cfg: &'a NodeConfig,
    mode: &'a str,
    clock: Option<&'a Clock>,
    started: Instant,
    queue: &'a FrameQueue<Item>,
    counters: &'a Counters,
}

fn status_message(
    h: &Health<'_>,
    period: &Period,
    frames_in: u64,
    report: &RunReport,
    outbox: &Outbox,
    mapping: Option<MappingInfo>,
    vehicles_in_view: u32,
) -> StatusMessage {
    let (cfg, clock, queue) = (h.cfg, h.clock, h.queue);
    let mut s = StatusMessage::new(&cfg.node.bridge, &cfg.node.camera, h.mode);
    let now = now_ns();
    match clock {
        Some(c) => {
            let st = c.stamp(now);
            s.gps_ns = st.gps_ns;
            let (sync, offset) = c.summary();
            s.sync = sync;
            s.clock_offset_ns = offset;
        }
        None => {
            s.gps_ns = now;
            s.sync = SyncState::Unsynced;
        }
    }
    let dt = period.start.elapsed().as_secs_f64().max(1e-9);
    s.uptime_s = h.started.elapsed().as_secs_f64();
    s.frames_in = frames_in;
    s.frames_out = report.frames_out;
    s.frames_dropped = queue.dropped();
    s.frames_static = report.frames_static;
    s.frames_skipped = h.counters.frames_skipped.load(Ordering::Relaxed);
    s.frames_missing = h.counters.frames_missing.load(Ordering::Relaxed);
    s.publish_backlog = outbox.backlog() as u64;
    s.publish_dropped = outbox.dropped;
    s.publish_resent = outbox.resent;
    s.fps_in = (frames_in - period.frames_in.min(frames_in)) as f64 / dt;
    s.fps_out = (report.frames_out - period.frames_out.min(report.frames_out)) as f64 / dt;
    s.queue_depth = queue.len() as u64;
    s.timings_ms = period.mean();
    s.mapping = mapping;
    s.vehicles_in_view = vehicles_in_view;
    s
}

/// The one summary line.
fn log_summary(s: &StatusMessage) {
    let t = &s.timings_ms;
    let (landmarks, rms) = s
        .mapping
        .as_ref()
        .map_or((0, None), |m| (m.landmarks, m.rms_px));
    tracing::info!(
        frames_in = s.frames_in,
        frames_out = s.frames_out,
        fps_in = format_args!("{:.1}", s.fps_in),
        fps_out = format_args!("{:.1}", s.fps_out),
        queue = s.queue_depth,
        dropped = s.frames_dropped,
        static_frames = s.frames_static,
        backlog = s.publish_backlog,
        sync = %s.sync,
        offset_ns = ?s.clock_offset_ns.map(|o| o.round() as i64),
        landmarks,
        rms_px = ?rms.map(|r| (r * 1000.0).round() / 1000.0),
        vehicles = s.vehicles_in_view,
        mapping_ms = format_args!("{:.2}", t.mapping),
        vehicle_ms = format_args!("{:.2}", t.preprocess + t.vehicle_model + t.nms),
        tracking_ms = format_args!("{:.2}", t.tracking),
        tire_ms = format_args!("{:.2}", t.tire_model + t.masks + t.contact + t.world),
        "summary"
    );
}
