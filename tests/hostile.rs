//! Hostile messages among real ones: the t07 truck on cameras 4 and 6,
//! replayed by real nodes into a real aggregator over Zenoh on loopback,
//! once undisturbed and once while a client on the network sends every
//! kind of bad message — not a message, another major version, oversize,
//! the key of an unknown camera, a body naming another
//! camera than its key, numbers beyond the physical, a class name that
//! would add CSV rows, GPS times ten years ahead and a year behind — on
//! the real cameras' keys, and plays a configured camera (`cam08`) that
//! reports once a second with a GPS time 19 s behind and hardly moving
//! (marked down as lagging, then refused). The fused
//! output is byte for byte the undisturbed run's, and the aggregator
//! counts every refusal by camera and cause. About 2 minutes on two cores.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use deckwatch_e2e::{outputs, stop_aggregator, tail, until, wait_nodes, Rig};
use deckwatch_proto::message::{TiresMessage, TIRES_VERSION};
use zenoh::Wait;

/// The configured camera no node plays: silent in the undisturbed run,
/// slow in the hostile one.
const SLOW: &str = "cam08";

/// The aggregator's config: the rig's cameras and [`SLOW`], each waited
/// for 20 s at most (so that the silent one is given up on soon).
fn config(rig: &Rig, name: &str, out: &Path) -> PathBuf {
    let cameras: Vec<String> = rig
        .cameras
        .iter()
        .map(String::as_str)
        .chain([SLOW])
        .map(|c| format!("\"{c}\""))
        .collect();
    let text = format!(
        "[aggregator]\nbridge = \"{}\"\ncameras = [{}]\nout = \"{}\"\nrecord_messages = true\n\
         [align]\ndown_after_s = 20.0\n{}[log]\nformat = \"json\"\n",
        rig.bridge,
        cameras.join(", "),
        out.display(),
        rig.zenoh_section("listen", "aggregator"),
    );
    let path = rig.dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// A plaintext Zenoh client of the rig's aggregator.
fn client(rig: &Rig) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    for (k, v) in deckwatch_testkit::zenoh_loopback(deckwatch_testkit::Link::Connect, rig.port) {
        c.insert_json5(k, &v).unwrap();
    }
    c.insert_json5("mode", "\"client\"").unwrap();
    zenoh::open(c).wait().unwrap()
}

/// The bad messages, made from the real message `m` of camera `m.camera`:
/// (key, bytes, the cause the aggregator names).
fn hostile(rig: &Rig, m: &TiresMessage) -> Vec<(String, Vec<u8>, &'static str)> {
    let key = |camera: &str| format!("deckwatch/{}/cam/{camera}/tires", rig.bridge);
    let real = key(&m.camera);
    let other = rig.cameras.iter().find(|c| **c != m.camera).unwrap();
    let mut n = 0u64;
    let mut edit = |f: &dyn Fn(&mut TiresMessage)| {
        let mut b = m.clone();
        n += 1;
        b.seq = Some(u64::MAX - n);
        f(&mut b);
        b.encode()
    };
    let text = String::from_utf8(m.encode()).unwrap();
    let year_ns = 31_557_600_000_000_000i64;
    vec![
        (
            real.clone(),
            b"{\"format\": \"deckwatch-tires\"".to_vec(),
            "Malformed",
        ),
        (
            real.clone(),
            text.replace(&format!("\"{TIRES_VERSION}\""), "\"2.0\"")
                .into_bytes(),
            "Version",
        ),
        (real.clone(), vec![b'{'; 1_500_000], "Oversize"),
        (
            key("cam99"),
            edit(&|b| b.camera = "cam99".into()),
            "UnknownCamera",
        ),
        (
            real.clone(),
            edit(&|b| b.camera = other.clone()),
            "Mismatch",
        ),
        (
            real.clone(),
            edit(&|b| {
                for v in &mut b.vehicles {
                    v.class = "car\n1,2,3".into();
                }
            }),
            "Text",
        ),
        (
            real.clone(),
            edit(&|b| {
                for t in b.vehicles.iter_mut().flat_map(|v| &mut v.tires) {
                    if let Some(w) = t.world.as_mut() {
                        w.x = 1e300;
                    }
                }
            }),
            "Bounds",
        ),
        (
            real.clone(),
            edit(&|b| {
                for t in b.vehicles.iter_mut().flat_map(|v| &mut v.tires) {
                    if let Some(w) = t.world.as_mut() {
                        w.cov[0][0] = -1.0;
                    }
                }
            }),
            "Bounds",
        ),
        (real.clone(), edit(&|b| b.gps_ns = i64::MIN), "Bounds"),
        (real.clone(), edit(&|b| shift(b, 10 * year_ns)), "FarFuture"),
        (real, edit(&|b| shift(b, -year_ns)), "FarPast"),
    ]
}

/// The message's times, its frame's and every tire's, `by` ns later.
fn shift(m: &mut TiresMessage, by: i64) {
    m.gps_ns += by;
    for t in m.vehicles.iter_mut().flat_map(|v| &mut v.tires) {
        t.time_ns = t.time_ns.map(|x| x + by);
    }
}

/// One run; `attack` sends the bad messages while the nodes replay.
/// Returns the output directory and the aggregator's log.
fn run(rig: &Rig, name: &str, attack: bool) -> (PathBuf, PathBuf) {
    let out = rig.dir.path().join(name);
    let cfg = config(rig, name, &out);
    let (mut agg, agg_log) = rig.start_aggregator(name, &cfg, &out);
    let mut nodes = rig.spawn_nodes(name);
    let attacker = attack.then(|| {
        let session = client(rig);
        let messages = out.join("messages.jsonl");
        // A real message with a vehicle on the deck, once the truck is in
        // view: every watermark is well past the start by then.
        let template = || {
            let text = std::fs::read_to_string(&messages).ok()?;
            text.lines()
                .filter_map(|l| serde_json::from_str::<TiresMessage>(l).ok())
                .filter(|m| {
                    m.vehicles
                        .iter()
                        .any(|v| v.tires.iter().any(|t| t.world.is_some()))
                })
                .nth(20)
        };
        until(
            "a real message with tires",
            Duration::from_secs(300),
            || template().is_some(),
        );
        let m = template().unwrap();
        let bad = hostile(rig, &m);
        for (key, bytes, _) in &bad {
            session.put(key.as_str(), bytes.clone()).wait().unwrap();
        }
        // The slow camera: once a second, a frame on from 19 s before the
        // template's time, until the nodes are done.
        let slow_key = format!("deckwatch/{}/cam/{SLOW}/tires", rig.bridge);
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut k = 0u64;
            while !s2.load(std::sync::atomic::Ordering::Relaxed) {
                let mut s = m.clone();
                s.camera = SLOW.into();
                s.vehicles.clear();
                s.end_of_stream = false;
                s.frame = k;
                s.seq = Some(k);
                s.gps_ns = m.gps_ns - 19_000_000_000 + k as i64 * 33_333_333;
                session.put(slow_key.as_str(), s.encode()).wait().unwrap();
                k += 1;
                std::thread::sleep(Duration::from_secs(1));
            }
            session.close().wait().unwrap();
        });
        (stop, thread, bad)
    });
    wait_nodes(name, &mut nodes);
    if let Some((stop, thread, _)) = attacker {
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        thread.join().unwrap();
    }
    // Every passage is written once the silent (or slow) camera is given
    // up on and both streams have ended.
    until("the passage", Duration::from_secs(120), || {
        std::fs::read_to_string(out.join("passages.csv")).is_ok_and(|t| t.lines().count() >= 2)
    });
    stop_aggregator(name, &mut agg, &agg_log);
    (out, agg_log)
}

#[test]
fn bad_messages_among_a_real_replay_change_nothing_and_are_counted() {
    let rig = Rig::render("t07", &[4, 6]);
    let (clean, _) = run(&rig, "clean", false);
    let want = outputs(&clean);
    let (mixed, log) = run(&rig, "hostile", true);
    let got = outputs(&mixed);
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (path, bytes) in &want {
        if path == Path::new("messages.jsonl") {
            continue;
        }
        assert!(
            got[path] == *bytes,
            "{} differs from the undisturbed run's",
            path.display()
        );
    }
    // The last report names every cause, and the slow camera's late
    // messages.
    let text = std::fs::read_to_string(&log).unwrap();
    let done = text
        .lines()
        .rev()
        .find(|l| l.contains("refused_by_camera"))
        .unwrap_or_else(|| panic!("no report in\n{}", tail(&log, 20)));
    for cause in [
        "Malformed",
        "Version",
        "Oversize",
        "UnknownCamera",
        "Mismatch",
        "Text",
        "Bounds: 3",
        "FarFuture",
        "FarPast",
    ] {
        assert!(done.contains(cause), "{cause} is not counted: {done}");
    }
    assert!(
        done.contains(&format!("\\\"{SLOW}\\\"")),
        "the slow camera: {done}"
    );
}
