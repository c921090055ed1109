//! The output directory's files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use std::collections::BTreeMap;

use deckwatch_proto::fused::{twelve_from_fused, write_fused_line, FUSED_HEADER};
use deckwatch_proto::message::PassageMessage;
use deckwatch_proto::truth::write_twelve;

use super::parquet::write_fused_parquet;
use super::Appender;
use crate::chain::Completed;

/// The passages table: one line per completed passage (lists inside a
/// cell are separated by `;`).
pub const PASSAGES_HEADER: &str = "vehicle,class,direction,lane_entry,lane_exit,entry_ns,exit_ns,\
speed_m_s,axles,axle_spacing_m,cameras,points";

/// Passage `m` as a line of the passages table ([`PASSAGES_HEADER`]).
pub fn passage_line(m: &PassageMessage) -> String {
    let spacing: Vec<String> = m
        .axle_spacing_m
        .iter()
        .map(|d| d.map_or_else(String::new, |d| format!("{d:.3}")))
        .collect();
    format!(
        "{},{},{},{},{},{},{},{:.3},{},{},{},{}",
        m.vehicle,
        m.class,
        m.direction,
        m.lane_entry.as_deref().unwrap_or(""),
        m.lane_exit.as_deref().unwrap_or(""),
        m.entry_ns,
        m.exit_ns,
        m.speed_m_s,
        m.axles,
        spacing.join(";"),
        m.cameras.join(";"),
        m.points
    )
}

/// The file sinks of an output directory: `tires.csv`, `passages.csv`,
/// `passages.jsonl`, and per passage its Parquet table and, for a
/// tri-axle vehicle, the thesis's 12 columns.
pub struct Files {
    /// `<out>/passages`.
    dir: PathBuf,
    /// The output period (GPS ns) of the 12-column table.
    period_ns: i64,
    tires: Appender,
    passages: Appender,
    jsonl: Appender,
}

/// The appended tables, by file name.
const TIRES: &str = "tires.csv";
const PASSAGES: &str = "passages.csv";
const PASSAGES_JSONL: &str = "passages.jsonl";

impl Files {
    /// The files under `out` (created empty), the 12-column table at
    /// `period_ns`.
    pub fn create(out: &Path, period_ns: i64) -> Result<Self> {
        let dir = Self::passages_dir(out)?;
        let header = FUSED_HEADER.join(",");
        Ok(Self {
            period_ns,
            tires: Appender::create(out.join(TIRES), Some(&header))?,
            passages: Appender::create(out.join(PASSAGES), Some(PASSAGES_HEADER))?,
            jsonl: Appender::create(out.join(PASSAGES_JSONL), None)?,
            dir,
        })
    }

    /// The files under `out` to be appended to, each cut back first to
    /// its length in `lengths` ([`Files::lengths`]) where it has one.
    pub fn open(out: &Path, period_ns: i64, lengths: &BTreeMap<String, u64>) -> Result<Self> {
        let dir = Self::passages_dir(out)?;
        let header = FUSED_HEADER.join(",");
        let open = |name: &str, header: Option<&str>| {
            Appender::open(out.join(name), header, lengths.get(name).copied())
        };
        Ok(Self {
            period_ns,
            tires: open(TIRES, Some(&header))?,
            passages: open(PASSAGES, Some(PASSAGES_HEADER))?,
            jsonl: open(PASSAGES_JSONL, None)?,
            dir,
        })
    }

    fn passages_dir(out: &Path) -> Result<PathBuf> {
        let dir = out.join("passages");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(dir)
    }

    /// The appended tables' lengths, once on disk, by file name.
    pub fn lengths(&mut self) -> Result<BTreeMap<String, u64>> {
        Ok(BTreeMap::from([
            (TIRES.to_string(), self.tires.synced_len()?),
            (PASSAGES.to_string(), self.passages.synced_len()?),
            (PASSAGES_JSONL.to_string(), self.jsonl.synced_len()?),
        ]))
    }

    /// The highest vehicle id in `out`'s passages table, if it has one: a
    /// run without a journal there goes on after it.
    pub fn last_vehicle(out: &Path) -> Result<Option<u64>> {
        let path = out.join(PASSAGES);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        Ok(text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
            .max())
    }

    /// Writes completed passage `c` to every file.
    pub fn write(&mut self, c: &Completed) -> Result<()> {
        let (p, m) = (&c.passage, &c.summary);
        self.tires.write(|w| {
            p.records
                .iter()
                .try_for_each(|r| write_fused_line(&mut *w, r))
        })?;
        self.passages.line(&passage_line(m))?;
        self.jsonl.line(&serde_json::to_string(m)?)?;
        let stem = self.dir.join(format!("vehicle-{}", p.vehicle));
        write_fused_parquet(&stem.with_extension("parquet"), &p.records)?;
        if m.axles == 3 {
            let (_, rows) = twelve_from_fused(&p.records, p.vehicle, self.period_ns);
            let path = self.dir.join(format!("vehicle-{}-12.csv", p.vehicle));
            let tmp = path.with_extension("csv.tmp");
            write_twelve(&tmp, &rows)?;
            std::fs::rename(&tmp, &path)
                .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
        }
        Ok(())
    }
}
