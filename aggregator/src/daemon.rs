//! The aggregator service: Zenoh in, aligned, merged, written.
//!
//! A subscriber on `deckwatch/<bridge>/cam/*/tires` hands every sample,
//! with its arrival time, to one worker thread, which decodes it (bytes
//! that are not a message, or of another major version, are counted and
//! logged with their key, never fatal), aligns it by event time, merges it,
//! and hands each completed passage to the outputs:
//!
//! | where | what |
//! |---|---|
//! | `<out>/tires.csv` | the fused long table, every passage appended |
//! | `<out>/passages.csv` | one line per passage: class, direction, lanes, times, speed, axles |
//! | `<out>/passages.jsonl` | the same with the speed profile: one [`PassageMessage`] per line |
//! | `<out>/passages/vehicle-<id>.parquet` | the passage's long table as Parquet |
//! | `<out>/passages/vehicle-<id>-12.csv` | tri-axle vehicles: the thesis's 12 columns, one row per output period from `entry_ns` |
//! | `deckwatch/<bridge>/fused/tires` | [`FusedTiresMessage`]s (the passage's points, in parts) |
//! | `deckwatch/<bridge>/fused/vehicles` | the [`PassageMessage`], after its points |
//! | `<out>/messages.jsonl` | with `record_messages`: every camera message as it arrived, for [`merge_file`] |
//!
//! Files are flushed passage by passage (the per-passage files are written
//! whole, under a temporary name, then renamed). On shutdown what is still
//! buffered is released and written before [`run`] returns: nothing
//! accepted is lost. [`merge_file`] runs the same alignment and merge
//! offline on recorded messages (`deckwatch-aggregator merge`).

use std::future::Future;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use deckwatch_proto::fused::{twelve_from_fused, FusedWriter};
use deckwatch_proto::message::{
    all_tires_key, fused_tires_key, fused_vehicles_key, FusedPoint, FusedTiresMessage,
    PassageMessage, TiresMessage,
};
use deckwatch_proto::transport::zenoh_config;
use deckwatch_proto::truth::write_twelve;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use crate::align::{Aligner, Event};
use crate::config::AggregatorConfig;
use crate::merge::{Dropped, Merger, Passage};

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    pub messages: u64,
    pub bad_messages: u64,
    pub late_messages: u64,
    pub passages: u64,
    /// Vehicles dropped as false detections (seen too briefly).
    pub dropped: u64,
    pub records: u64,
    /// Fused messages published (points parts and passage records).
    pub published: u64,
}

/// The passages table: one line per completed passage (lists inside a
/// cell are separated by `;`).
pub const PASSAGES_HEADER: &str = "vehicle,class,direction,lane_entry,lane_exit,entry_ns,exit_ns,\
speed_m_s,axles,axle_spacing_m,cameras,points";

fn passage_line(m: &PassageMessage) -> String {
    let spacing: Vec<String> = m
        .axle_spacing_m
        .iter()
        .map(|d| d.map_or_else(String::new, |d| format!("{d:.3}")))
        .collect();
    format!(
        "{},{},{},{},{},{},{},{:.3},{},{},{},{}",
        m.vehicle,
        m.class,
        m.direction,
        m.lane_entry.as_deref().unwrap_or(""),
        m.lane_exit.as_deref().unwrap_or(""),
        m.entry_ns,
        m.exit_ns,
        m.speed_m_s,
        m.axles,
        spacing.join(";"),
        m.cameras.join(";"),
        m.points
    )
}

/// Appending, flushed text file.
struct Appender {
    path: std::path::PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl Appender {
    fn create(path: std::path::PathBuf, header: Option<&str>) -> Result<Self> {
        let file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut a = Self {
            path,
            file: std::io::BufWriter::new(file),
        };
        if let Some(h) = header {
            a.line(h)?;
        }
        Ok(a)
    }

    fn line(&mut self, text: &str) -> Result<()> {
        writeln!(self.file, "{text}")
            .and_then(|()| self.file.flush())
            .with_context(|| format!("writing {}", self.path.display()))
    }
}

struct Publishers {
    tires: zenoh::pubsub::Publisher<'static>,
    vehicles: zenoh::pubsub::Publisher<'static>,
}

struct Outputs {
    bridge: String,
    dir: std::path::PathBuf,
    period_ns: i64,
    tires: FusedWriter,
    passages: Appender,
    jsonl: Appender,
    /// `None` offline ([`merge_file`]).
    publishers: Option<Publishers>,
    /// `<out>/messages.jsonl` when `record_messages`.
    recorder: Option<Appender>,
    report: Report,
}

impl Outputs {
    /// The output files of `cfg` (created empty; `messages.jsonl` too when
    /// `record` is set).
    fn create(cfg: &AggregatorConfig, record: bool) -> Result<Self> {
        let out = &cfg.aggregator.out;
        let dir = out.join("passages");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(Self {
            bridge: cfg.aggregator.bridge.clone(),
            period_ns: cfg.merge_params().period_ns,
            tires: FusedWriter::create(&out.join("tires.csv"))?,
            passages: Appender::create(out.join("passages.csv"), Some(PASSAGES_HEADER))?,
            jsonl: Appender::create(out.join("passages.jsonl"), None)?,
            publishers: None,
            recorder: if record {
                Some(Appender::create(out.join("messages.jsonl"), None)?)
            } else {
                None
            },
            report: Report::default(),
            dir,
        })
    }

    fn write(&mut self, done: Vec<Passage>, dropped: Vec<Dropped>) -> Result<()> {
        for d in dropped {
            tracing::info!(
                vehicle = d.vehicle,
                seen_s = format_args!("{:.2}", (d.last_ns - d.first_ns) as f64 * 1e-9),
                observations = d.observations,
                cameras = %d.cameras.join(","),
                "dropped: {}",
                d.reason
            );
            self.report.dropped += 1;
        }
        for p in done {
            let m = p.summary(&self.bridge);
            self.tires.append(&p.records)?;
            self.passages.line(&passage_line(&m))?;
            self.jsonl.line(&serde_json::to_string(&m)?)?;
            let stem = self.dir.join(format!("vehicle-{}", p.vehicle));
            crate::parquet::write_fused_parquet(&stem.with_extension("parquet"), &p.records)?;
            if m.axles == 3 {
                let (_, rows) = twelve_from_fused(&p.records, p.vehicle, self.period_ns);
                let path = self.dir.join(format!("vehicle-{}-12.csv", p.vehicle));
                let tmp = path.with_extension("csv.tmp");
                write_twelve(&tmp, &rows)?;
                std::fs::rename(&tmp, &path)
                    .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
            }
            self.publish(&p, &m)?;
            tracing::info!(
                vehicle = p.vehicle,
                class = %p.class,
                direction = %m.direction,
                lane = m.lane_entry.as_deref().unwrap_or("?"),
                speed_m_s = format_args!("{:.2}", m.speed_m_s),
                axles = m.axles,
                points = p.records.len(),
                "passage"
            );
            self.report.passages += 1;
            self.report.records += p.records.len() as u64;
        }
        Ok(())
    }

    fn publish(&mut self, p: &Passage, m: &PassageMessage) -> Result<()> {
        let Some(publishers) = &self.publishers else {
            return Ok(());
        };
        let points: Vec<FusedPoint> = p.records.iter().map(FusedPoint::from).collect();
        let zerr = |e: zenoh::Error| anyhow!("publishing vehicle {}: {e}", p.vehicle);
        for part in FusedTiresMessage::split(&self.bridge, p.vehicle, &p.class, &points) {
            publishers.tires.put(part.encode()).wait().map_err(zerr)?;
            self.report.published += 1;
        }
        publishers.vehicles.put(m.encode()).wait().map_err(zerr)?;
        self.report.published += 1;
        Ok(())
    }

    /// One message as it arrived (`arrived_ns` on the run's clock): recorded,
    /// decoded, aligned, merged; completed passages written.
    fn message(
        &mut self,
        chain: &mut Chain,
        key: &str,
        bytes: &[u8],
        arrived_ns: i64,
    ) -> Result<()> {
        self.report.messages += 1;
        if let Some(r) = &mut self.recorder {
            r.line(&String::from_utf8_lossy(bytes))?;
        }
        match TiresMessage::decode(key, bytes) {
            Ok(m) => match chain.aligner.push(m, arrived_ns) {
                Ok(ev) => chain.handle(ev),
                Err(late) => {
                    self.report.late_messages += 1;
                    tracing::warn!(camera = %late.camera, frame = late.frame, "late message dropped");
                }
            },
            Err(e) => {
                self.report.bad_messages += 1;
                tracing::warn!(error = %e, "message refused");
            }
        }
        self.poll(chain, arrived_ns)
    }

    /// Releases what the clock `now_ns` allows and writes what completed.
    fn poll(&mut self, chain: &mut Chain, now_ns: i64) -> Result<()> {
        let ev = chain.aligner.poll(now_ns);
        chain.handle(ev);
        let done = chain.merger.poll(chain.released_ns);
        self.write(done, chain.merger.take_dropped())
    }

    /// Releases and writes everything still buffered.
    fn finish(&mut self, chain: &mut Chain) -> Result<()> {
        let ev = chain.aligner.finish();
        chain.handle(ev);
        let done = chain.merger.finish();
        self.write(done, chain.merger.take_dropped())
    }
}

/// Alignment and merge, the same live and offline.
struct Chain {
    aligner: Aligner,
    merger: Merger,
    /// The newest GPS time released to the merge.
    released_ns: i64,
}

impl Chain {
    fn new(cfg: &AggregatorConfig) -> Self {
        Self {
            aligner: Aligner::new(cfg.align_params()),
            merger: Merger::new(cfg.merge_params()),
            released_ns: i64::MIN,
        }
    }

    fn handle(&mut self, events: Vec<Event>) {
        for e in events {
            match e {
                Event::Message(m) => {
                    self.released_ns = self.released_ns.max(m.gps_ns);
                    self.merger.push(&m);
                }
                Event::CameraDown { camera } => {
                    tracing::warn!(camera = %camera, "camera silent: marked down")
                }
                Event::CameraUp { camera } => tracing::info!(camera = %camera, "camera back"),
            }
        }
    }
}

/// The merge run offline on camera messages recorded by `run`
/// (`record_messages`: `<out>/messages.jsonl`, one message per line, in
/// the order they arrived), into `cfg`'s output directory: the same files
/// as `run` writes, nothing published. Each message stands one
/// millisecond after the one before (the recording keeps no arrival
/// times; they only decide when a silent camera stops holding time back).
/// A line that is not a message is counted and logged with its number.
pub fn merge_file(cfg: &AggregatorConfig, messages: &std::path::Path) -> Result<Report> {
    let text = std::fs::read_to_string(messages)
        .with_context(|| format!("reading {}", messages.display()))?;
    let mut outputs = Outputs::create(cfg, false)?;
    let mut chain = Chain::new(cfg);
    let name = messages.display().to_string();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let key = format!("{name}:{}", i + 1);
        outputs.message(&mut chain, &key, line.as_bytes(), i as i64 * 1_000_000)?;
    }
    outputs.finish(&mut chain)?;
    Ok(outputs.report)
}

/// Runs until `shutdown` resolves.
pub async fn run(
    cfg: AggregatorConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<Report> {
    let out = &cfg.aggregator.out;
    let mut outputs = Outputs::create(&cfg, cfg.aggregator.record_messages)?;

    let session = zenoh::open(zenoh_config(&cfg.zenoh)?)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let bridge = &cfg.aggregator.bridge;
    let publisher = |key: String| {
        let session = session.clone();
        async move {
            session
                .declare_publisher(key.clone())
                .encoding(Encoding::APPLICATION_JSON)
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| anyhow!("declaring the publisher {key}: {e}"))
        }
    };
    outputs.publishers = Some(Publishers {
        tires: publisher(fused_tires_key(bridge)).await?,
        vehicles: publisher(fused_vehicles_key(bridge)).await?,
    });
    let key = all_tires_key(bridge);
    let (tx, rx) = mpsc::channel::<(String, Vec<u8>, Instant)>();
    let subscriber = session
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let _ = tx.send((
                s.key_expr().as_str().to_string(),
                s.payload().to_bytes().to_vec(),
                Instant::now(),
            ));
        })
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
    tracing::info!(key = %key, out = %out.display(), "aggregating");

    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    let mut chain = Chain::new(&cfg);
    let worker = tokio::task::spawn_blocking(move || -> Result<Report> {
        let start = Instant::now();
        loop {
            let stopping = s2.load(Ordering::Relaxed);
            let got = if stopping {
                rx.try_recv().ok()
            } else {
                rx.recv_timeout(Duration::from_millis(100)).ok()
            };
            match &got {
                Some((key, bytes, arrived)) => {
                    let at = arrived.duration_since(start).as_nanos() as i64;
                    outputs.message(&mut chain, key, bytes, at)?;
                }
                None => outputs.poll(&mut chain, start.elapsed().as_nanos() as i64)?,
            }
            if stopping && got.is_none() {
                break;
            }
        }
        outputs.finish(&mut chain)?;
        Ok(outputs.report)
    });
    shutdown.await;
    tracing::info!("shutting down: writing what is buffered");
    stop.store(true, Ordering::Relaxed);
    let report = worker.await.context("the merge thread")??;
    drop(subscriber);
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing the Zenoh session: {e}"))?;
    tracing::info!(
        messages = report.messages,
        bad = report.bad_messages,
        late = report.late_messages,
        passages = report.passages,
        dropped = report.dropped,
        records = report.records,
        "done"
    );
    Ok(report)
}

/// Waits for SIGTERM or SIGINT.
pub async fn signals() {
    use tokio::signal::unix::{signal, SignalKind};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut t), Ok(mut i)) => {
            tokio::select! {
                _ = t.recv() => {},
                _ = i.recv() => {},
            }
        }
        _ => {
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}
