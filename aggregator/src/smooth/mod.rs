//! Smoothing of a completed passage (Rauch–Tung–Striebel).
//!
//! By default the vehicle is smoothed as one rigid body ([`smooth_rigid`]):
//! its tires at fixed places on it, one reference series from all of them,
//! smoothed as below, every tire written at every smoothed time. With
//! `rigid` off, or for a vehicle that does not move:
//!
//! Each tire's fused series — one point per output-grid time at most, each
//! with its σX, σY — is smoothed on its own by a constant-velocity model
//! per axis (state: position and velocity; process noise: white
//! acceleration of spectral density `accel_psd`), run forward as a Kalman
//! filter over every grid time from the tire's first point to its last,
//! then backward (RTS). What that gives:
//!
//! - every point is estimated from the whole passage, before and after it,
//!   weighted by the points' covariances: a lone far-range point with a
//!   large σ no longer stands for itself;
//! - grid times without a point, inside gaps up to `max_gap_ns`, get an
//!   estimate with its (larger) σ; a longer gap splits the series;
//! - points whose innovation is improbable (squared Mahalanobis distance
//!   above `gate_chi2`, χ²(2)) are left out as outliers, unless
//!   `reset_after` of them come in a row: then the filter restarts there
//!   (the model was wrong, not the points);
//! - each output has its velocity, from which the passage's speed profile
//!   is made.
//!
//! Pure: points in, smoothed points out.

mod body;
mod rigid;
mod rts;

#[cfg(test)]
mod tests;

use std::collections::BTreeMap;

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::Side;
use serde::{Deserialize, Serialize};

use crate::merge::Passage;

pub use rigid::smooth_rigid;
pub use rts::{smooth_series, Point, Smoothed};

/// Settings of the smoother; `[smooth]` in the config, durations in
/// seconds there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmoothParams {
    /// Off: passages are written as merged, unsmoothed.
    pub enabled: bool,
    /// Spectral density of the white acceleration (m²/s³): how fast a
    /// vehicle may change speed or heading. 0.5 follows braking at 2 m/s²
    /// and a lane change at 80 km/h within a few centimetres.
    pub accel_psd: f64,
    /// Gaps (without points) up to this long are filled; a longer gap
    /// splits the series (GPS ns; `max_gap_s`).
    #[serde(rename = "max_gap_s", with = "deckwatch_proto::config::seconds")]
    pub max_gap_ns: i64,
    /// Innovations beyond this squared Mahalanobis distance are outliers
    /// (13.8: χ²(2) 99.9 %).
    pub gate_chi2: f64,
    /// So many outliers in a row (at least 1) restart the filter at the
    /// next point.
    pub reset_after: usize,
    /// 1σ of the initial velocity about the vehicle's mean velocity (m/s).
    #[serde(rename = "velocity_sigma_m_s")]
    pub velocity_sigma: f64,
    /// Smooth the vehicle as one rigid body ([`smooth_rigid`]) rather
    /// than each tire on its own.
    pub rigid: bool,
}

impl Default for SmoothParams {
    fn default() -> Self {
        Self {
            enabled: true,
            accel_psd: 0.5,
            max_gap_ns: 500_000_000,
            gate_chi2: 13.8,
            reset_after: 5,
            velocity_sigma: 2.0,
            rigid: true,
        }
    }
}

impl SmoothParams {
    /// Smoothing turned off (the other settings their defaults).
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }
}

/// The smoothing stage of the chain: each completed passage's fused
/// records smoothed along its velocity ([`smooth_passage`]), with the
/// vehicle's velocity per output time; with smoothing off, passages pass
/// as they are.
#[derive(Debug, Clone, PartialEq)]
pub struct Smoother {
    params: SmoothParams,
    /// The output grid's period (GPS ns), the merge's.
    period_ns: i64,
}

impl Smoother {
    pub fn new(params: SmoothParams, period_ns: i64) -> Self {
        Self { params, period_ns }
    }

    /// Passage `p` smoothed: its records and velocities replaced.
    pub fn passage(&self, mut p: Passage) -> Passage {
        if self.params.enabled {
            let s = smooth_passage(&p.records, p.velocity, self.period_ns, &self.params);
            p.records = s.records;
            p.velocities = s.velocity;
        }
        p
    }
}

/// A passage smoothed: the records, and per grid time the vehicle's
/// velocity (mean over its tires).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SmoothedPassage {
    pub records: Vec<FusedRecord>,
    pub velocity: Vec<(i64, [f64; 2])>,
}

/// Smooths one vehicle's records: as a rigid body ([`smooth_rigid`]) when
/// `params.rigid` and the vehicle moves, otherwise each tire (axle, side)
/// on its own.
pub fn smooth_passage(
    records: &[FusedRecord],
    v0: [f64; 2],
    period_ns: i64,
    params: &SmoothParams,
) -> SmoothedPassage {
    if params.rigid {
        if let Some(s) = smooth_rigid(records, v0, period_ns, params) {
            return s;
        }
    }
    smooth_tires(records, v0, period_ns, params)
}

/// A smoothed record of `like`'s vehicle (its id and class): tire `(axle,
/// side)` at `t` (GPS ns), at `xy` with 1σ `sigma` (m).
fn record(
    like: &FusedRecord,
    t: i64,
    (axle, side): (u32, Side),
    [x, y]: [f64; 2],
    [sigma_x, sigma_y]: [f64; 2],
) -> FusedRecord {
    FusedRecord {
        time_ns: t,
        vehicle: like.vehicle,
        class: like.class.clone(),
        axle,
        side,
        x,
        y,
        sigma_x,
        sigma_y,
    }
}

/// Smooths every tire (axle, side) of one vehicle's records on its own.
pub fn smooth_tires(
    records: &[FusedRecord],
    v0: [f64; 2],
    period_ns: i64,
    params: &SmoothParams,
) -> SmoothedPassage {
    let mut series: BTreeMap<(u32, Side), Vec<Point>> = BTreeMap::new();
    for r in records {
        series.entry((r.axle, r.side)).or_default().push(Point {
            t: r.time_ns,
            x: r.x,
            y: r.y,
            sigma_x: r.sigma_x,
            sigma_y: r.sigma_y,
        });
    }
    let Some(proto) = records.first() else {
        return SmoothedPassage::default();
    };
    let mut out = Vec::new();
    let mut vel: BTreeMap<i64, ([f64; 2], usize)> = BTreeMap::new();
    for ((axle, side), mut pts) in series {
        pts.sort_by_key(|p| p.t);
        for s in smooth_series(&pts, v0, period_ns, params) {
            let e = vel.entry(s.t).or_insert(([0.0; 2], 0));
            e.0[0] += s.vx;
            e.0[1] += s.vy;
            e.1 += 1;
            out.push(record(
                proto,
                s.t,
                (axle, side),
                [s.x, s.y],
                [s.sigma_x, s.sigma_y],
            ));
        }
    }
    out.sort_by_key(|r| (r.time_ns, r.axle, r.side));
    SmoothedPassage {
        records: out,
        velocity: vel
            .into_iter()
            .map(|(t, (v, n))| (t, [v[0] / n as f64, v[1] / n as f64]))
            .collect(),
    }
}
