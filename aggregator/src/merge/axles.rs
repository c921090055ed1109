//! Axles: a passage's slots placed along the vehicle and clustered into
//! axles, front first.

use std::collections::{BTreeMap, HashMap};

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::Side;

use super::slot::{side_line, Slot, TirePoint, SLOT_SPEED_TOLERANCE};
use super::vehicle::Vehicle;
use super::MergeParams;

/// A passage's observations by (axle, side) and grid bin.
pub(super) type AxleBins = BTreeMap<(u32, Side), BTreeMap<i64, Vec<TirePoint>>>;

/// Tires further apart than this (m) along the vehicle are on different
/// axles (the closest axles of a tandem are about 1.3 m apart).
pub(super) const AXLE_GAP_M: f64 = 0.7;

/// How far off its side's line of tires a slot may be (m).
pub(super) const LATERAL_TOLERANCE_M: f64 = 0.4;

/// Slots never seen in the same grid bin are placed relative to each other
/// from sightings at most this many bins apart.
pub(super) const LINK_BINS: i64 = 30;

/// The width of the kernel (m) of the density of pieces along the
/// vehicle whose peaks are the axles ([`axle_centres`]).
pub(super) const AXLE_KERNEL_M: f64 = 0.15;

/// The density's sampling along the vehicle (m).
pub(super) const AXLE_GRID_M: f64 = 0.02;

/// A piece joins an axle within this distance along the vehicle (m): half
/// a tandem's 1.3 m less a margin. Farther, it is between axles, a false
/// detection (a mask of two tires, of the truck passing), and is left out.
pub(super) const AXLE_JOIN_M: f64 = 0.5;

impl Vehicle {
    /// The fused records of the whole passage. Slots seen rarely (fewer
    /// than `min_slot_hits`, or than a fifth of the best slot's hits) are
    /// dropped as false detections; the rest are cut into pieces, one per
    /// node tire: a slot can hold different tires at different times (a
    /// side hidden for seconds comes back to slots others took meanwhile;
    /// the nodes' tire ids are not the merge's), a node's tire is one
    /// tire. Pieces off their side's line of tires or moving unlike the
    /// vehicle ([`SLOT_SPEED_TOLERANCE`]) are dropped. The rest, placed
    /// along the vehicle ([`Vehicle::along`]), are clustered into axles
    /// along the direction of travel ([`axle_centres`]), both sides
    /// together, so that an axle's N and S tires get the same number and a
    /// tire split over two slots is one again; every piece joins the axle
    /// nearest it, within [`AXLE_JOIN_M`].
    pub(super) fn records(&self, params: &MergeParams) -> Vec<FusedRecord> {
        let dir = if self.v[0] >= 0.0 { 1.0 } else { -1.0 };
        let pieces = self.steady_pieces(params);
        let axles = self.axle_bins(&pieces, dir, params.period_ns);
        self.fused(&axles, params.period_ns)
    }

    /// The slots kept for the passage, cut into pieces by node tire: slots
    /// seen often enough, pieces on their side's line of tires and moving
    /// with the vehicle.
    fn steady_pieces(&self, params: &MergeParams) -> Vec<Slot> {
        let best = self.slots.iter().map(|s| s.hits).max().unwrap_or(0);
        let floor = params.min_slot_hits.max(best / 5);
        let frequent: Vec<&Slot> = self.slots.iter().filter(|s| s.hits >= floor).collect();
        // A side's outer tires lie on one line along the vehicle: a piece
        // off that line (the median of the side's slots) by more than
        // LATERAL_TOLERANCE_M is something else (an inner tire, a shadow).
        // A piece's Y is its observations' median: the most precise single
        // one can be far off (a near-range mask).
        // The line moves with the vehicle (a lane change moves it metres):
        // at each bin it is the median of the side's slots within
        // LINE_WINDOW_BINS, and a piece's distance from it the median over
        // its bins.
        let (line_n, line_s) = (side_line(&frequent, Side::N), side_line(&frequent, Side::S));
        frequent
            .iter()
            .flat_map(|s| s.pieces())
            .filter(|s| {
                let line = if s.side == Some(Side::N) {
                    &line_n
                } else {
                    &line_s
                };
                s.off_line(line)
                    .is_some_and(|d| d.abs() <= LATERAL_TOLERANCE_M)
            })
            .filter(|s| {
                s.velocity().is_none_or(|v| {
                    (v[0] - self.v[0]).hypot(v[1] - self.v[1]) <= SLOT_SPEED_TOLERANCE
                })
            })
            .collect()
    }

    /// The `pieces` placed along the vehicle (direction of travel `dir`)
    /// and joined to their axles: (axle, side) → the bins of every piece
    /// there.
    fn axle_bins(&self, pieces: &[Slot], dir: f64, period_ns: i64) -> AxleBins {
        let refs: Vec<&Slot> = pieces.iter().collect();
        let along = self.along(&refs, dir, period_ns);
        let mut placed: Vec<(f64, &Slot)> = pieces
            .iter()
            .zip(along)
            .filter_map(|(s, a)| Some((a?, s)))
            .collect();
        placed.sort_by(|a, b| b.0.total_cmp(&a.0));
        let centres = axle_centres(&placed);
        let mut axles = AxleBins::new();
        for (along, piece) in placed {
            let nearest = centres
                .iter()
                .enumerate()
                .map(|(k, c)| (k, (c - along).abs()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let (Some((axle, d)), Some(side)) = (nearest, piece.side) else {
                continue;
            };
            if d > AXLE_JOIN_M {
                continue;
            }
            let bins = axles.entry((axle as u32, side)).or_default();
            for (&b, pts) in &piece.bins {
                bins.entry(b).or_default().extend(pts.iter().copied());
            }
        }
        axles
    }

    /// Where each slot sits along the vehicle (m, in the direction of
    /// travel `dir`, ±1), from the slots' simultaneous observations: for
    /// each pair of slots seen in the same grid bins, the median of their
    /// X difference there, weighted by the number of such bins; the
    /// positions are the weighted least-squares solution of all pairs'
    /// differences (one per group of slots linked by such pairs, fixed at
    /// one slot). Two slots never seen in the same bin are linked, with a
    /// small weight, by their sightings nearest in time, if at most
    /// [`LINK_BINS`] apart, the earlier carried along the velocity. A group, or a slot alone, is placed by its slots' most
    /// precise observations carried along the vehicle's mean velocity to a
    /// common time — the way every slot would be placed without the pairs,
    /// whose error grows with the time between the observations (a 0.1 m/s
    /// error in the mean speed is 1.5 m over 15 s of a slow truck). `None`
    /// for a slot with no observation.
    pub(super) fn along(&self, slots: &[&Slot], dir: f64, period_ns: i64) -> Vec<Option<f64>> {
        let n = slots.len();
        // Each slot's mean X per bin, carried to the bin's time.
        let xs: Vec<BTreeMap<i64, f64>> = slots
            .iter()
            .map(|s| {
                s.bins
                    .iter()
                    .map(|(&b, pts)| {
                        let t = b * period_ns;
                        let sum: f64 = pts.iter().map(|p| self.predict(p, t).0).sum();
                        (b, sum / pts.len().max(1) as f64)
                    })
                    .collect()
            })
            .collect();
        // (i, j, median of a_i - a_j, weight).
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let mut d: Vec<f64> = xs[i]
                    .iter()
                    .filter_map(|(b, xi)| Some((xi - xs[j].get(b)?) * dir))
                    .collect();
                if !d.is_empty() {
                    d.sort_by(f64::total_cmp);
                    pairs.push((i, j, d[d.len() / 2], d.len() as f64));
                    continue;
                }
                // Never seen together (a tire whose slot changed, a track
                // lost and started again): their sightings nearest in time,
                // if within LINK_BINS, carried along the velocity.
                let near = xs[i]
                    .iter()
                    .filter_map(|(&bi, &xi)| {
                        let after = xs[j].range(bi..).next();
                        let before = xs[j].range(..bi).next_back();
                        [after, before]
                            .into_iter()
                            .flatten()
                            .map(|(&bj, &xj)| ((bj - bi).abs(), bi, xi, bj, xj))
                            .min_by_key(|c| c.0)
                    })
                    .min_by_key(|c| c.0);
                if let Some((gap, bi, xi, bj, xj)) = near.filter(|c| c.0 <= LINK_BINS) {
                    let dt = (bj - bi) as f64 * period_ns as f64 * 1e-9;
                    let d = (xi + self.v[0] * dt - xj) * dir;
                    pairs.push((i, j, d, 1.0 / (1 + gap) as f64));
                }
            }
        }
        let fallback: Vec<Option<f64>> = slots
            .iter()
            .map(|s| Some(self.predict(s.best.as_ref()?, self.last_ns).0 * dir))
            .collect();
        let mut linked = vec![Vec::new(); n];
        for &(i, j, _, _) in &pairs {
            linked[i].push(j);
            linked[j].push(i);
        }
        let mut out = vec![None; n];
        let mut grouped = vec![false; n];
        for start in 0..n {
            if grouped[start] {
                continue;
            }
            // The slots linked to `start`.
            let mut members = vec![start];
            grouped[start] = true;
            let mut k = 0;
            while k < members.len() {
                for &other in &linked[members[k]] {
                    if !grouped[other] {
                        grouped[other] = true;
                        members.push(other);
                    }
                }
                k += 1;
            }
            let local = solve_offsets(&members, &pairs);
            let shifts: Vec<f64> = members
                .iter()
                .zip(&local)
                .filter_map(|(&m, a)| Some(fallback[m]? - a))
                .collect();
            if shifts.is_empty() {
                continue;
            }
            let shift = shifts.iter().sum::<f64>() / shifts.len() as f64;
            for (&m, a) in members.iter().zip(&local) {
                out[m] = Some(a + shift);
            }
        }
        out
    }
}

/// The axles' places along the vehicle, front first, from the `placed`
/// pieces (along, piece): the peaks of the pieces' density along the
/// vehicle (a Gaussian kernel of [`AXLE_KERNEL_M`] per piece, weighted by
/// its observations), the lower of two peaks within [`AXLE_GAP_M`] left
/// out, and a peak whose pieces (those within [`AXLE_JOIN_M`]) hold under
/// a fifth of the best peak's observations taken for false detections;
/// each place the weighted mean of its pieces. A density, not the gaps
/// between pieces: a few pieces between a tandem's axles (masks of both
/// tires, seen far off) would chain the two into one.
pub(super) fn axle_centres(placed: &[(f64, &Slot)]) -> Vec<f64> {
    let (Some(hi), Some(lo)) = (placed.first().map(|p| p.0), placed.last().map(|p| p.0)) else {
        return Vec::new();
    };
    let density = |a: f64| -> f64 {
        placed
            .iter()
            .map(|(x, s)| s.hits as f64 * (-0.5 * ((a - x) / AXLE_KERNEL_M).powi(2)).exp())
            .sum()
    };
    let steps = ((hi - lo) / AXLE_GRID_M).ceil() as usize + 2;
    let grid: Vec<(f64, f64)> = (0..=steps)
        .map(|k| {
            let a = lo - AXLE_GRID_M + k as f64 * AXLE_GRID_M;
            (a, density(a))
        })
        .collect();
    let mut peaks: Vec<(f64, f64)> = grid
        .windows(3)
        .filter(|w| w[1].1 > w[0].1 && w[1].1 >= w[2].1)
        .map(|w| w[1])
        .collect();
    // Highest first; a peak within AXLE_GAP_M of a higher one is part of it.
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut kept: Vec<f64> = Vec::new();
    for (a, _) in peaks {
        if kept.iter().all(|k| (k - a).abs() > AXLE_GAP_M) {
            kept.push(a);
        }
    }
    // Each peak's pieces: Σ hits · along, Σ hits.
    let mut mass = vec![(0.0, 0.0); kept.len()];
    for (x, s) in placed {
        let nearest = kept
            .iter()
            .enumerate()
            .map(|(k, c)| (k, (c - x).abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = nearest.filter(|n| n.1 <= AXLE_JOIN_M) {
            mass[k].0 += s.hits as f64 * x;
            mass[k].1 += s.hits as f64;
        }
    }
    let most = mass.iter().map(|m| m.1).fold(0.0, f64::max);
    let mut centres: Vec<f64> = mass
        .into_iter()
        .filter(|m| m.1 > 0.0 && m.1 >= most / 5.0)
        .map(|m| m.0 / m.1)
        .collect();
    centres.sort_by(|a, b| b.total_cmp(a));
    centres
}

/// The weighted least-squares positions of `members` (slot indices) from
/// pairwise differences `(i, j, a_i - a_j, weight)`, the first member at 0:
/// the normal equations (the weighted graph Laplacian, the first row
/// replaced by the gauge), solved by LU. The members are linked, so the
/// system is regular; zeros if it is not.
pub(super) fn solve_offsets(members: &[usize], pairs: &[(usize, usize, f64, f64)]) -> Vec<f64> {
    let m = members.len();
    let index: HashMap<usize, usize> = members.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
    let mut b = nalgebra::DVector::<f64>::zeros(m);
    for &(i, j, d, w) in pairs {
        let (Some(&p), Some(&q)) = (index.get(&i), index.get(&j)) else {
            continue;
        };
        a[(p, p)] += w;
        a[(q, q)] += w;
        a[(p, q)] -= w;
        a[(q, p)] -= w;
        b[p] += w * d;
        b[q] -= w * d;
    }
    a.row_mut(0).fill(0.0);
    a[(0, 0)] = 1.0;
    b[0] = 0.0;
    a.lu()
        .solve(&b)
        .map_or_else(|| vec![0.0; m], |x| x.iter().copied().collect())
}
