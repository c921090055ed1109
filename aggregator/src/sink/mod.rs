//! The sinks: what the chain's output ([`crate::chain::Output`]) is
//! written to and published on.
//!
//! | where | what | sink |
//! |---|---|---|
//! | `<out>/tires.csv` | the fused long table, every passage appended | [`Files`] |
//! | `<out>/passages.csv` | one line per passage: class, direction, lanes, times, speed, axles | [`Files`] |
//! | `<out>/passages.jsonl` | the same with the speed profile: one [`PassageMessage`] per line | [`Files`] |
//! | `<out>/passages/vehicle-<id>.parquet` | the passage's long table as Parquet ([`parquet`]) | [`Files`] |
//! | `<out>/passages/vehicle-<id>-12.csv` | tri-axle vehicles: the thesis's 12 columns, one row per output period from `entry_ns` | [`Files`] |
//! | `deckwatch/<bridge>/fused/tires` | [`FusedTiresMessage`]s (the passage's points, in parts) | [`Publisher`] |
//! | `deckwatch/<bridge>/fused/vehicles` | the [`PassageMessage`], after its points | [`Publisher`] |
//! | `<out>/messages.jsonl` | with `record_messages`: every camera message as it arrived | [`Recorder`] |
//!
//! Files are flushed passage by passage; the per-passage files are
//! written whole, under a temporary name, then renamed.
//!
//! [`PassageMessage`]: deckwatch_proto::message::PassageMessage
//! [`FusedTiresMessage`]: deckwatch_proto::message::FusedTiresMessage

mod files;
pub mod parquet;
mod publish;
mod record;

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};

pub use files::{passage_line, Files, PASSAGES_HEADER};
pub use publish::Publisher;
pub use record::Recorder;

/// An appending text file, flushed line by line.
struct Appender {
    path: PathBuf,
    file: std::io::BufWriter<std::fs::File>,
}

impl Appender {
    /// Creates (truncates) `path`, with a first line `header`.
    fn create(path: PathBuf, header: Option<&str>) -> Result<Self> {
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
