//! Scoring a fused output against ground truth (thesis Fig. 5.9 and more).
//!
//! The truth is sampled at the simulator's frame times; an output at its
//! own times. Each output point is compared with the truth of the same
//! tire (axle, side) of the truth vehicle it belongs to, **interpolated
//! linearly to the output's time** (at 80 km/h a vehicle moves 2.2 cm a
//! millisecond, so comparing with the nearest frame would score timing,
//! not position). Output points outside the truth's time span are not
//! scored.
//!
//! - **Vehicles**: each output vehicle is the truth vehicle its points are
//!   nearest to, by majority.
//! - **Per-frame maximum tire error**: for each (output time, output
//!   vehicle), the largest error over its tires, with the truth vehicle's
//!   X there (mean of its tires) — Fig. 5.9's axes; p50, p95, max, RMS.
//!   With a covered stretch of deck (`covered_x`), only the times the
//!   truth vehicle is wholly on it are scored (errors, RMS and identity
//!   switches): a few cameras are not answerable for the deck they do not
//!   see.
//! - **Coverage**: of the truth frames in which a vehicle is wholly on the
//!   covered deck (every tire within `covered_x`), the share in which every
//!   one of its tires has an output point within half a frame.
//! - **Identity switches**: per truth vehicle, how often the output vehicle
//!   matched to it changes from one scored time to the next.

use std::collections::{BTreeMap, BTreeSet};

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::{Side, TruthRecord};
use serde::Serialize;

/// Settings of the score.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoreParams {
    /// The stretch of deck the cameras cover (X, m); all of it when `None`.
    pub covered_x: Option<(f64, f64)>,
    /// The truth's frame period (ns): half of it is the coverage window.
    pub frame_ns: i64,
}

impl Default for ScoreParams {
    fn default() -> Self {
        Self {
            covered_x: None,
            frame_ns: 33_333_333,
        }
    }
}

/// One scored (time, vehicle).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameError {
    pub time_ns: i64,
    pub truth_vehicle: u32,
    pub output_vehicle: u64,
    /// Mean X of the truth vehicle's tires then (m).
    pub vehicle_x: f64,
    /// Largest tire error (m).
    pub max_error_m: f64,
    pub tires: usize,
}

/// The score.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    pub truth_vehicles: usize,
    pub output_vehicles: usize,
    /// Output vehicles no truth vehicle was near (phantoms).
    pub unmatched_output_vehicles: usize,
    pub scored_frames: usize,
    pub p50_m: f64,
    pub p95_m: f64,
    pub max_m: f64,
    /// RMS of every scored tire error (m).
    pub rms_m: f64,
    /// Share of the scored tire points whose error lies within their
    /// published 90 % ellipse (σX, σY: squared Mahalanobis distance below
    /// 4.61, the χ²(2) 90 % quantile): near 0.9 when the σ are honest,
    /// what a digital twin weighting by them needs.
    pub in_ellipse_90: f64,
    pub coverage: f64,
    pub covered_truth_frames: usize,
    pub identity_switches: usize,
    pub frames: Vec<FrameError>,
}

type TireKey = (u32, Side);

/// The χ²(2) 90 % quantile.
const CHI2_2_90: f64 = 4.61;

/// Truth of one vehicle: per tire, its (time, x, y) in time order.
#[derive(Debug, Default)]
struct TruthVehicle {
    tires: BTreeMap<TireKey, Vec<(i64, f64, f64)>>,
    /// Per frame time, the tires present.
    frames: BTreeMap<i64, Vec<(TireKey, f64)>>,
}

fn interpolate(track: &[(i64, f64, f64)], t: i64) -> Option<(f64, f64)> {
    let i = track.partition_point(|p| p.0 < t);
    if let Some(p) = track.get(i).filter(|p| p.0 == t) {
        return Some((p.1, p.2));
    }
    let (a, b) = (track.get(i.checked_sub(1)?)?, track.get(i)?);
    let w = (t - a.0) as f64 / (b.0 - a.0) as f64;
    Some((a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2)))
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Scores `output` against `truth`.
pub fn score(truth: &[TruthRecord], output: &[FusedRecord], params: &ScoreParams) -> Score {
    let mut tv: BTreeMap<u32, TruthVehicle> = BTreeMap::new();
    for r in truth {
        let v = tv.entry(r.vehicle).or_default();
        v.tires
            .entry((r.axle, r.side))
            .or_default()
            .push((r.time_ns, r.x, r.y));
        v.frames
            .entry(r.time_ns)
            .or_default()
            .push(((r.axle, r.side), r.x));
    }
    for v in tv.values_mut() {
        for t in v.tires.values_mut() {
            t.sort_by_key(|p| p.0);
        }
    }

    // Output points grouped by (vehicle, time).
    let mut out: BTreeMap<(u64, i64), Vec<&FusedRecord>> = BTreeMap::new();
    for r in output {
        out.entry((r.vehicle, r.time_ns)).or_default().push(r);
    }

    // Match each output vehicle to a truth vehicle by majority of nearest.
    let mut votes: BTreeMap<u64, BTreeMap<u32, usize>> = BTreeMap::new();
    for r in output {
        let best = tv
            .iter()
            .filter_map(|(&id, v)| {
                let (x, y) = interpolate(v.tires.get(&(r.axle, r.side))?, r.time_ns)?;
                Some((id, (x - r.x).hypot(y - r.y)))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((id, _)) = best {
            *votes.entry(r.vehicle).or_default().entry(id).or_default() += 1;
        }
    }
    let matched: BTreeMap<u64, u32> = votes
        .iter()
        .filter_map(|(&o, v)| v.iter().max_by_key(|(_, &n)| n).map(|(&t, _)| (o, t)))
        .collect();
    let output_ids: BTreeSet<u64> = output.iter().map(|r| r.vehicle).collect();

    // Per-frame errors.
    let mut frames = Vec::new();
    let mut all = Vec::new();
    let mut honest = 0usize;
    for (&(ov, t), pts) in &out {
        let Some(&tid) = matched.get(&ov) else {
            continue;
        };
        let v = &tv[&tid];
        let xs: Vec<f64> = v
            .tires
            .values()
            .filter_map(|tr| interpolate(tr, t).map(|(x, _)| x))
            .collect();
        // On a stretch of deck, only the times the vehicle is wholly on it.
        if let Some((a, b)) = params.covered_x {
            if !xs.iter().all(|x| (a..=b).contains(x)) {
                continue;
            }
        }
        let mut worst: Option<f64> = None;
        let mut n = 0;
        for r in pts {
            let Some((x, y)) = v
                .tires
                .get(&(r.axle, r.side))
                .and_then(|tr| interpolate(tr, t))
            else {
                continue;
            };
            let e = (x - r.x).hypot(y - r.y);
            all.push(e);
            let m2 = ((r.x - x) / r.sigma_x).powi(2) + ((r.y - y) / r.sigma_y).powi(2);
            if m2 < CHI2_2_90 {
                honest += 1;
            }
            worst = Some(worst.map_or(e, |w: f64| w.max(e)));
            n += 1;
        }
        if let Some(w) = worst {
            frames.push(FrameError {
                time_ns: t,
                truth_vehicle: tid,
                output_vehicle: ov,
                vehicle_x: xs.iter().sum::<f64>() / xs.len().max(1) as f64,
                max_error_m: w,
                tires: n,
            });
        }
    }

    // Identity switches: per truth vehicle, changes of the matched output
    // vehicle along time.
    let mut by_truth: BTreeMap<u32, Vec<(i64, u64)>> = BTreeMap::new();
    for f in &frames {
        by_truth
            .entry(f.truth_vehicle)
            .or_default()
            .push((f.time_ns, f.output_vehicle));
    }
    let mut identity_switches = 0;
    for seq in by_truth.values_mut() {
        seq.sort();
        identity_switches += seq.windows(2).filter(|w| w[0].1 != w[1].1).count();
    }

    // Coverage over truth frames wholly on the covered deck.
    let half = params.frame_ns / 2;
    let mut covered_frames = 0;
    let mut with_estimate = 0;
    // Output (time, axle, side) per truth vehicle.
    let mut estimates: BTreeMap<u32, BTreeMap<TireKey, Vec<i64>>> = BTreeMap::new();
    for r in output {
        if let Some(&tid) = matched.get(&r.vehicle) {
            estimates
                .entry(tid)
                .or_default()
                .entry((r.axle, r.side))
                .or_default()
                .push(r.time_ns);
        }
    }
    for e in estimates.values_mut() {
        for ts in e.values_mut() {
            ts.sort_unstable();
        }
    }
    for (tid, v) in &tv {
        for (&t, tires) in &v.frames {
            let on = tires
                .iter()
                .all(|(_, x)| params.covered_x.is_none_or(|(a, b)| (a..=b).contains(x)));
            if !on {
                continue;
            }
            covered_frames += 1;
            let est = estimates.get(tid);
            let all_seen = tires.iter().all(|(k, _)| {
                est.and_then(|e| e.get(k)).is_some_and(|ts| {
                    let i = ts.partition_point(|&s| s < t - half);
                    ts.get(i).is_some_and(|&s| s <= t + half)
                })
            });
            if all_seen {
                with_estimate += 1;
            }
        }
    }

    let mut sorted: Vec<f64> = frames.iter().map(|f| f.max_error_m).collect();
    sorted.sort_by(f64::total_cmp);
    let rms = if all.is_empty() {
        0.0
    } else {
        (all.iter().map(|e| e * e).sum::<f64>() / all.len() as f64).sqrt()
    };
    Score {
        truth_vehicles: tv.len(),
        output_vehicles: output_ids.len(),
        unmatched_output_vehicles: output_ids.len() - matched.len(),
        scored_frames: frames.len(),
        p50_m: quantile(&sorted, 0.5),
        p95_m: quantile(&sorted, 0.95),
        max_m: sorted.last().copied().unwrap_or(0.0),
        rms_m: rms,
        in_ellipse_90: if all.is_empty() {
            0.0
        } else {
            honest as f64 / all.len() as f64
        },
        coverage: if covered_frames == 0 {
            0.0
        } else {
            with_estimate as f64 / covered_frames as f64
        },
        covered_truth_frames: covered_frames,
        identity_switches,
        frames,
    }
}

impl Score {
    /// The table for a terminal.
    pub fn table(&self) -> String {
        let mut s = String::new();
        let row = |s: &mut String, k: &str, v: String| s.push_str(&format!("{k:<34} {v}\n"));
        row(
            &mut s,
            "vehicles (truth / output)",
            format!("{} / {}", self.truth_vehicles, self.output_vehicles),
        );
        row(
            &mut s,
            "output vehicles matching no truth",
            self.unmatched_output_vehicles.to_string(),
        );
        row(
            &mut s,
            "identity switches",
            self.identity_switches.to_string(),
        );
        row(
            &mut s,
            "coverage",
            format!(
                "{:.1} % of {} truth frames",
                self.coverage * 100.0,
                self.covered_truth_frames
            ),
        );
        row(&mut s, "scored frames", self.scored_frames.to_string());
        row(
            &mut s,
            "per-frame max tire error p50",
            format!("{:.1} cm", self.p50_m * 100.0),
        );
        row(
            &mut s,
            "per-frame max tire error p95",
            format!("{:.1} cm", self.p95_m * 100.0),
        );
        row(
            &mut s,
            "per-frame max tire error max",
            format!("{:.1} cm", self.max_m * 100.0),
        );
        row(
            &mut s,
            "tire error RMS",
            format!("{:.1} cm", self.rms_m * 100.0),
        );
        row(
            &mut s,
            "tire points in their 90 % ellipse",
            format!("{:.1} %", self.in_ellipse_90 * 100.0),
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckwatch_proto::VehicleClass;

    const FRAME: i64 = 33_333_333;

    /// A tri-axle truck at 20 m/s eastward from X = 0, tires at the given
    /// axle offsets behind the front, ±1.2 m.
    fn truth(frames: i64, vehicle: u32, x0: f64) -> Vec<TruthRecord> {
        let mut v = Vec::new();
        for k in 0..frames {
            let t = k * FRAME;
            for (axle, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
                for (side, y) in [(Side::N, 1.2), (Side::S, -1.2)] {
                    v.push(TruthRecord {
                        frame: k as u64,
                        time_ns: t,
                        vehicle,
                        class: VehicleClass::DumpTruck,
                        axle,
                        side,
                        x: x0 + 20.0 * t as f64 * 1e-9 - off,
                        y,
                    });
                }
            }
        }
        v
    }

    /// Output at the given times, from the truth's own motion, shifted by `dx`.
    fn output(times: &[i64], vehicle: u64, x0: f64, dx: f64) -> Vec<FusedRecord> {
        let mut v = Vec::new();
        for &t in times {
            for (axle, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
                for (side, y) in [(Side::N, 1.2), (Side::S, -1.2)] {
                    v.push(FusedRecord {
                        time_ns: t,
                        vehicle,
                        class: "dump_truck".into(),
                        axle,
                        side,
                        x: x0 + 20.0 * t as f64 * 1e-9 - off + dx,
                        y,
                        sigma_x: 0.05,
                        sigma_y: 0.05,
                    });
                }
            }
        }
        v
    }

    #[test]
    fn an_exact_output_between_frames_scores_zero_thanks_to_interpolation() {
        let gt = truth(30, 1, 10.0);
        // Output times 11 ms after each truth frame (another camera's clock).
        let times: Vec<i64> = (0..29).map(|k| k * FRAME + 11_000_000).collect();
        let s = score(&gt, &output(&times, 7, 10.0, 0.0), &ScoreParams::default());
        assert_eq!(
            (s.truth_vehicles, s.output_vehicles, s.identity_switches),
            (1, 1, 0)
        );
        assert!(s.max_m < 1e-9, "{}", s.max_m);
        assert_eq!(s.scored_frames, 29);
        // Every truth frame but the last has an output within half a frame.
        assert_eq!(s.covered_truth_frames, 30);
        assert!((s.coverage - 29.0 / 30.0).abs() < 1e-12, "{}", s.coverage);
    }

    #[test]
    fn the_share_of_points_in_their_ellipse_tells_honest_sigmas() {
        let gt = truth(30, 1, 10.0);
        let times: Vec<i64> = (0..30).map(|k| k * FRAME).collect();
        // σ 5 cm: 4 cm off is inside the 90 % ellipse, 20 cm is not.
        let near = score(&gt, &output(&times, 1, 10.0, 0.04), &ScoreParams::default());
        assert_eq!(near.in_ellipse_90, 1.0);
        let far = score(&gt, &output(&times, 1, 10.0, 0.2), &ScoreParams::default());
        assert_eq!(far.in_ellipse_90, 0.0);
        assert!(far.table().contains("in their 90 % ellipse"));
    }

    #[test]
    fn errors_coverage_and_identity_switches_are_counted() {
        let mut gt = truth(30, 1, 10.0);
        gt.extend(truth(30, 2, 40.0));
        let times: Vec<i64> = (0..30).map(|k| k * FRAME).collect();
        // Vehicle 1 tracked as output 5, then as output 6 (a switch), 4 cm off.
        let mut out = output(&times[..15], 5, 10.0, 0.04);
        out.extend(output(&times[15..], 6, 10.0, 0.04));
        // Vehicle 2 seen only in its first 10 frames, exactly.
        out.extend(output(&times[..10], 9, 40.0, 0.0));
        let s = score(&gt, &out, &ScoreParams::default());
        assert_eq!(s.truth_vehicles, 2);
        assert_eq!(s.output_vehicles, 3);
        assert_eq!(s.identity_switches, 1);
        assert!((s.max_m - 0.04).abs() < 1e-9);
        assert!((s.coverage - 40.0 / 60.0).abs() < 1e-12, "{}", s.coverage);
        // Only the frames with vehicle 2 wholly in 35..60 m count there.
        let p = ScoreParams {
            covered_x: Some((35.0, 60.0)),
            ..ScoreParams::default()
        };
        let s = score(&gt, &out, &p);
        assert!(s.covered_truth_frames < 60 && s.covered_truth_frames > 0);
        // Vehicle 1 (10 m on) is never wholly in 35..60: its 4 cm are not
        // scored, nor its switch; vehicle 2's exact frames are.
        assert!(s.scored_frames > 0 && s.scored_frames <= 10);
        assert!(s.max_m < 1e-9, "{}", s.max_m);
        assert_eq!(s.identity_switches, 0);
        assert!(s.table().contains("identity switches"));
    }
}
