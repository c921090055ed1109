//! The gpsd client: a thread that reads gpsd's JSON reports and feeds the
//! clock model.
//!
//! It sends `?WATCH={"enable":true,"json":true,"pps":true}` (gpsd only
//! reports PPS and TOFF when asked), reads one JSON object per line, and
//! turns PPS, TOFF and TPV reports into [`ClockSample`]s. TPV is parsed with
//! `gpsd_proto`; PPS and TOFF with this module's own types, because
//! `gpsd_proto`'s PPS keeps seconds in an `f32` (useless for timing) and it
//! does not know TOFF. Lines it does not need (VERSION, DEVICES, SKY, …) are
//! skipped; a line that is not JSON is counted and skipped. When gpsd goes
//! away the client reconnects with exponential back-off.

use std::io::{BufRead, BufReader, ErrorKind, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::Deserialize;

use super::model::{ClockModel, ClockSample, SampleKind};

/// The WATCH command the client sends.
pub const WATCH: &str = "?WATCH={\"enable\":true,\"json\":true,\"pps\":true};\n";

/// The host clock, ns since the Unix epoch.
pub fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// gpsd's PPS and TOFF reports: the GPS time (`real`) of an event and the
/// host clock (`clock`) when it was seen.
#[derive(Debug, Clone, Copy, Deserialize)]
struct TimeReport {
    real_sec: i64,
    real_nsec: i64,
    clock_sec: i64,
    clock_nsec: i64,
}

#[derive(Debug, Deserialize)]
struct Class<'a> {
    #[serde(borrow)]
    class: &'a str,
}

/// Turns one gpsd line into a clock sample. `received_ns` is the host
/// clock when the line arrived (TPV carries no host time of its own).
/// `Ok(None)`: a valid report the clock does not use.
pub fn parse_line(line: &str, received_ns: i64) -> Result<Option<ClockSample>, String> {
    let line = line.trim();
    if line.is_empty() {
        return Ok(None);
    }
    let class: Class<'_> =
        serde_json::from_str(line).map_err(|e| format!("not a gpsd report: {e}"))?;
    let kind = match class.class {
        "PPS" => SampleKind::Pps,
        "TOFF" => SampleKind::Toff,
        "TPV" => {
            let tpv: gpsd_proto::Tpv =
                serde_json::from_str(line).map_err(|e| format!("TPV: {e}"))?;
            let Some(time) = tpv.time else {
                return Ok(None);
            };
            let gps_ns = parse_iso8601(&time).ok_or_else(|| format!("TPV time \"{time}\""))?;
            return Ok(Some(ClockSample {
                kind: SampleKind::Tpv,
                local_ns: received_ns,
                gps_ns,
            }));
        }
        _ => return Ok(None),
    };
    let r: TimeReport = serde_json::from_str(line).map_err(|e| format!("{}: {e}", class.class))?;
    let ns = |s: i64, n: i64| {
        (0..1_000_000_000)
            .contains(&n)
            .then(|| s.checked_mul(1_000_000_000)?.checked_add(n))
            .flatten()
    };
    let (Some(gps_ns), Some(local_ns)) =
        (ns(r.real_sec, r.real_nsec), ns(r.clock_sec, r.clock_nsec))
    else {
        return Err(format!("{}: time out of range", class.class));
    };
    Ok(Some(ClockSample {
        kind,
        local_ns,
        gps_ns,
    }))
}

/// `2005-06-08T10:34:48.283Z` → ns since the Unix epoch (UTC only).
pub fn parse_iso8601(s: &str) -> Option<i64> {
    let s = s.strip_suffix('Z')?;
    let (date, time) = s.split_once('T')?;
    let mut d = date.splitn(3, '-');
    let (y, mo, da): (i64, i64, i64) = (
        d.next()?.parse().ok()?,
        d.next()?.parse().ok()?,
        d.next()?.parse().ok()?,
    );
    let mut t = time.splitn(3, ':');
    let (h, mi): (i64, i64) = (t.next()?.parse().ok()?, t.next()?.parse().ok()?);
    let sec = t.next()?;
    let (whole, frac) = sec.split_once('.').unwrap_or((sec, ""));
    let whole: i64 = whole.parse().ok()?;
    if !(1..=12).contains(&mo) || !(1..=31).contains(&da) || h > 23 || mi > 59 || whole > 60 {
        return None;
    }
    if frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let frac_ns: i64 = if frac.is_empty() {
        0
    } else {
        frac.parse::<i64>().ok()? * 10i64.pow(9 - frac.len() as u32)
    };
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if mo <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (mo + 9) % 12;
    let doy = (153 * mp + 2) / 5 + da - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 24 + h) * 60 + mi) * 60_000_000_000 + whole * 1_000_000_000 + frac_ns)
}

/// Settings of the client.
#[derive(Debug, Clone, Copy)]
pub struct GpsdParams {
    pub addr: SocketAddr,
    pub reconnect_min: Duration,
    pub reconnect_max: Duration,
}

/// The running client: a thread until `shutdown` is set.
pub struct GpsdClient {
    thread: Option<JoinHandle<()>>,
    shutdown: Arc<AtomicBool>,
}

impl GpsdClient {
    /// Starts the client thread feeding `clock`.
    pub fn spawn(params: GpsdParams, clock: Arc<Mutex<ClockModel>>) -> std::io::Result<Self> {
        let shutdown = Arc::new(AtomicBool::new(false));
        let sd = shutdown.clone();
        let thread = std::thread::Builder::new()
            .name("gpsd".into())
            .spawn(move || client_loop(params, &clock, &sd))?;
        Ok(Self {
            thread: Some(thread),
            shutdown,
        })
    }

    /// Stops the thread (within about 200 ms).
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.shutdown.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for GpsdClient {
    fn drop(&mut self) {
        self.halt();
    }
}

const POLL: Duration = Duration::from_millis(200);

fn sleep_unless(shutdown: &AtomicBool, d: Duration) {
    let end = std::time::Instant::now() + d;
    while !shutdown.load(Ordering::Relaxed) {
        let left = end.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(POLL));
    }
}

fn client_loop(params: GpsdParams, clock: &Mutex<ClockModel>, shutdown: &AtomicBool) {
    let mut backoff = params.reconnect_min;
    while !shutdown.load(Ordering::Relaxed) {
        match session(params.addr, clock, shutdown) {
            Ok(got_data) => {
                if got_data {
                    backoff = params.reconnect_min;
                }
                tracing::warn!(gpsd = %params.addr, "gpsd closed the connection; reconnecting");
            }
            Err(e) => {
                tracing::warn!(gpsd = %params.addr, error = %e, retry_s = backoff.as_secs_f64(), "gpsd unreachable");
            }
        }
        sleep_unless(shutdown, backoff);
        backoff = (backoff * 2).min(params.reconnect_max);
    }
}

/// One connection; returns whether any report arrived.
fn session(
    addr: SocketAddr,
    clock: &Mutex<ClockModel>,
    shutdown: &AtomicBool,
) -> std::io::Result<bool> {
    let mut stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    stream.set_read_timeout(Some(POLL))?;
    stream.write_all(WATCH.as_bytes())?;
    tracing::info!(gpsd = %addr, "connected to gpsd");
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    let mut got = false;
    while !shutdown.load(Ordering::Relaxed) {
        match reader.read_line(&mut line) {
            Ok(0) => return Ok(got),
            Ok(_) => {
                got = true;
                match parse_line(&line, now_ns()) {
                    Ok(Some(s)) => {
                        if let Ok(mut c) = clock.lock() {
                            c.add(s);
                        }
                    }
                    Ok(None) => {}
                    Err(e) => tracing::debug!(error = %e, "gpsd line skipped"),
                }
                line.clear();
            }
            // A timeout keeps the partial line in `line` (read_line appends).
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso8601_times() {
        assert_eq!(parse_iso8601("1970-01-01T00:00:00Z"), Some(0));
        assert_eq!(
            parse_iso8601("2005-06-08T10:34:48.283Z"),
            Some(1_118_226_888_283_000_000)
        );
        assert_eq!(
            parse_iso8601("2024-02-29T23:59:59.123456789Z"),
            Some(1_709_251_199_123_456_789)
        );
        for bad in [
            "2005-06-08T10:34:48",
            "2005-13-08T10:34:48Z",
            "x",
            "2005-06-08T10:34:48.1e3Z",
        ] {
            assert_eq!(parse_iso8601(bad), None, "{bad}");
        }
    }

    #[test]
    fn reports_become_samples() {
        let pps = r#"{"class":"PPS","device":"/dev/pps0","real_sec":1765000000,"real_nsec":0,"clock_sec":1764999963,"clock_nsec":876543210,"precision":-20,"shm":"NTP2","qErr":-7}"#;
        let s = parse_line(pps, 5).expect("ok").expect("sample");
        assert_eq!(s.kind, SampleKind::Pps);
        assert_eq!(s.gps_ns, 1_765_000_000_000_000_000);
        assert_eq!(s.local_ns, 1_764_999_963_876_543_210);
        let toff = pps.replace("PPS", "TOFF");
        assert_eq!(
            parse_line(&toff, 5).expect("ok").expect("sample").kind,
            SampleKind::Toff
        );
        let tpv = r#"{"class":"TPV","device":"/dev/ttyS0","mode":3,"time":"2005-06-08T10:34:48.283Z","lat":46.5,"lon":7.4}"#;
        let s = parse_line(tpv, 42).expect("ok").expect("sample");
        assert_eq!((s.kind, s.local_ns), (SampleKind::Tpv, 42));
        let version =
            r#"{"class":"VERSION","release":"3.22","rev":"3.22","proto_major":3,"proto_minor":14}"#;
        assert_eq!(parse_line(version, 0), Ok(None));
        let no_fix = r#"{"class":"TPV","device":"/dev/ttyS0","mode":1}"#;
        assert_eq!(parse_line(no_fix, 0), Ok(None));
        assert!(parse_line("garbage", 0).is_err());
        assert!(parse_line(r#"{"class":"PPS","real_sec":1}"#, 0).is_err());
    }
}
