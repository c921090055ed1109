//! The aggregator service: Zenoh in, aligned, merged, written.
//!
//! A subscriber on `deckwatch/<bridge>/cam/*/tires` hands every sample,
//! with its arrival time, to one worker thread, which decodes it (bytes
//! that are not a message, or of another major version, are counted and
//! logged with their key, never fatal), aligns it by event time, merges it,
//! and appends each completed passage to `tires.csv` and `passages.csv`
//! in the output directory. On shutdown what is still buffered is
//! released and written before [`run`] returns: nothing accepted is lost.

use std::future::Future;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use deckwatch_proto::fused::FusedWriter;
use deckwatch_proto::message::{all_tires_key, TiresMessage};
use deckwatch_proto::transport::zenoh_config;

use crate::align::{Aligner, Event};
use crate::config::AggregatorConfig;
use crate::merge::{Merger, Passage};

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    pub messages: u64,
    pub bad_messages: u64,
    pub late_messages: u64,
    pub passages: u64,
    pub records: u64,
}

/// The passages table: one line per completed passage.
pub const PASSAGES_HEADER: &str = "vehicle,class,first_ns,last_ns,vx_m_s,vy_m_s,records";

struct Outputs {
    tires: FusedWriter,
    passages: std::io::BufWriter<std::fs::File>,
    report: Report,
}

impl Outputs {
    fn write(&mut self, done: Vec<Passage>) -> Result<()> {
        for p in done {
            self.tires.append(&p.records)?;
            writeln!(
                self.passages,
                "{},{},{},{},{:.3},{:.3},{}",
                p.vehicle,
                p.class,
                p.first_ns,
                p.last_ns,
                p.velocity[0],
                p.velocity[1],
                p.records.len()
            )?;
            self.passages.flush()?;
            tracing::info!(
                vehicle = p.vehicle,
                class = %p.class,
                speed_m_s = format_args!("{:.2}", p.velocity[0].hypot(p.velocity[1])),
                records = p.records.len(),
                "passage"
            );
            self.report.passages += 1;
            self.report.records += p.records.len() as u64;
        }
        Ok(())
    }
}

/// Runs until `shutdown` resolves.
pub async fn run(
    cfg: AggregatorConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<Report> {
    let out = &cfg.aggregator.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let tires = FusedWriter::create(&out.join("tires.csv"))?;
    let passages_path = out.join("passages.csv");
    let mut passages = std::io::BufWriter::new(
        std::fs::File::create(&passages_path)
            .with_context(|| format!("creating {}", passages_path.display()))?,
    );
    writeln!(passages, "{PASSAGES_HEADER}")?;
    let mut outputs = Outputs {
        tires,
        passages,
        report: Report::default(),
    };

    let session = zenoh::open(zenoh_config(&cfg.zenoh)?)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let key = all_tires_key(&cfg.aggregator.bridge);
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
    let align = cfg.align_params();
    let merge = cfg.merge_params();
    let worker = tokio::task::spawn_blocking(move || -> Result<Report> {
        let start = Instant::now();
        let mut aligner = Aligner::new(align);
        let mut merger = Merger::new(merge);
        let mut released_ns = i64::MIN;
        let handle = |events: Vec<Event>, merger: &mut Merger, released_ns: &mut i64| {
            for e in events {
                match e {
                    Event::Message(m) => {
                        *released_ns = (*released_ns).max(m.gps_ns);
                        merger.push(&m);
                    }
                    Event::CameraDown { camera } => {
                        tracing::warn!(camera = %camera, "camera silent: marked down")
                    }
                    Event::CameraUp { camera } => tracing::info!(camera = %camera, "camera back"),
                }
            }
        };
        loop {
            let stopping = s2.load(Ordering::Relaxed);
            let got = if stopping {
                rx.try_recv().ok()
            } else {
                rx.recv_timeout(Duration::from_millis(100)).ok()
            };
            let now = start.elapsed().as_nanos() as i64;
            if let Some((key, bytes, arrived)) = &got {
                outputs.report.messages += 1;
                match TiresMessage::decode(key, bytes) {
                    Ok(m) => {
                        let at = arrived.duration_since(start).as_nanos() as i64;
                        match aligner.push(m, at) {
                            Ok(ev) => handle(ev, &mut merger, &mut released_ns),
                            Err(late) => {
                                outputs.report.late_messages += 1;
                                tracing::warn!(camera = %late.camera, frame = late.frame, "late message dropped");
                            }
                        }
                    }
                    Err(e) => {
                        outputs.report.bad_messages += 1;
                        tracing::warn!(error = %e, "message refused");
                    }
                }
            }
            let ev = aligner.poll(now);
            handle(ev, &mut merger, &mut released_ns);
            outputs.write(merger.poll(released_ns))?;
            if stopping && got.is_none() {
                break;
            }
        }
        let ev = aligner.finish();
        handle(ev, &mut merger, &mut released_ns);
        outputs.write(merger.finish())?;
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
