//! Faults a replay must survive or report: damaged recordings (bytes
//! flipped in the middle, a start code lost or made, a truncated video, an
//! empty one) are replayed to their end with the damaged frames skipped and
//! counted, and every other frame keeps its number and times; a replay
//! whose processing side fails (no subscriber within
//! `wait_for_subscriber_s`, or the subscriber gone mid-stream) exits
//! non-zero within 2 s of the failure with one error line naming it; SIGTERM
//! ends a replay within the stop timeout even while it waits to publish.
//!
//! The streams are `t07` camera 4 rendered and H.264-encoded by the
//! simulator (an IDR picture every 30 frames, one slice a frame); the
//! library tests decode them with `Replay`, the others run the real
//! `deckwatch-node` binary on loopback Zenoh.

#![allow(clippy::unwrap_used)]

mod common;

use common::t07_cam4;

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use deckwatch_node::capture::h264::{AccessUnits, Picture};
use deckwatch_node::capture::replay::{AnnexB, Replay};
use deckwatch_node::capture::{Capture, Losses};
use deckwatch_node::daemon::STOP_TIMEOUT;
use deckwatch_proto::message::{ack_key, tires_key, AckMessage, SeqRanges, TiresMessage};
use deckwatch_proto::stream::RecordedStream;
use deckwatch_testkit::{free_port, KillOnDrop};
use zenoh::Wait;

/// A copy of the t07 stream in `dir` whose video is `edit` of the original.
fn damaged(dir: &Path, edit: impl FnOnce(&mut Vec<u8>)) -> &Path {
    for f in ["manifest.toml", "camera.toml", "index.csv", "video.pts"] {
        std::fs::copy(t07_cam4().join(f), dir.join(f)).unwrap();
    }
    let mut video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    edit(&mut video);
    std::fs::write(dir.join("video.h264"), video).unwrap();
    dir
}

/// Where each frame of an H.264 stream lies: (offset, length, picture).
fn layout(video: &[u8]) -> Vec<(usize, usize, Picture)> {
    let mut split = AnnexB::default();
    split.push(video);
    let mut units = AccessUnits::default();
    let mut aus = Vec::new();
    while let Some(u) = split.next_unit() {
        aus.extend(units.push(&u));
    }
    if let Some(u) = split.finish() {
        aus.extend(units.push(&u));
    }
    aus.extend(units.finish());
    let lead = video.len() - aus.iter().map(|a| a.data.len()).sum::<usize>();
    let mut at = lead;
    let mut out = Vec::new();
    for a in aus {
        if let Some(p) = a.picture {
            out.push((at, a.data.len(), p));
        }
        at += a.data.len();
    }
    out
}

fn hash(rgb: &[u8]) -> u64 {
    let mut h = DefaultHasher::new();
    rgb.hash(&mut h);
    h.finish()
}

/// Every frame `Replay` delivers from `dir` (number and picture hash),
/// checked against the index's times, and what it lost.
fn replay_all(dir: &Path) -> (Vec<(u64, u64)>, Losses) {
    let index = RecordedStream::open(t07_cam4()).unwrap().index;
    let (mut r, _) = Replay::open(dir, None).unwrap();
    let mut got = Vec::new();
    while let Some(f) = r.next_frame().unwrap() {
        let i = &index[f.frame as usize];
        let gps = f.gps.unwrap();
        assert_eq!(
            (f.capture_ns, gps.gps_ns, gps.sync, gps.sigma_ns),
            (i.capture_ns, i.gps_ns, i.sync, i.gps_sigma_ns),
            "frame {}: the index's times",
            f.frame
        );
        got.push((f.frame, hash(&f.rgb)));
    }
    (got, r.losses())
}

/// The undamaged stream's pictures, decoded NAL unit by NAL unit.
fn reference() -> &'static [u64] {
    static REF: std::sync::OnceLock<Vec<u64>> = std::sync::OnceLock::new();
    REF.get_or_init(|| {
        let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
        let mut dec = openh264::decoder::Decoder::new().unwrap();
        let mut out = Vec::new();
        for nal in openh264::nal_units(&video) {
            if let Some(yuv) = dec.decode(nal).unwrap() {
                use openh264::formats::YUVSource;
                let (w, h) = yuv.dimensions();
                let mut rgb = vec![0u8; w * h * 3];
                yuv.write_rgb8(&mut rgb);
                out.push(hash(&rgb));
            }
        }
        out
    })
}

/// The first IDR frame after frame `k`.
fn next_idr(layout: &[(usize, usize, Picture)], k: usize) -> usize {
    (k + 1..layout.len())
        .find(|&i| layout[i].2 == Picture::Idr)
        .unwrap()
}

/// Checks a replay of a stream damaged in frame `k`: the frames before it
/// and from the next IDR on are the undamaged stream's, under their own
/// numbers; the frames skipped are one run that starts at `k` or later
/// (the decoder may not notice the damage at once) and ends right before
/// that IDR.
fn check_skipped_to_the_next_idr(got: &[(u64, u64)], losses: Losses, k: usize) -> (u64, u64) {
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let frames = layout(&video);
    let idr = next_idr(&frames, k) as u64;
    let want = reference();
    let numbers: Vec<u64> = got.iter().map(|g| g.0).collect();
    let skipped: Vec<u64> = (0..want.len() as u64)
        .filter(|n| !numbers.contains(n))
        .collect();
    let (first, last) = (*skipped.first().unwrap(), *skipped.last().unwrap());
    assert_eq!(
        skipped,
        (first..=last).collect::<Vec<_>>(),
        "one run of skipped frames"
    );
    assert!(
        first >= k as u64 && last + 1 == idr,
        "skipped {first}–{last}: damage in frame {k}, next IDR {idr}"
    );
    assert_eq!(
        losses,
        Losses {
            skipped: skipped.len() as u64,
            missing: 0
        }
    );
    for &(n, h) in got {
        if n < k as u64 || n >= idr {
            assert_eq!(h, want[n as usize], "frame {n}: the undamaged picture");
        }
    }
    (first, last)
}

#[test]
fn an_undamaged_stream_decodes_as_nal_unit_by_nal_unit_decoding_does() {
    let (got, losses) = replay_all(t07_cam4());
    let want = reference();
    assert_eq!(want.len(), 176);
    let expected: Vec<(u64, u64)> = want
        .iter()
        .enumerate()
        .map(|(i, h)| (i as u64, *h))
        .collect();
    assert_eq!(got, expected);
    assert_eq!(losses, Losses::default());
    // The simulator writes an IDR picture every 30 frames: damage costs at
    // most a second of frames.
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let idrs: Vec<usize> = layout(&video)
        .iter()
        .enumerate()
        .filter(|(_, f)| f.2 == Picture::Idr)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(idrs, vec![0, 30, 60, 90, 120, 150]);
}

#[test]
fn flipped_bytes_in_the_middle_skip_to_the_next_idr() {
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let mid = video.len() / 2;
    let k = layout(&video)
        .iter()
        .position(|&(at, len, _)| (at..at + len).contains(&mid))
        .unwrap();
    let stream = damaged(dir.path(), |v| {
        v[mid..mid + 20].iter_mut().for_each(|b| *b ^= 0xff)
    });
    let (got, losses) = replay_all(stream);
    let (first, last) = check_skipped_to_the_next_idr(&got, losses, k);
    eprintln!(
        "20 bytes flipped at {mid} (frame {k}): frames {first}–{last} skipped ({}), {} of 176 delivered",
        losses.skipped,
        got.len()
    );
}

#[test]
fn a_lost_start_code_does_not_shift_the_frames_after_it() {
    // Frame 10's start code zeroed: frames 9 and 10 run together in one
    // NAL unit, which the count alone would take for one frame.
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let (at, _, p) = layout(&video)[10];
    assert_eq!(p, Picture::Predicted);
    let one = at + video[at..].iter().position(|&b| b == 1).unwrap();
    let stream = damaged(dir.path(), |v| v[one] = 0);
    let (got, losses) = replay_all(stream);
    let (first, last) = check_skipped_to_the_next_idr(&got, losses, 9);
    eprintln!(
        "frame 10's start code lost: frames {first}–{last} skipped, {} delivered",
        got.len()
    );
}

#[test]
fn a_start_code_made_by_damage_does_not_shift_the_frames_after_it() {
    // A start code and the header of a first slice written into the middle
    // of frame 10: the count alone would see one frame more.
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let (at, len, _) = layout(&video)[10];
    let m = at + len / 2;
    let stream = damaged(dir.path(), |v| {
        v[m..m + 5].copy_from_slice(&[0, 0, 1, 0x41, 0x9a]);
    });
    let (got, losses) = replay_all(stream);
    let (first, last) = check_skipped_to_the_next_idr(&got, losses, 10);
    eprintln!(
        "a start code made in frame 10: frames {first}–{last} skipped, {} delivered",
        got.len()
    );
}

#[test]
fn a_truncated_video_ends_the_replay_with_what_it_had() {
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let cut = video.len() * 2 / 3;
    let frames = layout(&video);
    // The frame the cut falls in is in the video, damaged.
    let n = frames.iter().position(|&(at, _, _)| at >= cut).unwrap();
    let stream = damaged(dir.path(), |v| v.truncate(cut));
    let (got, losses) = replay_all(stream);
    let want = reference();
    let numbers: Vec<u64> = got.iter().map(|g| g.0).collect();
    assert_eq!(
        numbers,
        (0..numbers.len() as u64).collect::<Vec<_>>(),
        "a gapless prefix"
    );
    assert!(
        numbers.len() + 1 >= n && numbers.len() <= n,
        "{} delivered, the cut is in frame {}",
        numbers.len(),
        n - 1
    );
    for &(k, h) in &got[..n - 1] {
        assert_eq!(h, want[k as usize], "frame {k}");
    }
    assert_eq!(
        losses,
        Losses {
            skipped: (n - numbers.len()) as u64,
            missing: (176 - n) as u64
        }
    );
    eprintln!(
        "cut at {cut} of {} bytes: {} frames delivered, {} skipped, {} missing",
        video.len(),
        got.len(),
        losses.skipped,
        losses.missing
    );
}

#[test]
fn an_empty_video_or_one_without_frames_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let stream = damaged(dir.path(), Vec::clear);
    let err = Replay::open(stream, None).err().unwrap().to_string();
    assert!(
        err.contains(&stream.join("video.h264").display().to_string())
            && err.contains("empty")
            && err.contains("176 frames"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let stream = damaged(dir.path(), |v| {
        v.truncate(10_000);
        v.iter_mut().for_each(|b| *b = 0x55);
    });
    let (mut r, _) = Replay::open(stream, None).unwrap();
    let err = r.next_frame().err().unwrap().to_string();
    assert!(
        err.contains("video.h264") && err.contains("no H.264 frame"),
        "{err}"
    );
}

// The real binary.

/// A `deckwatch-node replay` process whose stderr lines arrive, with the
/// time each was read, on the returned channel.
fn replay(
    config: &Path,
    stream: &Path,
    pace: &str,
) -> (KillOnDrop, mpsc::Receiver<(Instant, String)>) {
    let mut child = common::replay(config, stream, pace, Stdio::piped());
    let err = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send((Instant::now(), line));
        }
    });
    (child, rx)
}

/// A node config for the t07 stream's camera on loopback port `port`,
/// waiting `wait_s` for a subscriber.
fn config(dir: &Path, port: u16, wait_s: f64) -> std::path::PathBuf {
    let cam = RecordedStream::open(t07_cam4()).unwrap().camera;
    let path = common::node_config(dir, &cam.bridge, &cam.camera, port, "");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace(
        "wait_for_subscriber_s = 20",
        &format!("wait_for_subscriber_s = {wait_s}"),
    );
    std::fs::write(&path, text).unwrap();
    path
}

/// Waits (up to `limit`) for the log line containing `what`; returns when
/// it was read.
fn wait_line(
    rx: &mpsc::Receiver<(Instant, String)>,
    log: &mut Vec<String>,
    what: &str,
    limit: Duration,
) -> Instant {
    let deadline = Instant::now() + limit;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok((t, line)) => {
                let hit = line.contains(what);
                log.push(line);
                if hit {
                    return t;
                }
            }
            Err(_) => panic!(
                "no line with {what:?} within {limit:?}:\n{}",
                log.join("\n")
            ),
        }
    }
}

/// The rest of the log, once the process has exited.
fn rest(rx: &mpsc::Receiver<(Instant, String)>, log: &mut Vec<String>) {
    while let Ok((_, line)) = rx.recv_timeout(Duration::from_secs(5)) {
        log.push(line);
    }
}

fn errors(log: &[String]) -> Vec<&String> {
    log.iter()
        .filter(|l| l.contains("\"level\":\"ERROR\""))
        .collect()
}

/// Replays `stream` into a subscriber that acknowledges every message as
/// the aggregator does; returns the frame numbers received in order and the
/// log, after checking the exit status is 0 and no error was logged.
fn replay_received(stream: &Path) -> (Vec<u64>, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = config(dir.path(), port, 20.0);
    let cam = RecordedStream::open(t07_cam4()).unwrap().camera;
    let session = common::zenoh_listener(port);
    let key = tires_key(&cam.bridge, &cam.camera);
    let (tx, msgs) = mpsc::channel();
    let k2 = key.clone();
    let _sub = session
        .declare_subscriber(key.clone())
        .callback(move |s| {
            let m = TiresMessage::decode(&k2, &s.payload().to_bytes()).unwrap();
            let _ = tx.send(m);
        })
        .wait()
        .unwrap();
    let acks = session
        .declare_publisher(ack_key(&cam.bridge, &cam.camera))
        .wait()
        .unwrap();
    let (mut child, rx) = replay(&cfg, stream, "fast");
    let index = RecordedStream::open(t07_cam4()).unwrap().index;
    let mut merged = SeqRanges::default();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the node did not exit within 120 s"
        );
        let Ok(m) = msgs.recv_timeout(Duration::from_millis(50)) else {
            continue;
        };
        if merged.insert(m.sequence()) {
            assert_eq!(
                m.gps_ns, index[m.frame as usize].gps_ns,
                "frame {}'s time",
                m.frame
            );
            got.push(m.frame);
        }
        let ack = AckMessage::new(&cam.bridge, &cam.camera, merged.clone());
        acks.put(ack.encode()).wait().unwrap();
    };
    let mut log = Vec::new();
    rest(&rx, &mut log);
    assert!(status.success(), "{status}\n{}", log.join("\n"));
    assert!(errors(&log).is_empty(), "{}", log.join("\n"));
    (got, log)
}

#[test]
fn the_node_replays_a_recording_with_flipped_bytes_to_its_end_and_exits_0() {
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let mid = video.len() / 2;
    let stream = damaged(dir.path(), |v| {
        v[mid..mid + 20].iter_mut().for_each(|b| *b ^= 0xff)
    });
    let (want, losses) = replay_all(stream);
    let want: Vec<u64> = want.iter().map(|g| g.0).collect();
    let t = Instant::now();
    let (got, log) = replay_received(stream);
    assert_eq!(got, want, "every delivered frame published, in order");
    let first = (0..176).find(|n| !want.contains(n)).unwrap();
    let last = first + losses.skipped - 1;
    let runs: Vec<&String> = log
        .iter()
        .filter(|l| l.contains("\"level\":\"WARN\"") && l.contains("skipped frames"))
        .collect();
    assert_eq!(runs.len(), 1, "one warning per run:\n{}", log.join("\n"));
    assert!(
        runs[0].contains(&format!("\"first\":{first}"))
            && runs[0].contains(&format!("\"last\":{last}")),
        "{}",
        runs[0]
    );
    let done = log
        .iter()
        .find(|l| l.contains("\"message\":\"done\""))
        .unwrap();
    assert!(
        done.contains(&format!("\"skipped\":{}", losses.skipped)),
        "{done}"
    );
    eprintln!(
        "{} of 176 frames published, {first}–{last} skipped, in {:.1} s\n{}",
        got.len(),
        t.elapsed().as_secs_f64(),
        runs[0]
    );
}

#[test]
fn the_node_replays_a_truncated_recording_and_says_how_much_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let video = std::fs::read(t07_cam4().join("video.h264")).unwrap();
    let cut = video.len() / 3;
    let stream = damaged(dir.path(), |v| v.truncate(cut));
    let (want, losses) = replay_all(stream);
    let want: Vec<u64> = want.iter().map(|g| g.0).collect();
    let (got, log) = replay_received(stream);
    assert_eq!(got, want);
    let n = 176 - losses.missing;
    let line = format!("video ends after {n} frames; its index has 176");
    let ends = log.iter().find(|l| l.contains(&line));
    assert!(
        ends.is_some_and(|l| l.contains("\"level\":\"WARN\"")),
        "no warning {line:?}:\n{}",
        log.join("\n")
    );
    let done = log
        .iter()
        .find(|l| l.contains("\"message\":\"done\""))
        .unwrap();
    assert!(
        done.contains(&format!("\"missing\":{}", losses.missing)),
        "{done}"
    );
    eprintln!("{} frames published; {line}", got.len());
}

#[test]
fn the_node_refuses_an_empty_video_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let stream = damaged(dir.path(), Vec::clear);
    let cfg = config(dir.path(), free_port(), 1.0);
    let (mut child, rx) = replay(&cfg, stream, "fast");
    let status = child.wait_exit(Duration::from_secs(30));
    let mut log = Vec::new();
    rest(&rx, &mut log);
    assert!(!status.success());
    let errs = errors(&log);
    assert_eq!(errs.len(), 1, "{}", log.join("\n"));
    assert!(
        errs[0].contains("video.h264") && errs[0].contains("empty"),
        "{}",
        errs[0]
    );
}

/// Checks the node failed for want of a subscriber within `bound` of
/// `since`: non-zero, one error line, naming the key and one of `causes`.
fn check_no_subscriber_exit(
    mut child: KillOnDrop,
    rx: &mpsc::Receiver<(Instant, String)>,
    mut log: Vec<String>,
    since: Instant,
    bound: Duration,
    causes: &[&str],
) -> Duration {
    let status = child.wait_exit(bound + Duration::from_secs(30));
    let took = since.elapsed();
    rest(rx, &mut log);
    assert!(!status.success(), "{status}\n{}", log.join("\n"));
    assert!(
        took <= bound,
        "exited {took:?} after, bound {bound:?}\n{}",
        log.join("\n")
    );
    let errs = errors(&log);
    assert_eq!(errs.len(), 1, "one error line:\n{}", log.join("\n"));
    assert!(
        causes.iter().any(|c| errs[0].contains(c)) && errs[0].contains("/tires"),
        "{}",
        errs[0]
    );
    took
}

#[test]
fn a_replay_with_no_subscriber_exits_non_zero_right_after_the_wait() {
    let dir = tempfile::tempdir().unwrap();
    // Nobody listens on this port.
    let cfg = config(dir.path(), free_port(), 1.0);
    let (child, rx) = replay(&cfg, t07_cam4(), "fast");
    let mut log = Vec::new();
    // The wait starts when the publishers are declared, before "ready".
    let ready = wait_line(
        &rx,
        &mut log,
        "\"message\":\"ready\"",
        Duration::from_secs(60),
    );
    let took = check_no_subscriber_exit(
        child,
        &rx,
        log,
        ready,
        Duration::from_secs(3),
        &["no subscriber matched"],
    );
    eprintln!("exited {took:?} after ready (wait_for_subscriber_s = 1)");
}

#[test]
fn a_replay_whose_subscriber_goes_away_exits_non_zero_right_after_the_wait() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = config(dir.path(), port, 1.0);
    let cam = RecordedStream::open(t07_cam4()).unwrap().camera;
    let session = common::zenoh_listener(port);
    let (tx, msgs) = mpsc::channel();
    let _sub = session
        .declare_subscriber(tires_key(&cam.bridge, &cam.camera))
        .callback(move |_| {
            let _ = tx.send(());
        })
        .wait()
        .unwrap();
    let (child, rx) = replay(&cfg, t07_cam4(), "realtime");
    msgs.recv_timeout(Duration::from_secs(60))
        .expect("a first message");
    std::thread::sleep(Duration::from_millis(500));
    session.close().wait().unwrap();
    let gone = Instant::now();
    // Unacknowledged messages wait as long as a subscriber does.
    let took = check_no_subscriber_exit(
        child,
        &rx,
        Vec::new(),
        gone,
        Duration::from_secs(3),
        &["no subscriber matched", "not acknowledged"],
    );
    eprintln!("exited {took:?} after the subscriber went (wait_for_subscriber_s = 1)");
}

#[test]
fn sigterm_ends_a_replay_waiting_for_a_subscriber_within_the_stop_timeout() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), free_port(), 120.0);
    let (mut child, rx) = replay(&cfg, t07_cam4(), "fast");
    let mut log = Vec::new();
    wait_line(
        &rx,
        &mut log,
        "\"message\":\"ready\"",
        Duration::from_secs(60),
    );
    // Capture fills the queue and blocks; processing waits to publish.
    std::thread::sleep(Duration::from_secs(1));
    child.terminate();
    let t = Instant::now();
    let status = child.wait_exit(STOP_TIMEOUT + Duration::from_secs(30));
    let took = t.elapsed();
    rest(&rx, &mut log);
    // The wait for a subscriber ends with the stop, well within the
    // stop timeout.
    assert!(
        took <= Duration::from_secs(3),
        "stop took {took:?}\n{}",
        log.join("\n")
    );
    assert!(!status.success(), "messages were not sent: not a success");
    let errs = errors(&log);
    assert_eq!(errs.len(), 1, "{}", log.join("\n"));
    assert!(
        errs[0].contains("stopped while waiting for a subscriber"),
        "{}",
        errs[0]
    );
    eprintln!("SIGTERM: exited after {took:?}\n{}", errs[0]);
}
