//! The rigid body's geometry: its yaw, its axes squared to the tires'
//! lines, an axle's two tires at one place along it.

use std::collections::BTreeMap;

use deckwatch_proto::Side;

use super::rigid::RigidPoint;

/// Half-width of the window (ns) over which the body's yaw is averaged
/// ([`smooth_rigid`]): a lane change takes some seconds, the velocity's
/// direction is noisy from frame to frame.
pub(super) const YAW_WINDOW_NS: i64 = 500_000_000;

/// The tires seen at one time fix the body's yaw only when they are this
/// far apart along it (m): the axles of a truck, not the two tires of one.
pub(super) const YAW_MIN_SPREAD_M: f64 = 1.0;

/// An axle's N and S tires are written at one place along the body when
/// their own fits are within this of each other (m); farther apart, they
/// are taken for different things and kept apart.
pub(super) const AXLE_SHARE_TOLERANCE_M: f64 = 0.3;

/// An axle's N and S tires lie on one line across the body (the axle), so
/// they share their offset along it: the weighted mean of both sides'
/// points. Each side is seen by its own shoulder's cameras, whose contact
/// points are off along the deck in different ways, so the shared offset
/// also cancels much of what the two sides' fits each keep
/// (`docs/aggregator.md`).
/// `sum` and `weight` are the offset fit's weighted sums per tire and
/// axis; `offset` has each tire's own fit and gets the shared ones.
pub(super) fn share_axles(
    keys: &[(u32, Side)],
    sum: &[[f64; 2]],
    weight: &[[f64; 2]],
    offset: &mut [[f64; 2]],
) {
    for (k, &(axle, side)) in keys.iter().enumerate() {
        if side != Side::N {
            continue;
        }
        let Some(j) = keys.iter().position(|&o| o == (axle, Side::S)) else {
            continue;
        };
        let w = weight[k][0] + weight[j][0];
        if weight[k][0] > 0.0
            && weight[j][0] > 0.0
            && (offset[k][0] - offset[j][0]).abs() <= AXLE_SHARE_TOLERANCE_M
        {
            let along = (sum[k][0] + sum[j][0]) / w;
            offset[k][0] = along;
            offset[j][0] = along;
        }
    }
}

/// Turns the body's axes so that each side's tires lie on a line along
/// it: the pooled slope of the tires' offsets across on their offsets
/// along, within each side (weighted by the across weights), is a turn
/// the fit cannot see otherwise — each tire's own offset across absorbs a
/// constant yaw error — and [`share_axles`] needs the axles square to the
/// body (a yaw error ε puts an axle's N tire 2.8 m · ε ahead of its S
/// tire). The offsets are turned back by the slope's angle and the yaw
/// forward, so the fitted points do not move.
pub(super) fn square_body(
    keys: &[(u32, Side)],
    weight: &[[f64; 2]],
    offset: &mut [[f64; 2]],
    yaw: &mut BTreeMap<i64, f64>,
) {
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for side in [Side::N, Side::S] {
        let tires: Vec<usize> = (0..keys.len())
            .filter(|&k| keys[k].1 == side && weight[k][1] > 0.0)
            .collect();
        let w: f64 = tires.iter().map(|&k| weight[k][1]).sum();
        if tires.len() < 2 || w <= 0.0 {
            continue;
        }
        let mean = |a: usize| {
            tires
                .iter()
                .map(|&k| weight[k][1] * offset[k][a])
                .sum::<f64>()
                / w
        };
        let (mx, my) = (mean(0), mean(1));
        for &k in &tires {
            let (dx, dy) = (offset[k][0] - mx, offset[k][1] - my);
            sxy += weight[k][1] * dx * dy;
            sxx += weight[k][1] * dx * dx;
        }
    }
    if sxx <= 0.0 {
        return;
    }
    let angle = (sxy / sxx).atan();
    if !angle.is_finite() {
        return;
    }
    for o in offset.iter_mut() {
        *o = rotate(*o, -angle);
    }
    for d in yaw.values_mut() {
        *d += angle;
    }
}

/// `v` rotated by `angle` (radians).
pub(super) fn rotate(v: [f64; 2], angle: f64) -> [f64; 2] {
    let (s, c) = angle.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// The body's yaw at each reference time, updated from the fit's
/// residuals: a turned body moves its tires across in proportion to their
/// place along it, so at each time the slope of the residuals across on
/// the offsets along (weighted least squares, where the tires seen then
/// are at least [`YAW_MIN_SPREAD_M`] apart along the body) is the yaw's
/// error; it is averaged over ±[`YAW_WINDOW_NS`], each time weighted by
/// how well it fixes the slope. Times without such a window keep their
/// yaw.
pub(super) fn update_yaw(
    obs: &[RigidPoint],
    offset: &[[f64; 2]],
    scatter: &[[f64; 2]],
    reference: &BTreeMap<i64, ([f64; 2], [f64; 2])>,
    yaw: &mut BTreeMap<i64, f64>,
) {
    // Per time: Σw, Σw·x, Σw·x², Σw·r, Σw·x·r (x along, r the residual across).
    let mut sums: BTreeMap<i64, [f64; 5]> = BTreeMap::new();
    for o in obs.iter().filter(|o| o.used) {
        let Some((r, _)) = reference.get(&o.t) else {
            continue;
        };
        let delta = yaw.get(&o.t).copied().unwrap_or(0.0);
        let d = rotate(offset[o.k], delta);
        let across = o.p[1] - r[1] - d[1];
        let w = 1.0 / (o.var[1] + scatter[o.k][1]);
        let x = d[0];
        let e = sums.entry(o.t).or_insert([0.0; 5]);
        e[0] += w;
        e[1] += w * x;
        e[2] += w * x * x;
        e[3] += w * across;
        e[4] += w * x * across;
    }
    // The slope at each time, and its weight (Σw (x - x̄)²).
    let slopes: Vec<(i64, f64, f64)> = sums
        .iter()
        .filter_map(|(&t, e)| {
            let xm = e[1] / e[0];
            let sxx = e[2] - e[0] * xm * xm;
            let sxr = e[4] - xm * e[3];
            let spread = (sxx / e[0]).max(0.0).sqrt();
            (spread >= YAW_MIN_SPREAD_M / 2.0 && sxx > 0.0).then(|| (t, sxr / sxx, sxx))
        })
        .collect();
    for (&t, delta) in yaw.iter_mut() {
        let lo = slopes.partition_point(|s| s.0 < t - YAW_WINDOW_NS);
        let hi = slopes.partition_point(|s| s.0 <= t + YAW_WINDOW_NS);
        let w: f64 = slopes[lo..hi].iter().map(|s| s.2).sum();
        if w > 0.0 {
            let slope = slopes[lo..hi].iter().map(|s| s.1 * s.2).sum::<f64>() / w;
            *delta += slope.atan();
        }
    }
}
