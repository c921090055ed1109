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
//! written whole, under a temporary name, then renamed. A running
//! aggregator appends to the tables it finds (their lengths recorded in
//! its journal, [`crate::store`]) and never overwrites a passage's files:
//! vehicle ids go on from the last one used.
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
pub use record::{Recorder, MESSAGES};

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
        Self::start(path, file, header)
    }

    /// Opens `path` to append to it: created (with `header`) when missing
    /// or empty; otherwise its first line must be `header`, and with
    /// `keep` it is cut back to that many bytes first (what was written
    /// after the last record the journal holds: a write a crash tore).
    fn open(path: PathBuf, header: Option<&str>, keep: Option<u64>) -> Result<Self> {
        let ctx = || format!("opening {}", path.display());
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(&path)
            .with_context(ctx)?;
        let len = file.metadata().with_context(ctx)?.len();
        if len == 0 {
            return Self::start(path, file, header);
        }
        if let Some(h) = header {
            let mut first = String::new();
            std::io::BufRead::read_line(&mut std::io::BufReader::new(&mut file), &mut first)
                .with_context(ctx)?;
            if first.trim_end() != h {
                anyhow::bail!(
                    "{}: its first line is not this table's header (\"{}\"): move it away",
                    path.display(),
                    h
                );
            }
        }
        if let Some(keep) = keep {
            if len < keep {
                anyhow::bail!(
                    "{} is {len} bytes, shorter than the {keep} the journal says were written: \
                     it was cut or replaced while the aggregator was down",
                    path.display()
                );
            }
            if len > keep {
                tracing::warn!(file = %path.display(), bytes = len - keep, "cutting back a torn write");
                file.set_len(keep).with_context(ctx)?;
            }
        }
        Ok(Self {
            path,
            file: std::io::BufWriter::new(file),
        })
    }

    fn start(path: PathBuf, file: std::fs::File, header: Option<&str>) -> Result<Self> {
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
        self.write(|w| writeln!(w, "{text}"))
    }

    /// Writes what `f` writes, then flushes.
    fn write(&mut self, f: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> Result<()> {
        f(&mut self.file)
            .and_then(|()| self.file.flush())
            .with_context(|| format!("writing {}", self.path.display()))
    }

    /// Its length after everything written reached the disk.
    fn synced_len(&mut self) -> Result<u64> {
        let ctx = || format!("syncing {}", self.path.display());
        self.file.flush().with_context(ctx)?;
        let f = self.file.get_ref();
        f.sync_data().with_context(ctx)?;
        Ok(f.metadata().with_context(ctx)?.len())
    }
}
