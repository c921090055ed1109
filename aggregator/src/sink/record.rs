//! The recording of the camera messages as they arrive, for
//! `deckwatch-aggregator merge`.

use std::path::Path;

use anyhow::Result;

use super::Appender;

/// The recording's file name.
pub const MESSAGES: &str = "messages.jsonl";

/// `<out>/messages.jsonl`: every camera message received, one per line,
/// in the order they arrived (bytes that are not UTF-8 replaced).
pub struct Recorder(Appender);

impl Recorder {
    /// Creates (truncates) `<out>/messages.jsonl`.
    pub fn create(out: &Path) -> Result<Self> {
        Ok(Self(Appender::create(out.join(MESSAGES), None)?))
    }

    /// Opens `<out>/messages.jsonl` to append, cut back to `keep` bytes.
    pub fn open(out: &Path, keep: Option<u64>) -> Result<Self> {
        Ok(Self(Appender::open(out.join(MESSAGES), None, keep)?))
    }

    /// Its length once on disk.
    pub fn synced_len(&mut self) -> Result<u64> {
        self.0.synced_len()
    }

    pub fn record(&mut self, bytes: &[u8]) -> Result<()> {
        self.0.line(&String::from_utf8_lossy(bytes))
    }
}
