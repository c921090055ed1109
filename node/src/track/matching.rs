//! Deep SORT's association: cost matrices and their optimal assignment.
//!
//! - [`gated_appearance_cost`]: the matching cascade's cost, the smallest
//!   cosine distance between a detection's feature and a track's gallery,
//!   [`INFEASIBLE`] outside the Kalman filter's χ²(4) 95 % gate (Wojke et
//!   al. 2017, Eq. 2 and 5).
//! - [`iou_cost`]: `1 − IoU` of a track's predicted box and a detection's.
//! - [`min_cost_matching`]: Kuhn–Munkres (the `pathfinding` crate) on a
//!   row-major cost matrix; pairs over the threshold are dropped, so it
//!   returns matches plus the unmatched rows (tracks) and columns
//!   (detections).

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use super::deepsort::{Track, TrackInput};
use super::kalman::{Measurement, GATE_CHI2_4};

/// Cost standing for "forbidden".
pub(super) const INFEASIBLE: f32 = 1e5;

/// (matches as (row, column), unmatched rows, unmatched columns), each in
/// the callers' indices.
pub(super) type Assignment = (Vec<(usize, usize)>, Vec<usize>, Vec<usize>);

/// The cascade's cost of `rows` (indices into `tracks`) against `cols`
/// (indices into `detections` and `measurements`), row-major.
pub(super) fn gated_appearance_cost(
    tracks: &[Track],
    rows: &[usize],
    detections: &[TrackInput],
    measurements: &[Measurement],
    cols: &[usize],
) -> Vec<f32> {
    rows.iter()
        .flat_map(|&k| {
            let t = &tracks[k];
            cols.iter().map(move |&d| (t, d))
        })
        .map(|(t, d)| {
            if t.filter.gating_distance(&measurements[d]) > GATE_CHI2_4 {
                INFEASIBLE
            } else {
                t.appearance_cost(&detections[d].feature)
            }
        })
        .collect()
}

/// `1 − IoU` of `rows`' predicted boxes (indices into `tracks`) against
/// `cols` (indices into `detections`), row-major.
pub(super) fn iou_cost(
    tracks: &[Track],
    rows: &[usize],
    detections: &[TrackInput],
    cols: &[usize],
) -> Vec<f32> {
    rows.iter()
        .flat_map(|&k| {
            let b = tracks[k].predicted_box();
            cols.iter().map(move |&d| (b, d))
        })
        .map(|(b, d)| 1.0 - b.iou(&detections[d].bbox))
        .collect()
}

/// Optimal assignment of `rows` to `cols` under `cost` (row-major), pairs
/// costing more than `max` dropped. Unmatched rows and columns keep their
/// order.
pub(super) fn min_cost_matching(
    cost: &[f32],
    rows: &[usize],
    cols: &[usize],
    max: f32,
) -> Assignment {
    if rows.is_empty() || cols.is_empty() {
        return (Vec::new(), rows.to_vec(), cols.to_vec());
    }
    let (nr, nc) = (rows.len(), cols.len());
    // Integer costs (µ-units) for Kuhn–Munkres; over-threshold pairs cost
    // just above it, so they are only taken when nothing better exists and
    // are then dropped. The solver needs rows ≤ columns: transpose if not.
    let scaled = |r: usize, c: usize| {
        let v = cost[r * nc + c].min(max + 1e-5);
        (f64::from(v) * 1e6).round() as i64
    };
    let transpose = nr > nc;
    let (a, b) = if transpose { (nc, nr) } else { (nr, nc) };
    let m = Matrix::from_fn(a, b, |(i, j)| {
        if transpose {
            scaled(j, i)
        } else {
            scaled(i, j)
        }
    });
    let (_, assign) = kuhn_munkres_min(&m);
    let mut matched_r = vec![false; nr];
    let mut matched_c = vec![false; nc];
    let mut matches = Vec::new();
    for (i, &j) in assign.iter().enumerate() {
        let (r, c) = if transpose { (j, i) } else { (i, j) };
        if cost[r * nc + c] <= max {
            matches.push((rows[r], cols[c]));
            matched_r[r] = true;
            matched_c[c] = true;
        }
    }
    let ur = (0..nr)
        .filter(|&r| !matched_r[r])
        .map(|r| rows[r])
        .collect();
    let uc = (0..nc)
        .filter(|&c| !matched_c[c])
        .map(|c| cols[c])
        .collect();
    (matches, ur, uc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assignments_are_optimal_and_respect_the_threshold() {
        // 3 rows × 2 columns (transposed inside).
        let cost = [0.1, 0.9, 0.2, 0.15, 0.95, 0.96];
        let (m, ur, uc) = min_cost_matching(&cost, &[10, 11, 12], &[20, 21], 0.5);
        let mut m = m;
        m.sort();
        assert_eq!(m, vec![(10, 20), (11, 21)]);
        assert_eq!((ur, uc), (vec![12], vec![]));
        let (m, ur, uc) = min_cost_matching(&[0.8], &[1], &[2], 0.5);
        assert!(m.is_empty() && ur == vec![1] && uc == vec![2]);
    }
}
