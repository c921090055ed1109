//! Publishing over Zenoh: the `tires` message of every processed frame and
//! the periodic `status`, on the keys of `deckwatch_proto::message`.
//!
//! Publishers are declared once, JSON-encoded (`application/json`),
//! reliable (Zenoh's default), with congestion control `Block` (a slow link slows the node
//! rather than dropping messages silently).
//!
//! **Nothing is put before a subscriber matches.** Zenoh drops samples put
//! while no route to a subscriber exists, silently. So the [`Outbox`] asks
//! the publisher's matching status before each put: while nobody matches,
//! messages wait in a backlog and go out, in order, as soon as a subscriber
//! appears. In replay the backlog is unbounded and the node waits up to
//! `wait_for_subscriber_s` for a first subscriber (then fails), because
//! replay must not lose frames; live, the backlog holds `backlog` messages
//! and drops (and counts) the oldest beyond that. This was chosen over
//! Zenoh's publisher cache (zenoh-ext's advanced publisher) because it
//! needs no cooperation from the subscriber and costs no second crate; an
//! aggregator restart is covered the same way: the backlog fills while it
//! is gone.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Why publishing failed.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    #[error(transparent)]
    Config(#[from] deckwatch_proto::transport::LinkError),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("no subscriber matched {key} within {seconds} s")]
    NoSubscriber { key: String, seconds: f64 },
}

fn zerr(e: impl std::fmt::Display) -> PublishError {
    PublishError::Zenoh(e.to_string())
}

/// The `[publish]` section of the node's config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PublishParams {
    /// Replay: messages are held (not put) until a subscriber matches, for
    /// at most this long (s, default 30); then replay fails.
    pub wait_for_subscriber_s: f64,
    /// Live: messages held while no subscriber matches (default 900, 30 s
    /// at 30 fps); the oldest are dropped and counted beyond it.
    pub backlog: usize,
    /// Seconds between `status` messages (default 5).
    pub status_every_s: f64,
}

impl Default for PublishParams {
    fn default() -> Self {
        Self {
            wait_for_subscriber_s: 30.0,
            backlog: 900,
            status_every_s: 5.0,
        }
    }
}

/// What the outbox does while no subscriber matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hold {
    /// Keep everything; wait this long for the first subscriber, then fail.
    Replay { first_wait: Duration },
    /// Keep the newest `n`.
    Live { n: usize },
}

/// A declared publisher with its backlog.
pub struct Outbox {
    key: String,
    publisher: zenoh::pubsub::Publisher<'static>,
    hold: Hold,
    backlog: VecDeque<Vec<u8>>,
    /// Kept current by a matching listener (asking the publisher's
    /// matching status on every put costs more than the put).
    matching: Arc<AtomicBool>,
    last_asked: Instant,
    matched_once: bool,
    created: Instant,
    pub dropped: u64,
    pub sent: u64,
}

impl Outbox {
    pub fn declare(session: &zenoh::Session, key: &str, hold: Hold) -> Result<Self, PublishError> {
        let publisher = session
            .declare_publisher(key.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr)?;
        let matching = Arc::new(AtomicBool::new(false));
        let m = matching.clone();
        publisher
            .matching_listener()
            .callback(move |s| m.store(s.matching(), Ordering::Relaxed))
            .background()
            .wait()
            .map_err(zerr)?;
        let now = publisher.matching_status().wait().map_err(zerr)?.matching();
        matching.fetch_or(now, Ordering::Relaxed);
        Ok(Self {
            key: key.into(),
            publisher,
            hold,
            backlog: VecDeque::new(),
            matching,
            last_asked: Instant::now(),
            matched_once: false,
            created: Instant::now(),
            dropped: 0,
            sent: 0,
        })
    }

    /// Whether a subscriber matches: the listener's view, checked against
    /// the publisher's own status at most once a second while it says no.
    fn matching(&mut self) -> Result<bool, PublishError> {
        if self.matching.load(Ordering::Relaxed) {
            return Ok(true);
        }
        if self.last_asked.elapsed() >= Duration::from_secs(1) {
            self.last_asked = Instant::now();
            let now = self
                .publisher
                .matching_status()
                .wait()
                .map_err(zerr)?
                .matching();
            self.matching.fetch_or(now, Ordering::Relaxed);
            return Ok(now);
        }
        Ok(false)
    }

    pub fn backlog(&self) -> usize {
        self.backlog.len()
    }

    /// Queues `bytes` and sends what can be sent.
    pub fn put(&mut self, bytes: Vec<u8>) -> Result<(), PublishError> {
        self.backlog.push_back(bytes);
        if let Hold::Live { n } = self.hold {
            while self.backlog.len() > n.max(1) {
                self.backlog.pop_front();
                self.dropped += 1;
            }
        }
        self.flush()
    }

    /// Sends the backlog if a subscriber matches. In replay, waits for the
    /// first subscriber (and later ones, if they all go away).
    pub fn flush(&mut self) -> Result<(), PublishError> {
        if self.backlog.is_empty() {
            return Ok(());
        }
        let mut matched = self.matching()?;
        if let Hold::Replay { first_wait } = self.hold {
            let start = Instant::now();
            while !matched {
                let waited = if self.matched_once {
                    start.elapsed()
                } else {
                    self.created.elapsed()
                };
                if waited >= first_wait {
                    return Err(PublishError::NoSubscriber {
                        key: self.key.clone(),
                        seconds: first_wait.as_secs_f64(),
                    });
                }
                std::thread::sleep(Duration::from_millis(20));
                matched = self.matching()?;
            }
        }
        if !matched {
            return Ok(());
        }
        self.matched_once = true;
        while let Some(b) = self.backlog.pop_front() {
            self.publisher.put(b).wait().map_err(zerr)?;
            self.sent += 1;
        }
        Ok(())
    }
}
