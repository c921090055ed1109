//! A live node's spool: the `tires` messages sent and not yet
//! acknowledged, on disk (redb, `<dir>/<camera>.redb`), so that a node
//! restarted — after a crash, a power cut, an update — sends them again.
//! The [`crate::publish::Outbox`] keeps its backlog here as well as in
//! memory: a message goes in when it is first queued, out when an ack
//! lists it or a limit drops it.
//!
//! Writes are committed without waiting for the disk, and made durable at
//! most once a second ([`SYNC_EVERY`]): an SD card would not keep up with
//! 30 synchronous commits a second, and what a crash can take is the last
//! second, which was published already.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use redb::{Database, Durability, ReadableDatabase, ReadableTable, TableDefinition};

/// seq → (queued at, Unix ns; the message's bytes).
const MESSAGES: TableDefinition<u64, (i64, &[u8])> = TableDefinition::new("messages");

/// How often at most a commit waits for the disk.
pub const SYNC_EVERY: Duration = Duration::from_secs(1);

/// Why the spool failed.
#[derive(Debug, thiserror::Error)]
#[error("the spool {path}: {message}")]
pub struct SpoolError {
    pub path: PathBuf,
    pub message: String,
}

impl SpoolError {
    fn at(path: &Path, e: &dyn std::fmt::Display) -> Self {
        Self {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
}

/// A message the spool holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Spooled {
    pub seq: u64,
    /// When it was queued (Unix ns).
    pub queued_ns: i64,
    pub bytes: Vec<u8>,
}

/// The spool. See the module docs.
pub struct Spool {
    db: Database,
    path: PathBuf,
    synced: Instant,
}

/// The time now, Unix ns.
pub fn unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

impl Spool {
    /// Opens (or creates) camera `camera`'s spool in `dir`, and returns
    /// what it holds, in sequence order.
    pub fn open(dir: &Path, camera: &str) -> Result<(Self, Vec<Spooled>), SpoolError> {
        let path = dir.join(format!("{camera}.redb"));
        let err = |e: &dyn std::fmt::Display| SpoolError::at(&path, e);
        std::fs::create_dir_all(dir).map_err(|e| err(&e))?;
        let db = Database::create(&path).map_err(|e| err(&e))?;
        let tx = db.begin_write().map_err(|e| err(&e))?;
        tx.open_table(MESSAGES).map_err(|e| err(&e))?;
        tx.commit().map_err(|e| err(&e))?;
        let mut held = Vec::new();
        {
            let tx = db.begin_read().map_err(|e| err(&e))?;
            let t = tx.open_table(MESSAGES).map_err(|e| err(&e))?;
            for row in t.iter().map_err(|e| err(&e))? {
                let (k, v) = row.map_err(|e| err(&e))?;
                let (queued_ns, bytes) = v.value();
                held.push(Spooled {
                    seq: k.value(),
                    queued_ns,
                    bytes: bytes.to_vec(),
                });
            }
        }
        Ok((
            Self {
                db,
                path,
                synced: Instant::now(),
            },
            held,
        ))
    }

    /// Adds `add` and removes `remove`, in one commit.
    pub fn update(&mut self, add: &[&Spooled], remove: &[u64]) -> Result<(), SpoolError> {
        if add.is_empty() && remove.is_empty() {
            return Ok(());
        }
        let err = |e: &dyn std::fmt::Display| SpoolError::at(&self.path, e);
        let mut tx = self.db.begin_write().map_err(|e| err(&e))?;
        let sync = self.synced.elapsed() >= SYNC_EVERY;
        tx.set_durability(if sync {
            Durability::Immediate
        } else {
            Durability::None
        })
        .map_err(|e| err(&e))?;
        {
            let mut t = tx.open_table(MESSAGES).map_err(|e| err(&e))?;
            for s in add {
                t.insert(s.seq, (s.queued_ns, s.bytes.as_slice()))
                    .map_err(|e| err(&e))?;
            }
            for seq in remove {
                t.remove(seq).map_err(|e| err(&e))?;
            }
        }
        tx.commit().map_err(|e| err(&e))?;
        if sync {
            self.synced = Instant::now();
        }
        Ok(())
    }

    /// Makes every commit so far durable (at a clean stop).
    pub fn sync(&mut self) -> Result<(), SpoolError> {
        let err = |e: &dyn std::fmt::Display| SpoolError::at(&self.path, e);
        let mut tx = self.db.begin_write().map_err(|e| err(&e))?;
        tx.set_durability(Durability::Immediate)
            .map_err(|e| err(&e))?;
        tx.commit().map_err(|e| err(&e))?;
        self.synced = Instant::now();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_is_added_and_not_removed_is_there_after_a_reopen() {
        let dir = tempfile::tempdir().unwrap();
        let (mut s, held) = Spool::open(dir.path(), "cam04").unwrap();
        assert!(held.is_empty());
        let m = |seq| Spooled {
            seq,
            queued_ns: seq as i64 * 10,
            bytes: format!("m{seq}").into_bytes(),
        };
        let (a, b, c) = (m(1), m(2), m(3));
        s.update(&[&a, &b], &[]).unwrap();
        s.update(&[&c], &[1]).unwrap();
        s.sync().unwrap();
        drop(s);
        let (_, held) = Spool::open(dir.path(), "cam04").unwrap();
        assert_eq!(held, vec![b, c]);
    }
}
