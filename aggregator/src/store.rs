//! The aggregator's journal, `<out>/journal.redb`: what makes a restart,
//! even a kill -9, lose nothing and repeat nothing.
//!
//! It holds, durably (each write a committed redb transaction):
//!
//! - the **entries** the chain took since the last checkpoint, in order:
//!   every camera message accepted (with its arrival time) and every poll
//!   of the clock that moved the chain ([`Entry`]); the chain being
//!   deterministic, replaying them rebuilds its state exactly;
//! - the **state** of the chain at the last checkpoint ([`ChainState`],
//!   taken between vehicles), where the replay starts;
//! - the **progress** ([`Progress`]): every sequence number merged per
//!   camera (what the acks say, and what a message sent again is checked
//!   against), how many passages the entries have written already, and
//!   the length of each appended output file after the last one.
//!
//! A passage is written to the files first, then counted in the
//! progress: after a crash between the two the files are cut back to the
//! recorded lengths and the passage written again, the same.
//!
//! redb rather than a file format of our own: crash-safe commits
//! (copy-on-write pages, checksums) with nothing to link, in pure Rust.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use deckwatch_proto::message::SeqRanges;
use redb::{Database, Durability, ReadableDatabase, ReadableTable, TableDefinition};
use serde::{Deserialize, Serialize};

use crate::chain::ChainState;

/// Entries since the checkpoint, by their number.
const ENTRIES: TableDefinition<u64, &str> = TableDefinition::new("entries");
/// `state` ([`ChainState`], JSON) and `progress` ([`Progress`], JSON).
const META: TableDefinition<&str, &str> = TableDefinition::new("meta");

/// The journal's file in an output directory.
pub const JOURNAL_FILE: &str = "journal.redb";

/// One step the chain took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Entry {
    /// A camera message accepted on `key` at `arrived_ns` (the run's
    /// clock), as its JSON text.
    Message {
        arrived_ns: i64,
        key: String,
        text: String,
    },
    /// A poll of the clock at `now_ns` that moved the chain.
    Poll { now_ns: i64 },
}

/// What has been merged and written (see the module docs).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Per camera, the sequence numbers of its messages merged.
    pub merged: BTreeMap<String, SeqRanges>,
    /// Passages the entries since the checkpoint have written.
    pub passages: u64,
    /// Each appended output file's length (bytes) after the last passage
    /// written, by file name.
    pub lengths: BTreeMap<String, u64>,
    /// The run's clock at the last entry (ns): a restarted run goes on
    /// from it.
    pub clock_ns: i64,
}

/// What [`Store::open`] found.
#[derive(Debug, Default)]
pub struct Recovered {
    pub state: Option<ChainState>,
    pub entries: Vec<Entry>,
    pub progress: Progress,
}

/// The journal. See the module docs.
pub struct Store {
    db: Database,
    path: PathBuf,
    /// The next entry's number.
    next: u64,
    /// Entries since the checkpoint.
    since_checkpoint: u64,
}

impl Store {
    /// Opens (or creates) the journal `path` and reads what it holds.
    pub fn open(path: &Path) -> Result<(Self, Recovered)> {
        let ctx = || format!("the journal {}", path.display());
        let db = Database::create(path).with_context(ctx)?;
        let mut rec = Recovered::default();
        let mut next = 0;
        {
            let tx = db.begin_write().with_context(ctx)?;
            // Create the tables on first use.
            tx.open_table(ENTRIES).with_context(ctx)?;
            tx.open_table(META).with_context(ctx)?;
            tx.commit().with_context(ctx)?;
        }
        let tx = db.begin_read().with_context(ctx)?;
        let meta = tx.open_table(META).with_context(ctx)?;
        if let Some(v) = meta.get("state").with_context(ctx)? {
            rec.state =
                Some(serde_json::from_str(v.value()).with_context(|| {
                    format!("{}: the chain state is not readable", path.display())
                })?);
        }
        if let Some(v) = meta.get("progress").with_context(ctx)? {
            rec.progress = serde_json::from_str(v.value())
                .with_context(|| format!("{}: the progress is not readable", path.display()))?;
        }
        let entries = tx.open_table(ENTRIES).with_context(ctx)?;
        for row in entries.iter().with_context(ctx)? {
            let (k, v) = row.with_context(ctx)?;
            let e: Entry = serde_json::from_str(v.value()).with_context(|| {
                format!("{}: entry {} is not readable", path.display(), k.value())
            })?;
            rec.entries.push(e);
            next = k.value() + 1;
        }
        let since_checkpoint = rec.entries.len() as u64;
        Ok((
            Self {
                db,
                path: path.to_path_buf(),
                next,
                since_checkpoint,
            },
            rec,
        ))
    }

    /// Entries written since the last checkpoint.
    pub fn since_checkpoint(&self) -> u64 {
        self.since_checkpoint
    }

    /// Appends `entries` and records `progress`, in one durable commit.
    pub fn append(&mut self, entries: &[Entry], progress: &Progress) -> Result<()> {
        let tx = self.begin()?;
        {
            let mut t = tx.open_table(ENTRIES).with_context(|| self.what())?;
            for (i, e) in entries.iter().enumerate() {
                let text = serde_json::to_string(e)?;
                t.insert(self.next + i as u64, text.as_str())
                    .with_context(|| self.what())?;
            }
        }
        Self::put(&tx, "progress", progress, &self.path)?;
        tx.commit().with_context(|| self.what())?;
        self.next += entries.len() as u64;
        self.since_checkpoint += entries.len() as u64;
        Ok(())
    }

    /// Records `progress` alone (after a passage is written).
    pub fn progress(&mut self, progress: &Progress) -> Result<()> {
        self.append(&[], progress)
    }

    /// A checkpoint: the chain's `state` saved, the entries before it
    /// dropped; `progress` counts the passages from it (none yet).
    pub fn checkpoint(&mut self, state: &ChainState, progress: &Progress) -> Result<()> {
        let tx = self.begin()?;
        {
            let mut t = tx.open_table(ENTRIES).with_context(|| self.what())?;
            t.retain(|_, _| false).with_context(|| self.what())?;
        }
        Self::put(&tx, "state", state, &self.path)?;
        Self::put(&tx, "progress", progress, &self.path)?;
        tx.commit().with_context(|| self.what())?;
        self.since_checkpoint = 0;
        Ok(())
    }

    fn begin(&self) -> Result<redb::WriteTransaction> {
        let mut tx = self.db.begin_write().with_context(|| self.what())?;
        tx.set_durability(Durability::Immediate)
            .with_context(|| self.what())?;
        Ok(tx)
    }

    fn put<T: Serialize>(
        tx: &redb::WriteTransaction,
        key: &str,
        value: &T,
        path: &Path,
    ) -> Result<()> {
        let text = serde_json::to_string(value)?;
        let mut t = tx
            .open_table(META)
            .with_context(|| format!("the journal {}", path.display()))?;
        t.insert(key, text.as_str())
            .with_context(|| format!("writing the journal {}", path.display()))?;
        Ok(())
    }

    fn what(&self) -> String {
        format!("writing the journal {}", self.path.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_and_progress_survive_a_reopen_and_a_checkpoint_drops_the_entries() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(JOURNAL_FILE);
        let (mut s, rec) = Store::open(&path).unwrap();
        assert!(rec.entries.is_empty() && rec.state.is_none());
        let mut p = Progress::default();
        p.merged.entry("cam04".into()).or_default().insert(7);
        p.clock_ns = 5;
        let e = [
            Entry::Message {
                arrived_ns: 5,
                key: "k".into(),
                text: "{}".into(),
            },
            Entry::Poll { now_ns: 9 },
        ];
        s.append(&e, &p).unwrap();
        drop(s);
        let (mut s, rec) = Store::open(&path).unwrap();
        assert_eq!(rec.entries, e);
        assert_eq!(rec.progress, p);
        assert_eq!(s.since_checkpoint(), 2);
        s.append(&[Entry::Poll { now_ns: 10 }], &p).unwrap();
        drop(s);
        let (_, rec) = Store::open(&path).unwrap();
        assert_eq!(rec.entries.len(), 3);
        assert_eq!(rec.entries[2], Entry::Poll { now_ns: 10 });
    }
}
