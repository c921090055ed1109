//! The processing chain, the same live and offline: camera messages
//! decoded and validated, aligned by event time ([`crate::align`]),
//! merged into vehicles ([`crate::merge`]), each completed passage
//! smoothed ([`crate::smooth`]) and given the systematic σ floor, and
//! summarised. What comes out ([`Output`]) is for the sinks
//! ([`crate::sink`]) to write and publish.
//!
//! Pure: bytes and arrival times in, passages out; it logs, and reads no
//! clock and does no I/O. Deterministic: the same messages and polls, at
//! the same arrival times, give the same output; so a journal of them
//! ([`crate::store`]) rebuilds it exactly. Between vehicles (none open)
//! its whole state is a [`ChainState`], from which a journal can start
//! again.

use std::collections::BTreeMap;

use deckwatch_proto::message::{PassageMessage, TiresMessage};
use serde::{Deserialize, Serialize};

use crate::align::{AlignParams, Aligner, AlignerState, Event};
use crate::merge::{Dropped, MergeParams, Merger, Passage};
use crate::smooth::{SmoothParams, Smoother};

/// A completed passage as the sinks take it: its records (fused,
/// smoothed, σ floored) and its summary record.
#[derive(Debug, Clone, PartialEq)]
pub struct Completed {
    pub passage: Passage,
    pub summary: PassageMessage,
}

/// What one step of the chain gave, in order: the vehicles dropped as
/// false detections, then the completed passages.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Output {
    pub dropped: Vec<Dropped>,
    pub passages: Vec<Completed>,
    /// The step changed the chain's state (for a poll: a camera marked
    /// down, or messages released); a poll that did not can be forgotten.
    pub moved: bool,
}

/// The chain's counts so far.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    /// Messages in, refused (not a message, another major version) or not.
    pub messages: u64,
    pub bad_messages: u64,
    /// Messages later than the alignment allows, dropped.
    pub late_messages: u64,
    /// The same, per camera.
    #[serde(default)]
    pub late_by_camera: BTreeMap<String, u64>,
    pub passages: u64,
    /// Vehicles dropped as false detections.
    pub dropped: u64,
    /// Fused points in the passages.
    pub records: u64,
}

/// The merge's completed passages through the stages after it: smoothed,
/// then the systematic σ floor added.
pub fn complete(p: Passage, smoother: &Smoother, systematic_sigma_m: f64) -> Passage {
    let mut p = smoother.passage(p);
    p.add_systematic_sigma(systematic_sigma_m);
    p
}

/// The chain's state between vehicles ([`Chain::state`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainState {
    aligner: AlignerState,
    /// The id the next vehicle gets.
    next_vehicle: u64,
    released_ns: i64,
    counts: Counts,
}

/// Align → merge → smooth, one message at a time.
#[derive(Debug)]
pub struct Chain {
    bridge: String,
    aligner: Aligner,
    merger: Merger,
    smoother: Smoother,
    systematic_sigma_m: f64,
    /// The newest GPS time released to the merge.
    released_ns: i64,
    counts: Counts,
}

impl Chain {
    /// The chain of bridge `bridge` (named in the summaries).
    pub fn new(bridge: &str, align: AlignParams, merge: MergeParams, smooth: SmoothParams) -> Self {
        Self {
            bridge: bridge.into(),
            aligner: Aligner::new(align),
            smoother: Smoother::new(smooth, merge.period_ns),
            systematic_sigma_m: merge.systematic_sigma_m,
            merger: Merger::new(merge),
            released_ns: i64::MIN,
            counts: Counts::default(),
        }
    }

    /// The chain of [`Chain::new`] in state `s` ([`Chain::state`]).
    pub fn restore(
        bridge: &str,
        align: AlignParams,
        merge: MergeParams,
        smooth: SmoothParams,
        s: ChainState,
    ) -> Self {
        let mut c = Self::new(bridge, align.clone(), merge, smooth);
        c.aligner = Aligner::restore(align, s.aligner);
        c.merger.resume_at(s.next_vehicle);
        c.released_ns = s.released_ns;
        c.counts = s.counts;
        c
    }

    /// Numbers the next vehicle `id` (output of an earlier run goes on).
    pub fn resume_vehicles_at(&mut self, id: u64) {
        self.merger.resume_at(id);
    }

    /// The whole state, when no vehicle is open (`None` otherwise: the
    /// merge's vehicles are not kept in a state).
    pub fn state(&self) -> Option<ChainState> {
        (self.merger.active() == 0).then(|| ChainState {
            aligner: self.aligner.state(),
            next_vehicle: self.merger.next_vehicle(),
            released_ns: self.released_ns,
            counts: self.counts.clone(),
        })
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// One message as it arrived on `key` (`arrived_ns` on the run's
    /// clock): decoded ([`Chain::push`]) or counted and logged as refused,
    /// never fatal.
    pub fn message(&mut self, key: &str, bytes: &[u8], arrived_ns: i64) -> Output {
        match TiresMessage::decode(key, bytes) {
            Ok(m) => self.push(m, arrived_ns),
            Err(e) => {
                self.refused(&e);
                Output::default()
            }
        }
    }

    /// Counts and logs bytes that were not a message.
    pub fn refused(&mut self, e: &deckwatch_proto::ProtoError) {
        self.counts.messages += 1;
        self.counts.bad_messages += 1;
        tracing::warn!(error = %e, "message refused");
    }

    /// A decoded message that arrived at `arrived_ns`: aligned, merged;
    /// then what the clock releases. A message too late is counted (per
    /// camera) and logged, never fatal.
    pub fn push(&mut self, m: TiresMessage, arrived_ns: i64) -> Output {
        self.counts.messages += 1;
        match self.aligner.push(m, arrived_ns) {
            Ok(ev) => self.handle(ev),
            Err(late) => {
                self.counts.late_messages += 1;
                *self
                    .counts
                    .late_by_camera
                    .entry(late.camera.clone())
                    .or_default() += 1;
                tracing::warn!(camera = %late.camera, frame = late.frame, "late message dropped");
            }
        }
        let mut out = self.poll(arrived_ns);
        out.moved = true;
        out
    }

    /// What the clock `now_ns` releases: the passages of vehicles gone;
    /// every vehicle once the input is over ([`Aligner::is_over`]).
    pub fn poll(&mut self, now_ns: i64) -> Output {
        let ev = self.aligner.poll(now_ns);
        let moved = !ev.is_empty();
        self.handle(ev);
        let mut done = self.merger.poll(self.released_ns);
        if self.aligner.is_over() && self.merger.active() > 0 {
            tracing::info!("every camera's stream has ended: closing the open passages");
            done.extend(self.merger.finish());
        }
        let mut out = self.output(done);
        out.moved = moved;
        out
    }

    /// Everything still buffered, released (at the end of the input).
    pub fn finish(&mut self) -> Output {
        let ev = self.aligner.finish();
        self.handle(ev);
        let done = self.merger.finish();
        self.output(done)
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

    /// The merge's completed passages `done` through the later stages,
    /// with the vehicles dropped meanwhile.
    fn output(&mut self, done: Vec<Passage>) -> Output {
        let dropped = self.merger.take_dropped();
        self.counts.dropped += dropped.len() as u64;
        let passages: Vec<Completed> = done
            .into_iter()
            .map(|p| {
                let passage = complete(p, &self.smoother, self.systematic_sigma_m);
                let summary = passage.summary(&self.bridge);
                Completed { passage, summary }
            })
            .collect();
        self.counts.passages += passages.len() as u64;
        self.counts.records += passages
            .iter()
            .map(|c| c.passage.records.len() as u64)
            .sum::<u64>();
        Output {
            dropped,
            passages,
            moved: true,
        }
    }
}
