//! The clock model: the offset and drift between the node's local clock and
//! GPS time, fitted from gpsd's reports, and the sync state.
//!
//! Pure: samples come in with the local time they were taken at, questions
//! are asked at a local time; nothing here reads a clock.
//!
//! - **PPS** samples (`local` = the host clock at the pulse, `gps` = the
//!   second it marks) are precise to microseconds. The last `window` of them
//!   are fitted with a straight line `offset(t) = a + b·(t − t_ref)` by least
//!   squares; samples further than `outlier_us` from a first fit are
//!   rejected and the line refitted. With at least `lock_after` inliers, the
//!   latest within `holdover_after_s`, the clock is **locked**.
//! - When `lock_after` samples in a row disagree with the fit (the host
//!   clock was stepped, or gpsd restarted with another offset), the old
//!   samples are dropped and the fit restarts from the new ones.
//! - Without a PPS for `holdover_after_s` a locked clock is in **holdover**:
//!   frames are stamped by extrapolating the last fit, with an uncertainty
//!   growing by [`HOLDOVER_WANDER`] per second, for up to `max_holdover_s`.
//! - **TPV** times and **TOFF** reports (NMEA arrival times: tens of
//!   milliseconds of serial latency) give a **coarse** offset, the median
//!   of the last few.

use std::collections::VecDeque;

use deckwatch_proto::SyncState;

use crate::frame::GpsStamp;

/// Frequency wander assumed of a free-running host oscillator in holdover
/// (0.5 ppm: temperature drift of a Raspberry Pi crystal over minutes).
pub const HOLDOVER_WANDER: f64 = 0.5e-6;
/// 1σ of a coarse (TPV/TOFF) offset, ns.
pub const COARSE_SIGMA_NS: f64 = 50e6;
/// Coarse samples kept for the median.
const COARSE_KEEP: usize = 9;

/// What kind of report a sample came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleKind {
    Pps,
    Toff,
    Tpv,
}

/// One observation of the local clock against GPS time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockSample {
    pub kind: SampleKind,
    /// Local clock (ns since the Unix epoch, as the host keeps it).
    pub local_ns: i64,
    /// GPS-derived UTC at the same instant (ns since the Unix epoch).
    pub gps_ns: i64,
}

/// The fitted line, offsets relative to `base`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    t_ref: i64,
    a: f64,
    b: f64,
    var_a: f64,
    var_b: f64,
    inliers: usize,
}

impl Fit {
    fn offset(&self, local_ns: i64) -> f64 {
        self.a + self.b * (local_ns - self.t_ref) as f64
    }

    fn sigma(&self, local_ns: i64) -> f64 {
        let dt = (local_ns - self.t_ref) as f64;
        (self.var_a + dt * dt * self.var_b).sqrt()
    }
}

/// Settings of the model (from `[clock]`, [`super::ClockSection`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockParams {
    pub lock_after: usize,
    pub window: usize,
    pub holdover_after_ns: i64,
    pub max_holdover_ns: i64,
    pub outlier_ns: f64,
}

/// The clock model. See the module docs.
#[derive(Debug, Clone)]
pub struct ClockModel {
    params: ClockParams,
    /// Offsets are kept relative to this (the first sample's), so that
    /// f64 keeps nanoseconds even when the host clock is years off.
    base: Option<i64>,
    /// (local, offset − base) of recent PPS samples.
    pps: VecDeque<(i64, f64)>,
    /// Consecutive PPS samples the fit did not explain.
    disagreeing: VecDeque<(i64, f64)>,
    fit: Option<Fit>,
    last_pps: Option<i64>,
    /// (local, offset − base) of recent coarse samples.
    coarse: VecDeque<(i64, f64)>,
    /// Samples counted by kind and rejections, for the status message.
    pub counts: ClockCounts,
}

/// Counters of the model's input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClockCounts {
    pub pps: u64,
    pub toff: u64,
    pub tpv: u64,
    pub outliers: u64,
    pub resets: u64,
}

impl ClockModel {
    pub fn new(params: ClockParams) -> Self {
        Self {
            params,
            base: None,
            pps: VecDeque::new(),
            disagreeing: VecDeque::new(),
            fit: None,
            last_pps: None,
            coarse: VecDeque::new(),
            counts: ClockCounts::default(),
        }
    }

    /// Takes one sample.
    pub fn add(&mut self, s: ClockSample) {
        let offset = s.gps_ns.wrapping_sub(s.local_ns);
        let base = *self.base.get_or_insert(offset);
        let rel = offset.wrapping_sub(base) as f64;
        match s.kind {
            SampleKind::Pps => {
                self.counts.pps += 1;
                self.add_pps(s.local_ns, rel);
            }
            SampleKind::Toff | SampleKind::Tpv => {
                if s.kind == SampleKind::Toff {
                    self.counts.toff += 1;
                } else {
                    self.counts.tpv += 1;
                }
                self.coarse.push_back((s.local_ns, rel));
                while self.coarse.len() > COARSE_KEEP {
                    self.coarse.pop_front();
                }
            }
        }
    }

    fn add_pps(&mut self, local: i64, rel: f64) {
        if self.last_pps.is_some_and(|t| local <= t) {
            // A repeated or out-of-order report: ignore.
            return;
        }
        self.last_pps = Some(local);
        if let Some(fit) = self.fit.filter(|f| f.inliers >= self.params.lock_after) {
            if (rel - fit.offset(local)).abs() > self.params.outlier_ns.max(4.0 * fit.sigma(local))
            {
                self.counts.outliers += 1;
                self.disagreeing.push_back((local, rel));
                if self.disagreeing.len() >= self.params.lock_after {
                    // The clock relation changed: start again from the new samples.
                    self.counts.resets += 1;
                    self.pps = std::mem::take(&mut self.disagreeing);
                    self.fit = fit_line(&self.pps, self.params.outlier_ns);
                }
                return;
            }
        }
        self.disagreeing.clear();
        self.pps.push_back((local, rel));
        while self.pps.len() > self.params.window {
            self.pps.pop_front();
        }
        self.fit = fit_line(&self.pps, self.params.outlier_ns);
    }

    fn locked_fit(&self) -> Option<Fit> {
        self.fit.filter(|f| f.inliers >= self.params.lock_after)
    }

    fn coarse_offset(&self, now: i64) -> Option<f64> {
        let mut recent: Vec<f64> = self
            .coarse
            .iter()
            .filter(|(t, _)| now - t <= self.params.max_holdover_ns)
            .map(|(_, o)| *o)
            .collect();
        if recent.is_empty() {
            return None;
        }
        recent.sort_by(f64::total_cmp);
        Some(recent[recent.len() / 2])
    }

    /// The state of the clock at local time `now`.
    pub fn state(&self, now: i64) -> SyncState {
        if let (Some(_), Some(last)) = (self.locked_fit(), self.last_pps) {
            let age = now - last;
            if age <= self.params.holdover_after_ns {
                return SyncState::Locked;
            }
            if age <= self.params.max_holdover_ns {
                return SyncState::Holdover;
            }
        }
        if self.coarse_offset(now).is_some() {
            SyncState::Coarse
        } else {
            SyncState::Unsynced
        }
    }

    /// GPS time minus local time at local time `now` (ns), when known.
    pub fn offset_ns(&self, now: i64) -> Option<f64> {
        let base = self.base? as f64;
        match self.state(now) {
            SyncState::Locked | SyncState::Holdover => {
                self.locked_fit().map(|f| base + f.offset(now))
            }
            SyncState::Coarse => self.coarse_offset(now).map(|o| base + o),
            SyncState::Unsynced => None,
        }
    }

    /// Stamps a frame captured at local time `local_ns` (asked at `now`).
    /// Unsynced frames carry the local time itself and an uncertainty of
    /// one second, which is a label, not a measurement.
    pub fn stamp(&self, local_ns: i64, now: i64) -> GpsStamp {
        let state = self.state(now);
        let base = self.base.unwrap_or(0);
        let (offset, sigma) = match (state, self.locked_fit()) {
            (SyncState::Locked, Some(f)) => (f.offset(local_ns), f.sigma(local_ns)),
            (SyncState::Holdover, Some(f)) => {
                let age = (local_ns - self.last_pps.unwrap_or(local_ns)).max(0) as f64;
                (
                    f.offset(local_ns),
                    f.sigma(local_ns) + HOLDOVER_WANDER * age,
                )
            }
            _ => match self.coarse_offset(now) {
                Some(o) => (o, COARSE_SIGMA_NS),
                None => (0.0, 1e9),
            },
        };
        let offset = if state == SyncState::Unsynced {
            0
        } else {
            base.wrapping_add(offset.round() as i64)
        };
        GpsStamp {
            gps_ns: local_ns.wrapping_add(offset),
            sync: state,
            sigma_ns: sigma.max(1.0).round() as u64,
        }
    }
}

/// Least-squares line through (t, offset) samples, refitted without those
/// further than `outlier` from the first fit.
fn fit_line(samples: &VecDeque<(i64, f64)>, outlier: f64) -> Option<Fit> {
    let all: Vec<(i64, f64)> = samples.iter().copied().collect();
    let first = lsq(&all)?;
    let kept: Vec<(i64, f64)> = all
        .iter()
        .copied()
        .filter(|&(t, o)| (o - first.offset(t)).abs() <= outlier)
        .collect();
    if kept.len() < 2 {
        return Some(Fit {
            inliers: kept.len(),
            ..first
        });
    }
    lsq(&kept)
}

fn lsq(pts: &[(i64, f64)]) -> Option<Fit> {
    let n = pts.len();
    let &(t_ref, _) = pts.last()?;
    let xs: Vec<f64> = pts.iter().map(|&(t, _)| (t - t_ref) as f64).collect();
    let nf = n as f64;
    let mx = xs.iter().sum::<f64>() / nf;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / nf;
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let sxy: f64 = xs.iter().zip(pts).map(|(x, p)| (x - mx) * (p.1 - my)).sum();
    let b = if n >= 2 && sxx > 0.0 { sxy / sxx } else { 0.0 };
    let a = my - b * mx;
    // Residual variance, with a floor of 100 ns (1σ of a PPS edge through
    // a kernel interrupt) so that few perfect samples do not claim 0 ns.
    let dof = n.saturating_sub(2).max(1) as f64;
    let s2 = (xs
        .iter()
        .zip(pts)
        .map(|(x, p)| (p.1 - a - b * x).powi(2))
        .sum::<f64>()
        / dof)
        .max(100.0f64.powi(2));
    let var_b = if sxx > 0.0 { s2 / sxx } else { 0.0 };
    // Variance of the line at t_ref (x = 0): s²(1/n + mx²/sxx).
    let var_a = s2 / nf + mx * mx * var_b;
    Some(Fit {
        t_ref,
        a,
        b,
        var_a,
        var_b,
        inliers: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SEC: i64 = 1_000_000_000;

    fn params() -> ClockParams {
        ClockParams {
            lock_after: 4,
            window: 32,
            holdover_after_ns: 3 * SEC,
            max_holdover_ns: 60 * SEC,
            outlier_ns: 50_000.0,
        }
    }

    /// GPS − local of a host clock 37.1234567 s slow, running 20 ppm fast.
    fn truth(local: i64) -> f64 {
        37.123_456_7e9 - 20e-6 * (local - T0) as f64
    }

    const T0: i64 = 1_765_000_000 * SEC;

    fn pps(m: &mut ClockModel, k: i64, jitter: f64) {
        let local = T0 + k * SEC + 1_234;
        m.add(ClockSample {
            kind: SampleKind::Pps,
            local_ns: local,
            gps_ns: local + (truth(local) + jitter).round() as i64,
        });
    }

    #[test]
    fn pps_locks_with_sub_microsecond_offset_and_drift() {
        let mut m = ClockModel::new(params());
        assert_eq!(m.state(T0), SyncState::Unsynced);
        let jitter = [300.0, -250.0, 120.0, -80.0, 0.0, 200.0, -310.0, 90.0];
        for k in 0..3 {
            pps(&mut m, k, jitter[k as usize]);
            assert_ne!(m.state(T0 + k * SEC), SyncState::Locked);
        }
        for k in 3..40 {
            pps(&mut m, k, jitter[(k % 8) as usize]);
        }
        let now = T0 + 39 * SEC + 500_000_000;
        assert_eq!(m.state(now), SyncState::Locked);
        let err = m.offset_ns(now).expect("offset") - truth(now);
        assert!(err.abs() < 200.0, "offset error {err} ns");
        let s = m.stamp(now, now);
        assert!(s.sigma_ns < 1_000, "{s:?}");
        assert!((s.gps_ns as f64 - (now as f64 + truth(now))).abs() < 300.0);
    }

    #[test]
    fn holdover_then_recovery_after_a_step() {
        let mut m = ClockModel::new(params());
        for k in 0..10 {
            pps(&mut m, k, 0.0);
        }
        let quiet = T0 + 15 * SEC;
        assert_eq!(m.state(quiet), SyncState::Holdover);
        let s = m.stamp(quiet, quiet);
        assert!(s.sigma_ns > 2_500, "holdover uncertainty grows: {s:?}");
        assert!((s.gps_ns as f64 - (quiet as f64 + truth(quiet))).abs() < 1_000.0);
        assert_eq!(m.state(T0 + 100 * SEC), SyncState::Unsynced);
        // The host clock was stepped by 2 ms meanwhile: new samples disagree,
        // and after lock_after of them the model follows.
        for k in 100..106 {
            let local = T0 + k * SEC;
            m.add(ClockSample {
                kind: SampleKind::Pps,
                local_ns: local,
                gps_ns: local + truth(local) as i64 + 2_000_000,
            });
        }
        let now = T0 + 105 * SEC;
        assert_eq!(m.state(now), SyncState::Locked);
        let err = m.offset_ns(now).expect("offset") - (truth(now) + 2e6);
        assert!(err.abs() < 200.0, "{err}");
        assert_eq!(m.counts.resets, 1);
    }

    #[test]
    fn a_single_wild_pps_is_rejected() {
        let mut m = ClockModel::new(params());
        for k in 0..10 {
            pps(&mut m, k, 0.0);
        }
        pps(&mut m, 10, 5e6);
        pps(&mut m, 11, 0.0);
        let now = T0 + 11 * SEC;
        assert!((m.offset_ns(now).expect("offset") - truth(now)).abs() < 200.0);
        assert_eq!(m.counts.outliers, 1);
    }

    #[test]
    fn tpv_alone_is_coarse_even_when_years_off() {
        let mut m = ClockModel::new(params());
        let local = T0;
        let gps = 1_118_227_000 * SEC; // 2005
        m.add(ClockSample {
            kind: SampleKind::Tpv,
            local_ns: local,
            gps_ns: gps,
        });
        assert_eq!(m.state(local + SEC), SyncState::Coarse);
        let s = m.stamp(local + SEC, local + SEC);
        assert_eq!(s.gps_ns, gps + SEC);
        assert_eq!(s.sigma_ns, COARSE_SIGMA_NS as u64);
    }
}
