//! The recording of the camera messages as they arrive, for
//! `deckwatch-aggregator merge`.

use std::path::Path;

use anyhow::Result;

use super::Appender;

/// `<out>/messages.jsonl`: every camera message received, one per line,
/// in the order they arrived (bytes that are not UTF-8 replaced).
pub struct Recorder(Appender);

impl Recorder {
    /// Creates (truncates) `<out>/messages.jsonl`.
    pub fn create(out: &Path) -> Result<Self> {
        Ok(Self(Appender::create(out.join("messages.jsonl"), None)?))
    }

    pub fn record(&mut self, bytes: &[u8]) -> Result<()> {
        self.0.line(&String::from_utf8_lossy(bytes))
    }
}
