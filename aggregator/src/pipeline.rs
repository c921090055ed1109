//! The chain ([`crate::chain`]) and its sinks ([`crate::sink`]) driven
//! together: what `run` does with each message from Zenoh, and
//! [`merge_file`] with each recorded one.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use anyhow::{bail, Context, Result};
use deckwatch_proto::message::SeqRanges;

use crate::chain::{Chain, ChainState, Counts, Output};
use crate::config::AggregatorConfig;
use crate::sink::{Files, Publisher, Recorder, MESSAGES};
use crate::store::{Entry, Progress, Store, JOURNAL_FILE};

/// What a run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Report {
    /// The chain's counts.
    pub counts: Counts,
    /// Fused messages published (points parts and passage records).
    pub published: u64,
    /// Messages dropped as merged already, per camera.
    pub duplicates: BTreeMap<String, u64>,
}

/// A chain with its sinks: the output files, optionally the Zenoh
/// publisher, the recording of the messages and the journal.
pub struct Pipeline {
    chain: Chain,
    files: Files,
    /// `None` offline ([`merge_file`]).
    publisher: Option<Publisher>,
    /// `<out>/messages.jsonl` when recording.
    recorder: Option<Recorder>,
    /// `None` offline.
    journal: Option<Journal>,
    /// Messages dropped because their (camera, seq) was merged already,
    /// per camera.
    duplicates: BTreeMap<String, u64>,
}

/// A message as it arrived.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrival {
    /// The Zenoh key it came on.
    pub key: String,
    pub bytes: Vec<u8>,
    /// When, on the run's clock (ns).
    pub at_ns: i64,
    /// When, on the aggregator's UTC clock (ns), if it is to be checked
    /// against it ([`crate::admit::Admission::check_clock`]).
    pub utc_ns: Option<i64>,
}

/// The journal and what it records ([`crate::store`]).
struct Journal {
    store: Store,
    /// [`CHECKPOINT_ENTRIES`].
    checkpoint_every: u64,
    progress: Progress,
    /// Passages the replay of the entries gives that are written already.
    skip: u64,
    /// Cameras whose merged sequence numbers are to be acknowledged.
    to_ack: BTreeSet<String>,
}

/// The chain of `cfg`, from `state` where there is one.
fn chain_of(cfg: &AggregatorConfig, state: Option<ChainState>) -> Chain {
    let (bridge, admit, align, merge, smooth) = (
        &cfg.aggregator.bridge,
        cfg.admit.clone(),
        cfg.align_params(),
        cfg.merge.clone(),
        cfg.smooth.clone(),
    );
    match state {
        Some(s) => Chain::restore(bridge, admit, align, merge, smooth, s),
        None => Chain::new(bridge, admit, align, merge, smooth),
    }
}

/// A checkpoint is taken, between vehicles, once this many entries have
/// been journaled since the last: it bounds the replay at a restart.
const CHECKPOINT_ENTRIES: u64 = 3000;

impl Pipeline {
    /// The chain of `cfg` writing into its output directory (its files
    /// created empty; `messages.jsonl` too when `record` is set), with no
    /// journal: the offline merge.
    pub fn create(cfg: &AggregatorConfig, record: bool) -> Result<Self> {
        let out = &cfg.aggregator.out;
        let files = Files::create(out, cfg.merge.period_ns)?;
        let recorder = if record {
            Some(Recorder::create(out)?)
        } else {
            None
        };
        Ok(Self {
            chain: chain_of(cfg, None),
            files,
            publisher: None,
            recorder,
            journal: None,
            duplicates: BTreeMap::new(),
        })
    }

    /// The chain of `cfg` on its output directory as the service runs it:
    /// journaled (`<out>/journal.redb`), its files appended to. What the
    /// journal holds is replayed first, so the chain is where it was when
    /// the last run stopped, however it stopped; the passages the replay
    /// completes that are not in the files yet are written. Returns the
    /// pipeline and the run's clock to go on from (ns).
    pub fn open(cfg: &AggregatorConfig) -> Result<(Self, i64)> {
        let out = &cfg.aggregator.out;
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let (store, rec) = Store::open(&out.join(JOURNAL_FILE))?;
        let fresh =
            rec.state.is_none() && rec.entries.is_empty() && rec.progress == Progress::default();
        let mut chain = chain_of(cfg, rec.state);
        if fresh {
            // Output from a run without a journal: go on after it.
            if let Some(last) = Files::last_vehicle(out)? {
                tracing::info!(last, "continuing the vehicle ids of the output found");
                chain.resume_vehicles_at(last + 1);
            }
        }
        let lengths = &rec.progress.lengths;
        let files = Files::open(out, cfg.merge.period_ns, lengths)?;
        let recorder = if cfg.aggregator.record_messages {
            Some(Recorder::open(out, lengths.get(MESSAGES).copied())?)
        } else {
            None
        };
        let clock_ns = rec.progress.clock_ns;
        let mut p = Self {
            chain,
            files,
            publisher: None,
            recorder,
            journal: Some(Journal {
                store,
                checkpoint_every: CHECKPOINT_ENTRIES,
                skip: rec.progress.passages,
                progress: rec.progress,
                to_ack: BTreeSet::new(),
            }),
            duplicates: BTreeMap::new(),
        };
        if let Some(j) = &mut p.journal {
            // What the files hold now is what the journal's entries wrote
            // (a fresh journal: their headers, or an earlier run's output).
            for (name, len) in p.files.lengths()? {
                j.progress.lengths.entry(name).or_insert(len);
            }
            if let Some(r) = &mut p.recorder {
                if !j.progress.lengths.contains_key(MESSAGES) {
                    j.progress.lengths.insert(MESSAGES.into(), r.synced_len()?);
                }
            }
            match p.chain.state().filter(|_| fresh) {
                // The first state, with the vehicle ids it goes on from.
                Some(s) => j.store.checkpoint(&s, &j.progress)?,
                None => j.store.progress(&j.progress)?,
            }
        }
        let n = rec.entries.len();
        for e in rec.entries {
            let out = match e {
                Entry::Message {
                    arrived_ns,
                    key,
                    text,
                } => p.chain.message(&key, text.as_bytes(), arrived_ns),
                Entry::Poll { now_ns } => p.chain.poll(now_ns),
            };
            p.write(out)?;
        }
        if let Some(j) = &mut p.journal {
            if j.skip > 0 {
                bail!(
                    "{}: the journal says {} more passages were written than its entries give: \
                     it does not belong to this output or configuration",
                    out.display(),
                    j.skip
                );
            }
            j.to_ack = j.progress.merged.keys().cloned().collect();
        }
        if n > 0 {
            tracing::info!(entries = n, "journal replayed");
        }
        Ok((p, clock_ns))
    }

    /// Publishes every completed passage with `publisher` too.
    pub fn publish_with(&mut self, publisher: Publisher) {
        self.publisher = Some(publisher);
    }

    /// One message as it arrived on `key` (`arrived_ns` on the run's
    /// clock, with no clock to check it against) ([`Pipeline::messages`]).
    pub fn message(&mut self, key: &str, bytes: &[u8], arrived_ns: i64) -> Result<()> {
        self.messages(vec![Arrival {
            key: key.into(),
            bytes: bytes.to_vec(),
            at_ns: arrived_ns,
            utc_ns: None,
        }])
    }

    /// Messages as they arrived. Each is checked ([`crate::admit`]; its GPS
    /// time against the aggregator's clock where the arrival has it): one
    /// refused is counted and logged, and recorded as it came unless it
    /// was oversize or ahead of the clock; a message whose (camera, seq) is
    /// merged already is dropped and counted (and acknowledged again); the
    /// others recorded, journaled (one commit for all), then through the
    /// chain; what completed written.
    pub fn messages(&mut self, batch: Vec<Arrival>) -> Result<()> {
        let mut accepted = Vec::new();
        for Arrival {
            key,
            bytes,
            at_ns: at,
            utc_ns,
        } in batch
        {
            let Some(m) = self.chain.admit(Some(&key), &key, &bytes, at) else {
                if bytes.len() <= self.chain.admission().params().max_message_bytes {
                    if let Some(r) = &mut self.recorder {
                        r.record(&bytes)?;
                    }
                }
                continue;
            };
            if let Some(utc) = utc_ns {
                if let Err(r) = self.chain.admission().check_clock(&m, utc) {
                    self.chain.refuse(&r, at);
                    continue;
                }
            }
            if let Some(j) = &mut self.journal {
                let merged = j.progress.merged.entry(m.camera.clone()).or_default();
                j.to_ack.insert(m.camera.clone());
                if !merged.insert(m.sequence()) {
                    *self.duplicates.entry(m.camera.clone()).or_default() += 1;
                    continue;
                }
            }
            if let Some(r) = &mut self.recorder {
                r.record(&bytes)?;
            }
            accepted.push((key, bytes, m, at));
        }
        if accepted.is_empty() {
            return Ok(());
        }
        if let Some(j) = &mut self.journal {
            let entries: Vec<Entry> = accepted
                .iter()
                .map(|(key, bytes, _, at)| Entry::Message {
                    arrived_ns: *at,
                    key: key.clone(),
                    text: String::from_utf8_lossy(bytes).into_owned(),
                })
                .collect();
            j.progress.clock_ns = j
                .progress
                .clock_ns
                .max(accepted.iter().map(|a| a.3).max().unwrap_or(0));
            if let Some(r) = &mut self.recorder {
                j.progress.lengths.insert(MESSAGES.into(), r.synced_len()?);
            }
            j.store.append(&entries, &j.progress)?;
        }
        for (_, _, m, at) in accepted {
            let out = self.chain.push(m, at);
            self.write(out)?;
        }
        self.checkpoint()
    }

    /// A recorded message (the offline merge), `origin` naming its file
    /// and line: checked ([`crate::admit`]) and through the chain, not
    /// journaled.
    pub fn recorded(&mut self, origin: &str, bytes: &[u8], arrived_ns: i64) -> Result<()> {
        let out = self.chain.recorded(origin, bytes, arrived_ns);
        self.write(out)
    }

    /// Releases what the clock `now_ns` allows and writes what completed;
    /// a poll that moved the chain is journaled first.
    pub fn poll(&mut self, now_ns: i64) -> Result<()> {
        let out = self.chain.poll(now_ns);
        if out.moved {
            if let Some(j) = &mut self.journal {
                j.progress.clock_ns = j.progress.clock_ns.max(now_ns);
                j.store.append(&[Entry::Poll { now_ns }], &j.progress)?;
            }
        }
        self.write(out)?;
        self.checkpoint()
    }

    /// The acknowledgements due: for each camera heard from since the last
    /// call, every sequence number of it merged.
    pub fn take_acks(&mut self) -> Vec<(String, SeqRanges)> {
        let Some(j) = &mut self.journal else {
            return Vec::new();
        };
        std::mem::take(&mut j.to_ack)
            .into_iter()
            .filter_map(|c| Some((c.clone(), j.progress.merged.get(&c)?.clone())))
            .collect()
    }

    /// Sends the acknowledgements due ([`Pipeline::take_acks`]) with the
    /// publisher.
    pub fn acknowledge(&mut self) -> Result<()> {
        let acks = self.take_acks();
        if let Some(p) = &self.publisher {
            for (camera, merged) in acks {
                p.ack(&camera, merged)?;
            }
        }
        Ok(())
    }

    /// A checkpoint when one is due and the chain is between vehicles.
    fn checkpoint(&mut self) -> Result<()> {
        let Some(j) = &mut self.journal else {
            return Ok(());
        };
        if j.store.since_checkpoint() < j.checkpoint_every || j.skip > 0 {
            return Ok(());
        }
        if let Some(state) = self.chain.state() {
            j.progress.passages = 0;
            j.store.checkpoint(&state, &j.progress)?;
        }
        Ok(())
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
            duplicates: self.duplicates.clone(),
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
            if let Some(j) = &mut self.journal {
                if j.skip > 0 {
                    // Written before the restart.
                    j.skip -= 1;
                    continue;
                }
            }
            self.files.write(&c)?;
            if let Some(p) = &mut self.publisher {
                p.write(&c)?;
            }
            if let Some(j) = &mut self.journal {
                j.progress.passages += 1;
                let lengths = self.files.lengths()?;
                j.progress.lengths.extend(lengths);
                j.store.progress(&j.progress)?;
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
        let origin = format!("{name}:{}", i + 1);
        pipeline.recorded(&origin, line.as_bytes(), i as i64 * 1_000_000)?;
    }
    pipeline.finish()?;
    Ok(pipeline.report())
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use deckwatch_proto::message::TIRES_VERSION;
    use deckwatch_proto::Side;

    use super::*;
    use crate::merge::tests::kit::{Cam, Truck};
    use crate::sink::PASSAGES_HEADER;

    /// 2026-06-01, UTC ns: the messages' GPS times start there.
    const EPOCH_NS: i64 = 1_780_315_200_000_000_000;

    /// Two cameras facing each other over x 0–60 m; two trucks 7 s apart;
    /// 300 frames, the last marked as the end of each stream.
    fn messages() -> Vec<Arrival> {
        let a = Cam::new("a", Side::N, (0.0, 60.0)).noise(0.02);
        let b = Cam::new("b", Side::S, (0.0, 60.0)).noise(0.02);
        let mut out = Vec::new();
        for k in 0..300i64 {
            let trucks: Vec<Truck> = [(1, 5.0, 20.0, -1.8), (2, -135.0, 20.0, 1.8)]
                .into_iter()
                .filter(|t| (-20.0..80.0).contains(&(t.1 + t.2 * k as f64 / 30.0)))
                .collect();
            for cam in [a, b] {
                let mut m = cam.frame(k, &trucks);
                m.gps_ns += EPOCH_NS;
                m.end_of_stream = k == 299;
                out.push(Arrival {
                    key: format!("deckwatch/b/cam/{}/tires", m.camera),
                    bytes: m.encode(),
                    at_ns: out.len() as i64 * 1_000_000,
                    utc_ns: None,
                });
            }
        }
        out
    }

    fn config(out: &Path) -> AggregatorConfig {
        let text = format!(
            "[aggregator]\nbridge = \"b\"\ncameras = [\"a\", \"b\"]\nout = \"{}\"\nrecord_messages = true\n",
            out.display()
        );
        AggregatorConfig::from_toml(&text, &out.with_extension("toml")).unwrap()
    }

    /// Every output file under `out` but the journal, by relative path.
    fn files(out: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
        let mut f = BTreeMap::new();
        for dir in [out.to_path_buf(), out.join("passages")] {
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_file() && p.file_name().unwrap() != JOURNAL_FILE {
                    f.insert(
                        p.strip_prefix(out).unwrap().to_path_buf(),
                        std::fs::read(&p).unwrap(),
                    );
                }
            }
        }
        f
    }

    fn feed(p: &mut Pipeline, msgs: &[Arrival]) {
        for batch in msgs.chunks(7) {
            p.messages(batch.to_vec()).unwrap();
            let t = batch.last().unwrap().at_ns;
            p.poll(t).unwrap();
        }
    }

    #[test]
    fn a_run_stopped_anywhere_and_sent_everything_again_writes_what_an_uninterrupted_one_does() {
        let msgs = messages();
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole");
        let (mut p, _) = Pipeline::open(&config(&whole)).unwrap();
        feed(&mut p, &msgs);
        let r = p.report();
        assert_eq!(r.counts.passages, 2, "{r:?}");
        drop(p);
        let want = files(&whole);
        assert!(want.contains_key(Path::new("passages/vehicle-2.parquet")));

        // Stopped (dropped, as by kill -9) mid-passage, between the
        // passages, and after the first was written with a torn write
        // after it; checkpoints every 50 entries.
        for (n, stops) in [(0, vec![90usize]), (1, vec![250, 330, 331, 500])] {
            let out = dir.path().join(format!("stopped-{n}"));
            let mut sent = 0;
            for &stop in &stops {
                let (mut p, _) = Pipeline::open(&config(&out)).unwrap();
                p.journal.as_mut().unwrap().checkpoint_every = 50;
                // The node sends again what was not acknowledged: here
                // everything from the start.
                feed(&mut p, &msgs[..stop]);
                sent = stop;
                drop(p);
                // A write torn by the stop.
                {
                    use std::io::Write;
                    let mut f = std::fs::OpenOptions::new()
                        .append(true)
                        .open(out.join("tires.csv"))
                        .unwrap();
                    f.write_all(b"1780315200,7,dump_tr").unwrap();
                }
            }
            let (mut p, _) = Pipeline::open(&config(&out)).unwrap();
            p.journal.as_mut().unwrap().checkpoint_every = 50;
            feed(&mut p, &msgs);
            assert!(sent > 0);
            let dups: u64 = p.report().duplicates.values().sum();
            assert!(dups >= 90, "{dups} duplicates");
            drop(p);
            let (_, rec) = Store::open(&out.join(JOURNAL_FILE)).unwrap();
            assert!(rec.state.is_some(), "a checkpoint was taken");
            let got = files(&out);
            assert_eq!(
                got.keys().collect::<Vec<_>>(),
                want.keys().collect::<Vec<_>>()
            );
            for (k, v) in &want {
                assert!(got[k] == *v, "stops {stops:?}: {} differs", k.display());
            }
        }
    }

    #[test]
    fn output_found_without_a_journal_is_kept_and_its_vehicle_ids_go_on() {
        let msgs = messages();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        std::fs::create_dir_all(&out).unwrap();
        let old_passages =
            format!("{PASSAGES_HEADER}\n7,dump_truck,E,C,C,1,2,22.000,3,3.8;1.3,a;b,10\n");
        std::fs::write(out.join("passages.csv"), &old_passages).unwrap();
        let (mut p, _) = Pipeline::open(&config(&out)).unwrap();
        feed(&mut p, &msgs[..300]);
        drop(p);
        let (mut p, _) = Pipeline::open(&config(&out)).unwrap();
        feed(&mut p, &msgs);
        drop(p);
        let text = std::fs::read_to_string(out.join("passages.csv")).unwrap();
        assert!(text.starts_with(&old_passages), "{text}");
        let ids: Vec<&str> = text
            .lines()
            .skip(1)
            .filter_map(|l| l.split(',').next())
            .collect();
        assert_eq!(ids, ["7", "8", "9"]);
        assert!(out.join("passages/vehicle-9.parquet").is_file());
    }

    /// Every kind of bad message, sent among the real ones: the output is
    /// the same as without them, and each is counted under its cause.
    #[test]
    fn hostile_messages_change_nothing_and_are_counted() {
        use crate::admit::{Cause, OTHER_CAMERA};
        use deckwatch_proto::message::TiresMessage;

        const FRAME: i64 = 33_333_333;
        let cfg = |out: &Path| {
            let text = format!(
                "[aggregator]\nbridge = \"b\"\ncameras = [\"a\", \"b\", \"c\"]\nout = \"{}\"\n\
                 [align]\ndown_after_s = 2.0\n[admit]\ndeck_x_m = [0.0, 60.0]\ndeck_y_m = [-5.0, 5.0]\n",
                out.display()
            );
            AggregatorConfig::from_toml(&text, &out.with_extension("toml")).unwrap()
        };
        // The real messages at their pace, each checked against a clock
        // that reads its GPS time plus 50 ms.
        let real: Vec<Arrival> = messages()
            .into_iter()
            .enumerate()
            .map(|(i, mut a)| {
                let m = TiresMessage::decode(&a.key, &a.bytes).unwrap();
                a.at_ns = (i as i64 / 2) * FRAME;
                a.utc_ns = Some(m.gps_ns + 50_000_000);
                a
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let clean = dir.path().join("clean");
        let (mut p, _) = Pipeline::open(&cfg(&clean)).unwrap();
        feed(&mut p, &real);
        drop(p);
        let want = files(&clean);

        let template = real
            .iter()
            .map(|a| TiresMessage::decode(&a.key, &a.bytes).unwrap())
            .find(|m| {
                m.camera == "a"
                    && m.vehicles
                        .first()
                        .and_then(|v| v.tires.first())
                        .is_some_and(|t| t.world.is_some())
            })
            .unwrap();
        let key_a = "deckwatch/b/cam/a/tires".to_string();
        let hostile = |i: usize, key: &str, edit: &dyn Fn(&mut TiresMessage)| {
            let mut m = template.clone();
            m.seq = Some(1_000_000 + i as u64);
            edit(&mut m);
            (key.to_string(), m.encode())
        };
        let mut bad: Vec<(String, Vec<u8>, Cause)> = vec![
            (key_a.clone(), b"{not json".to_vec(), Cause::Malformed),
            (
                key_a.clone(),
                String::from_utf8(template.encode())
                    .unwrap()
                    .replace(&format!("\"{TIRES_VERSION}\""), "\"2.0\"")
                    .into_bytes(),
                Cause::Version,
            ),
            (key_a.clone(), vec![b' '; 1_100_000], Cause::Oversize),
        ];
        type Edit = fn(&mut TiresMessage);
        let edits: [(&str, Edit, Cause); 9] = [
            ("deckwatch/b/cam/cam99/tires", |_| {}, Cause::UnknownCamera),
            ("deckwatch/x/cam/a/tires", |_| {}, Cause::Key),
            (
                "deckwatch/b/cam/a/tires",
                |m| m.camera = "b".into(),
                Cause::Mismatch,
            ),
            (
                "deckwatch/b/cam/a/tires",
                |m| m.vehicles[0].class = "car\n9,9".into(),
                Cause::Text,
            ),
            (
                "deckwatch/b/cam/a/tires",
                |m| {
                    if let Some(w) = m.vehicles[0].tires[0].world.as_mut() {
                        w.x = 1e300;
                    }
                },
                Cause::Bounds,
            ),
            (
                "deckwatch/b/cam/a/tires",
                |m| {
                    if let Some(w) = m.vehicles[0].tires[0].world.as_mut() {
                        w.cov[0][0] = -0.01;
                    }
                },
                Cause::Bounds,
            ),
            (
                "deckwatch/b/cam/a/tires",
                |m| m.gps_ns = i64::MIN,
                Cause::Bounds,
            ),
            // Ten years ahead: refused against the clock.
            (
                "deckwatch/b/cam/a/tires",
                |m| m.gps_ns += 315_576_000_000_000_000,
                Cause::FarFuture,
            ),
            // A year behind every camera.
            (
                "deckwatch/b/cam/a/tires",
                |m| m.gps_ns -= 31_557_600_000_000_000,
                Cause::FarPast,
            ),
        ];
        for (i, (key, edit, cause)) in edits.into_iter().enumerate() {
            let (k, b) = hostile(i, key, &edit);
            bad.push((k, b, cause));
        }
        // Each bad message among the real ones (after the start: the far
        // past is behind the cameras' watermarks), and a slow camera `c`
        // reporting once a second, its GPS time a frame further each time.
        let mut mixed = Vec::new();
        let mut slow = 0u64;
        for (i, a) in real.iter().enumerate() {
            if i >= 100 && (i - 100) % 20 == 0 {
                if let Some((key, bytes, _)) = bad.get((i - 100) / 20) {
                    let utc = a.utc_ns;
                    mixed.push(Arrival {
                        key: key.clone(),
                        bytes: bytes.clone(),
                        at_ns: a.at_ns,
                        utc_ns: utc,
                    });
                }
            }
            if i % 60 == 0 {
                let mut m = TiresMessage::decode(&a.key, &a.bytes).unwrap();
                m.camera = "c".into();
                m.vehicles.clear();
                m.end_of_stream = false;
                m.gps_ns = real[0].utc_ns.unwrap() + slow as i64 * FRAME;
                m.seq = Some(slow);
                m.frame = slow;
                slow += 1;
                mixed.push(Arrival {
                    key: "deckwatch/b/cam/c/tires".into(),
                    bytes: m.encode(),
                    at_ns: a.at_ns,
                    utc_ns: a.utc_ns,
                });
            }
            mixed.push(a.clone());
        }
        let out = dir.path().join("mixed");
        let (mut p, _) = Pipeline::open(&cfg(&out)).unwrap();
        feed(&mut p, &mixed);
        let counts = p.report().counts;
        drop(p);
        let got = files(&out);
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            want.keys().collect::<Vec<_>>()
        );
        for (k, v) in &want {
            assert!(got[k] == *v, "{} differs", k.display());
        }
        let mut expected: BTreeMap<String, BTreeMap<Cause, u64>> = BTreeMap::new();
        for (key, _, cause) in &bad {
            let camera = if key == &key_a { "a" } else { OTHER_CAMERA };
            *expected
                .entry(camera.into())
                .or_default()
                .entry(*cause)
                .or_default() += 1;
        }
        let mut got_counts = counts.refused.clone();
        // The slow camera, marked down as lagging, has its messages
        // refused from then on.
        let slow = got_counts.remove("c").unwrap_or_default();
        assert!(
            slow.keys()
                .all(|c| matches!(c, Cause::FarPast | Cause::Late))
                && !slow.is_empty(),
            "{counts:?}"
        );
        assert_eq!(got_counts, expected, "{counts:?}");
    }
}
