//! The chain ([`crate::chain`]) and its sinks ([`crate::sink`]) driven
//! together: what `run` does with each message from Zenoh, and
//! [`merge_file`] with each recorded one.

use std::path::Path;

use anyhow::{Context, Result};

use crate::chain::{Chain, Counts, Output};
use crate::config::AggregatorConfig;
use crate::sink::{Files, Publisher, Recorder};

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// The chain's counts.
    pub counts: Counts,
    /// Fused messages published (points parts and passage records).
    pub published: u64,
}

/// A chain with its sinks: the output files, optionally the Zenoh
/// publisher and the recording of the messages.
pub struct Pipeline {
    chain: Chain,
    files: Files,
    /// `None` offline ([`merge_file`]).
    publisher: Option<Publisher>,
    /// `<out>/messages.jsonl` when recording.
    recorder: Option<Recorder>,
}

impl Pipeline {
    /// The chain of `cfg` writing into its output directory (its files
    /// created empty; `messages.jsonl` too when `record` is set).
    pub fn create(cfg: &AggregatorConfig, record: bool) -> Result<Self> {
        let out = &cfg.aggregator.out;
        let merge = cfg.merge.clone();
        let files = Files::create(out, merge.period_ns)?;
        let recorder = if record {
            Some(Recorder::create(out)?)
        } else {
            None
        };
        Ok(Self {
            chain: Chain::new(
                &cfg.aggregator.bridge,
                cfg.align_params(),
                merge,
                cfg.smooth.clone(),
            ),
            files,
            publisher: None,
            recorder,
        })
    }

    /// Publishes every completed passage with `publisher` too.
    pub fn publish_with(&mut self, publisher: Publisher) {
        self.publisher = Some(publisher);
    }

    /// One message as it arrived on `key` (`arrived_ns` on the run's
    /// clock): recorded, through the chain; what completed written.
    pub fn message(&mut self, key: &str, bytes: &[u8], arrived_ns: i64) -> Result<()> {
        if let Some(r) = &mut self.recorder {
            r.record(bytes)?;
        }
        let out = self.chain.message(key, bytes, arrived_ns);
        self.write(out)
    }

    /// Releases what the clock `now_ns` allows and writes what completed.
    pub fn poll(&mut self, now_ns: i64) -> Result<()> {
        let out = self.chain.poll(now_ns);
        self.write(out)
    }

    /// Releases and writes everything still buffered.
    pub fn finish(&mut self) -> Result<()> {
        let out = self.chain.finish();
        self.write(out)
    }

    pub fn report(&self) -> Report {
        Report {
            counts: self.chain.counts().clone(),
            published: self.publisher.as_ref().map_or(0, Publisher::published),
        }
    }

    fn write(&mut self, out: Output) -> Result<()> {
        for d in out.dropped {
            tracing::info!(
                vehicle = d.vehicle,
                seen_s = format_args!("{:.2}", (d.last_ns - d.first_ns) as f64 * 1e-9),
                observations = d.observations,
                cameras = %d.cameras.join(","),
                "dropped: {}",
                d.reason
            );
        }
        for c in out.passages {
            self.files.write(&c)?;
            if let Some(p) = &mut self.publisher {
                p.write(&c)?;
            }
            let (p, m) = (&c.passage, &c.summary);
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
        }
        Ok(())
    }
}

/// The chain run offline on camera messages recorded by `run`
/// (`record_messages`: `<out>/messages.jsonl`, one message per line, in
/// the order they arrived), into `cfg`'s output directory: the same files
/// as `run` writes, nothing published. Each message stands one
/// millisecond after the one before (the recording keeps no arrival
/// times; they only decide when a silent camera stops holding time back).
/// A line that is not a message is counted and logged with its number.
pub fn merge_file(cfg: &AggregatorConfig, messages: &Path) -> Result<Report> {
    let text = std::fs::read_to_string(messages)
        .with_context(|| format!("reading {}", messages.display()))?;
    let mut pipeline = Pipeline::create(cfg, false)?;
    let name = messages.display().to_string();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let key = format!("{name}:{}", i + 1);
        pipeline.message(&key, line.as_bytes(), i as i64 * 1_000_000)?;
    }
    pipeline.finish()?;
    Ok(pipeline.report())
}
