//! The GPS clock against gpsd: a real gpsd (`gpsfake`, from Debian's
//! gpsd-clients) for TPV, and gpsd's JSON PPS/TOFF reports served on
//! loopback for the precise path, holdover and recovery.

#![allow(clippy::unwrap_used)]

mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use deckwatch_node::clock::gpsd::{now_ns, GpsdClient, GpsdParams};
use deckwatch_node::clock::model::{ClockModel, ClockParams};
use deckwatch_proto::SyncState;

fn params(addr: SocketAddr) -> GpsdParams {
    GpsdParams {
        addr,
        reconnect_min: Duration::from_millis(100),
        reconnect_max: Duration::from_millis(400),
    }
}

fn wait_for(model: &Mutex<ClockModel>, want: SyncState, limit: Duration) -> Vec<SyncState> {
    let start = Instant::now();
    let mut seen = Vec::new();
    loop {
        let s = model.lock().unwrap().state(now_ns());
        if seen.last() != Some(&s) {
            seen.push(s);
        }
        if s == want {
            return seen;
        }
        assert!(
            start.elapsed() < limit,
            "no {want} within {limit:?}; states seen: {seen:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |c, b| c ^ b);
    format!("${body}*{sum:02X}\r\n")
}

#[test]
fn gpsfake_tpv_takes_the_clock_from_unsynced_to_coarse() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("fix.nmea");
    let mut text = String::new();
    for k in 0..30 {
        let t = format!("1034{:02}.00", 10 + k);
        text.push_str(&nmea(&format!(
            "GPRMC,{t},A,4630.000,N,00724.000,E,000.0,000.0,080624,000.0,W"
        )));
        text.push_str(&nmea(&format!(
            "GPGGA,{t},4630.000,N,00724.000,E,1,08,0.9,545.4,M,46.9,M,,"
        )));
    }
    std::fs::write(&log, text).unwrap();
    let port = common::free_port();
    let mut gpsfake = Command::new("gpsfake")
        .args(["-q", "-c", "0.05", "-P", &port.to_string()])
        .arg(&log)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("gpsfake (Debian package gpsd-clients; `make test` installs it)");
    let model = Arc::new(Mutex::new(ClockModel::new(ClockParams::default())));
    assert_eq!(model.lock().unwrap().state(now_ns()), SyncState::Unsynced);
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let client = GpsdClient::spawn(params(addr), model.clone()).unwrap();
    let seen = wait_for(&model, SyncState::Coarse, Duration::from_secs(30));
    let _ = Command::new("kill")
        .args(["-TERM", &gpsfake.id().to_string()])
        .status();
    let _ = gpsfake.wait();
    client.stop();
    assert_eq!(seen, vec![SyncState::Unsynced, SyncState::Coarse]);
    let m = model.lock().unwrap();
    assert!(m.counts.tpv > 0, "{:?}", m.counts);
    assert_eq!(m.counts.pps, 0);
    // The log's fixes are from the past (gpsd reads the NMEA date's
    // two-digit year its own way): the coarse offset is large and negative.
    let offset = m.offset_ns(now_ns()).unwrap();
    assert!(offset < -86_400e9, "offset {offset} ns");
}

/// GPS − host offset of the served clock: 2.5 ms, and the host 20 ppm fast.
struct Truth {
    t0: i64,
}

impl Truth {
    fn offset(&self, local: i64) -> f64 {
        2.5e6 - 20e-6 * (local - self.t0) as f64
    }
}

/// Serves one gpsd session: the greeting, then `n` PPS reports at 10 Hz
/// (time-compressed: the model does not care how far apart pulses are),
/// each with a TOFF and a TPV, stamped with the host clock at sending.
fn serve(stream: TcpStream, truth: &Truth, n: usize, seed: &mut u64) {
    let mut w = stream.try_clone().unwrap();
    let mut r = BufReader::new(stream);
    writeln!(
        w,
        r#"{{"class":"VERSION","release":"3.22","rev":"3.22","proto_major":3,"proto_minor":14}}"#
    )
    .unwrap();
    let mut watch = String::new();
    r.read_line(&mut watch).unwrap();
    assert!(watch.contains("\"pps\":true"), "{watch}");
    writeln!(
        w,
        r#"{{"class":"WATCH","enable":true,"json":true,"pps":true}}"#
    )
    .unwrap();
    for _ in 0..n {
        // Uniform jitter of ±300 ns (a seeded LCG).
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let jitter = ((*seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 600.0;
        let clock = now_ns();
        let real = clock + (truth.offset(clock) + jitter).round() as i64;
        let (rs, rn) = (
            real.div_euclid(1_000_000_000),
            real.rem_euclid(1_000_000_000),
        );
        let (cs, cn) = (
            clock.div_euclid(1_000_000_000),
            clock.rem_euclid(1_000_000_000),
        );
        writeln!(w, r#"{{"class":"PPS","device":"/dev/pps0","real_sec":{rs},"real_nsec":{rn},"clock_sec":{cs},"clock_nsec":{cn},"precision":-20,"shm":"NTP2","qErr":-12}}"#).unwrap();
        // TOFF: the serial sentence of that second arrived 80 ms later.
        let late = clock + 80_000_000;
        let (ls, ln) = (
            late.div_euclid(1_000_000_000),
            late.rem_euclid(1_000_000_000),
        );
        writeln!(w, r#"{{"class":"TOFF","device":"/dev/ttyS0","real_sec":{rs}, "real_nsec":{rn},"clock_sec":{ls},"clock_nsec":{ln},"precision":-1}}"#).unwrap();
        writeln!(
            w,
            r#"{{"class":"SKY","device":"/dev/ttyS0","nSat":12,"uSat":9}}"#
        )
        .unwrap();
        w.flush().unwrap();
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn pps_locks_below_a_microsecond_then_holds_over_and_recovers() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap();
    let truth = Arc::new(Truth { t0: now_ns() });
    let cp = ClockParams {
        lock_after: 5,
        window: 64,
        holdover_after_ns: 500_000_000,
        max_holdover_ns: 60_000_000_000,
        outlier_ns: 50_000.0,
    };
    let model = Arc::new(Mutex::new(ClockModel::new(cp)));
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let t2 = truth.clone();
    let server = std::thread::spawn(move || {
        let mut seed = 7;
        let (s, _) = listener.accept().unwrap();
        serve(s, &t2, 20, &mut seed);
        // gpsd stops (the connection closes); wait for the test, then it
        // is back on the same address.
        rx.recv().unwrap();
        let (s, _) = listener.accept().unwrap();
        serve(s, &t2, 20, &mut seed);
    });
    let client = GpsdClient::spawn(params(addr), model.clone()).unwrap();

    let seen = wait_for(&model, SyncState::Locked, Duration::from_secs(20));
    assert!(seen.starts_with(&[SyncState::Unsynced]), "{seen:?}");
    // Let the fit see the whole first session, then judge it.
    std::thread::sleep(Duration::from_millis(1_400));
    let err_ns = |m: &ClockModel| {
        let now = now_ns();
        m.offset_ns(now).unwrap() - truth.offset(now)
    };
    {
        let m = model.lock().unwrap();
        let now = now_ns();
        assert_eq!(m.state(now), SyncState::Locked);
        let e = err_ns(&m);
        let s = m.stamp(now, now);
        eprintln!(
            "locked: offset error {e:.0} ns, stamped sigma {} ns, {:?}",
            s.sigma_ns, m.counts
        );
        assert!(e.abs() < 1_000.0, "offset error {e} ns");
        assert!(s.sigma_ns < 1_000, "{s:?}");
    }
    let seen = wait_for(&model, SyncState::Holdover, Duration::from_secs(5));
    assert_eq!(seen, vec![SyncState::Locked, SyncState::Holdover]);
    {
        let m = model.lock().unwrap();
        let now = now_ns();
        let e = err_ns(&m);
        let s = m.stamp(now, now);
        eprintln!(
            "holdover: offset error {e:.0} ns, stamped sigma {} ns",
            s.sigma_ns
        );
        // Extrapolated on the fitted drift: still close.
        assert!(e.abs() < 5_000.0, "holdover offset error {e} ns");
    }
    tx.send(()).unwrap();
    let seen = wait_for(&model, SyncState::Locked, Duration::from_secs(20));
    // Straight back from holdover to locked, through no other state. The
    // client is already waiting in the listener's backlog, so the first PPS
    // can relock it before the first poll on a loaded machine: then only
    // Locked is seen.
    assert!(
        matches!(
            seen.as_slice(),
            [SyncState::Holdover, SyncState::Locked] | [SyncState::Locked]
        ),
        "{seen:?}"
    );
    std::thread::sleep(Duration::from_millis(800));
    {
        let m = model.lock().unwrap();
        let e = err_ns(&m);
        eprintln!("recovered: offset error {e:.0} ns, {:?}", m.counts);
        assert!(e.abs() < 1_000.0, "offset error after recovery {e} ns");
        assert!(m.counts.pps >= 25, "{:?}", m.counts);
    }
    server.join().unwrap();
    client.stop();
}
