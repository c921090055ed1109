//! The aggregator service's wiring: the Zenoh session, the subscriber on
//! `deckwatch/<bridge>/cam/*/tires`, the worker thread that drives the
//! [`Pipeline`] with every sample and its arrival time, the publishers,
//! shutdown on a signal.
//!
//! On shutdown what is still buffered is released and written before
//! [`run`] returns: nothing accepted is lost.

use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use deckwatch_proto::message::all_tires_key;
use deckwatch_proto::transport::zenoh_config;

use crate::config::AggregatorConfig;
use crate::pipeline::{Pipeline, Report};
use crate::sink::Publisher;

/// Runs until `shutdown` resolves.
pub async fn run(
    cfg: AggregatorConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<Report> {
    let out = &cfg.aggregator.out;
    let mut pipeline = Pipeline::create(&cfg, cfg.aggregator.record_messages)?;

    let session = zenoh::open(zenoh_config(&cfg.zenoh)?)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let bridge = &cfg.aggregator.bridge;
    pipeline.publish_with(Publisher::declare(&session, bridge).await?);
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
                    pipeline.message(key, bytes, at)?;
                }
                None => pipeline.poll(start.elapsed().as_nanos() as i64)?,
            }
            if stopping && got.is_none() {
                break;
            }
        }
        pipeline.finish()?;
        Ok(pipeline.report())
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
        messages = report.counts.messages,
        bad = report.counts.bad_messages,
        late = report.counts.late_messages,
        passages = report.counts.passages,
        dropped = report.counts.dropped,
        records = report.counts.records,
        "done"
    );
    Ok(report)
}
