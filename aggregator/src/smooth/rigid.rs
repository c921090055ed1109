//! The vehicle smoothed as one rigid body ([`smooth_rigid`]).

use std::collections::BTreeMap;

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::Side;

use super::body::{rotate, share_axles, square_body, update_yaw};
use super::rts::{smooth_series, Point};
use super::{record, SmoothParams, SmoothedPassage};

/// A tire with fewer points than this is not placed on the rigid vehicle.
pub(super) const RIGID_MIN_POINTS: usize = 5;

/// Alternations of the rigid fit (reference, then offsets).
pub(super) const RIGID_ITERATIONS: usize = 60;

/// A point whose residual from the rigid fit exceeds this many of its
/// tire's robust residual σ is left out.
pub(super) const RIGID_OUTLIER_SIGMAS: f64 = 4.0;

/// Smooths a vehicle as one rigid body. Its tires keep their places on the
/// vehicle: each tire `k` is a fixed offset `o_k` (along the direction of
/// travel `u`, from the mean velocity `v0`, and across it) from one
/// reference point `R(t)`. The offsets and the reference are the weighted
/// least-squares fit of all points (alternating: `R(t)` from the points at
/// `t` less their offsets, then each offset from its tire's points less
/// `R`), points farther than [`RIGID_OUTLIER_SIGMAS`] robust σ from the fit
/// left out, and each point weighted by its σ widened by its tire's
/// residual scatter (the points' own σ leaves out errors that persist
/// from frame to frame, as a mask's). The reference series, one point per
/// grid time from every tire seen then, is smoothed by [`smooth_series`];
/// every placed tire is written at every smoothed time, its σ the
/// reference's and its offset's in quadrature. So every tire has a point
/// while any tire of the vehicle is seen, and each point is estimated from
/// all of them: 6 tires seen at once weigh like 6 frames. An axle's N and S
/// tires share their offset along the body ([`share_axles`]), in body
/// axes turned square to each side's line of tires ([`square_body`]).
///
/// The body turns: after a first fit without turning, its yaw `δ(t)` from
/// `u` is fitted to the residuals ([`update_yaw`], twice) and the offsets
/// are rotated by it: `p = R(t) + rot(δ(t)) o_k`. A lane change yaws a truck by up to about
/// 10°, which, not modelled, moves its rear tires 5 m behind the front
/// ones by up to 0.9 m across. `None` when the vehicle does not move or
/// has no tire with [`RIGID_MIN_POINTS`].
pub fn smooth_rigid(
    records: &[FusedRecord],
    v0: [f64; 2],
    period_ns: i64,
    params: &SmoothParams,
) -> Option<SmoothedPassage> {
    let speed = v0[0].hypot(v0[1]);
    if !(speed.is_finite() && speed > 0.5) {
        return None;
    }
    let proto = records.first()?;
    let u = [v0[0] / speed, v0[1] / speed];
    let axes = Axes {
        u,
        across: [-u[1], u[0]],
    };
    let (keys, count) = placed_tires(records)?;
    let mut obs = body_points(records, &keys, &axes);
    // The reference tire (the most seen) fixes the offsets' gauge.
    let gauge = (0..keys.len())
        .max_by_key(|&k| count[&keys[k]])
        .unwrap_or(0);
    let fit = fit_body(&mut obs, &keys, gauge);
    let points = reference_series(&fit.reference, &axes, v0);
    // Each offset's own uncertainty: its tire's scatter over its points.
    let offset_var: Vec<[f64; 2]> = (0..keys.len())
        .map(|k| {
            let m = obs.iter().filter(|o| o.k == k && o.used).count().max(1) as f64;
            [fit.scatter[k][0] / m, fit.scatter[k][1] / m]
        })
        .collect();
    let (u, across) = (axes.u, axes.across);
    let mut out = Vec::new();
    let mut velocity = Vec::new();
    let yaw_series: Vec<(i64, f64)> = fit.yaw.into_iter().collect();
    for s in smooth_series(&points, v0, period_ns, params) {
        velocity.push((s.t, [s.vx, s.vy]));
        // The yaw of the nearest reference time.
        let i = yaw_series.partition_point(|y| y.0 < s.t);
        let near = [i.checked_sub(1), (i < yaw_series.len()).then_some(i)]
            .into_iter()
            .flatten()
            .min_by_key(|&j| (yaw_series[j].0 - s.t).abs());
        let delta = near.map_or(0.0, |j| yaw_series[j].1);
        for (k, &(axle, side)) in keys.iter().enumerate() {
            let o = rotate(fit.offset[k], delta);
            let [ovx, ovy] = axes.var_world(offset_var[k]);
            out.push(record(
                proto,
                s.t,
                (axle, side),
                [
                    s.x + o[0] * u[0] + o[1] * across[0],
                    s.y + o[0] * u[1] + o[1] * across[1],
                ],
                [
                    (s.sigma_x * s.sigma_x + ovx).sqrt(),
                    (s.sigma_y * s.sigma_y + ovy).sqrt(),
                ],
            ));
        }
    }
    out.sort_by_key(|r| (r.time_ns, r.axle, r.side));
    Some(SmoothedPassage {
        records: out,
        velocity,
    })
}

/// The body's axes in the deck's: `u` along the direction of travel,
/// `across` to its left.
struct Axes {
    u: [f64; 2],
    across: [f64; 2],
}

impl Axes {
    /// The deck point (`x`, `y`) in body axes (along, across).
    fn to_body(&self, x: f64, y: f64) -> [f64; 2] {
        let (u, across) = (self.u, self.across);
        [x * u[0] + y * u[1], x * across[0] + y * across[1]]
    }

    /// The variances (along, across) of a point of σ (`sx`, `sy`) on the
    /// deck: correlations left out, the squared direction cosines weigh
    /// them.
    fn var_body(&self, sx: f64, sy: f64) -> [f64; 2] {
        let (u, across) = (self.u, self.across);
        let (vx, vy) = (sx * sx, sy * sy);
        [
            u[0] * u[0] * vx + u[1] * u[1] * vy,
            across[0] * across[0] * vx + across[1] * across[1] * vy,
        ]
    }

    /// Body-axes variances `v` as the deck's (X, Y).
    fn var_world(&self, v: [f64; 2]) -> [f64; 2] {
        let (u, across) = (self.u, self.across);
        [
            u[0] * u[0] * v[0] + across[0] * across[0] * v[1],
            u[1] * u[1] * v[0] + across[1] * across[1] * v[1],
        ]
    }
}

/// Records per tire (axle, side).
type TireCounts = BTreeMap<(u32, Side), usize>;

/// The tires (axle, side) with at least [`RIGID_MIN_POINTS`] records,
/// and every tire's count; `None` when no tire has enough.
fn placed_tires(records: &[FusedRecord]) -> Option<(Vec<(u32, Side)>, TireCounts)> {
    let mut count = TireCounts::new();
    for r in records {
        *count.entry((r.axle, r.side)).or_default() += 1;
    }
    let keys: Vec<(u32, Side)> = count
        .iter()
        .filter(|(_, n)| **n >= RIGID_MIN_POINTS)
        .map(|(k, _)| *k)
        .collect();
    (!keys.is_empty()).then_some((keys, count))
}

/// The records of the tires `keys` in the body's axes, with a finite
/// positive variance, in time order.
fn body_points(records: &[FusedRecord], keys: &[(u32, Side)], axes: &Axes) -> Vec<RigidPoint> {
    let mut obs: Vec<RigidPoint> = records
        .iter()
        .filter_map(|r| {
            let k = keys.iter().position(|k| *k == (r.axle, r.side))?;
            let var = axes.var_body(r.sigma_x, r.sigma_y);
            (var[0] > 0.0 && var[1] > 0.0 && var.iter().all(|v| v.is_finite())).then(|| {
                RigidPoint {
                    t: r.time_ns,
                    k,
                    p: axes.to_body(r.x, r.y),
                    var,
                    used: true,
                }
            })
        })
        .collect();
    obs.sort_by_key(|o| o.t);
    obs
}

/// The reference point per time: (position, variance), body axes.
type Reference = BTreeMap<i64, ([f64; 2], [f64; 2])>;

/// The rigid fit of a vehicle's points.
struct RigidFit {
    /// Each tire's place on the body (along, across, m).
    offset: Vec<[f64; 2]>,
    /// Each tire's robust residual variance (along, across, m²).
    scatter: Vec<[f64; 2]>,
    reference: Reference,
    /// The body's yaw from `u` per reference time (radians).
    yaw: BTreeMap<i64, f64>,
}

/// The body's yaw at `t` (0 where unknown).
fn yaw_at(yaw: &BTreeMap<i64, f64>, t: i64) -> f64 {
    yaw.get(&t).copied().unwrap_or(0.0)
}

/// The rigid fit of `obs` (tires `keys`, offsets gauged at tire `gauge`):
/// three rounds of [`RIGID_ITERATIONS`] alternations, each followed by
/// the tires' residual scatter; outliers marked in `obs` after the
/// second; the yaw refitted after the first two.
fn fit_body(obs: &mut [RigidPoint], keys: &[(u32, Side)], gauge: usize) -> RigidFit {
    let n = keys.len();
    let mut fit = RigidFit {
        offset: vec![[0.0f64; 2]; n],
        scatter: vec![[0.0f64; 2]; n],
        reference: BTreeMap::new(),
        yaw: obs.iter().map(|o| (o.t, 0.0)).collect(),
    };
    for round in 0..3 {
        for _ in 0..RIGID_ITERATIONS {
            fit_offsets(obs, keys, gauge, &mut fit);
        }
        // Each tire's robust residual scatter (1.4826 MAD), then outliers.
        for k in 0..n {
            for a in 0..2 {
                let mut res: Vec<f64> = obs
                    .iter()
                    .filter(|o| o.k == k && o.used)
                    .filter_map(|o| residual(o, &fit).map(|r| r[a].abs()))
                    .collect();
                res.sort_by(f64::total_cmp);
                let mad = res.get(res.len() / 2).copied().unwrap_or(0.0);
                fit.scatter[k][a] = (1.4826 * mad).powi(2);
            }
        }
        if round == 1 {
            for o in obs.iter_mut() {
                if let Some(r) = residual(o, &fit) {
                    o.used = (0..2).all(|a| {
                        r[a].abs() <= RIGID_OUTLIER_SIGMAS * (o.var[a] + fit.scatter[o.k][a]).sqrt()
                    });
                }
            }
        }
        if round < 2 {
            update_yaw(obs, &fit.offset, &fit.scatter, &fit.reference, &mut fit.yaw);
        }
    }
    fit
}

/// One alternation of the fit: the reference from the offsets, then each
/// tire's offset from its points less the reference (an axle's two tires
/// sharing theirs along, [`share_axles`]), gauged at tire `gauge`, the
/// body squared to the tires' lines ([`square_body`]).
fn fit_offsets(obs: &[RigidPoint], keys: &[(u32, Side)], gauge: usize, fit: &mut RigidFit) {
    let n = keys.len();
    fit.reference = fit_reference(obs, &fit.offset, &fit.scatter, &fit.yaw);
    let mut sum = vec![[0.0f64; 2]; n];
    let mut weight = vec![[0.0f64; 2]; n];
    for o in obs.iter().filter(|o| o.used) {
        let Some((r, _)) = fit.reference.get(&o.t) else {
            continue;
        };
        // The point less the reference, in the turned body's axes.
        let d = rotate([o.p[0] - r[0], o.p[1] - r[1]], -yaw_at(&fit.yaw, o.t));
        for a in 0..2 {
            let w = 1.0 / (o.var[a] + fit.scatter[o.k][a]);
            sum[o.k][a] += w * d[a];
            weight[o.k][a] += w;
        }
    }
    let offset = &mut fit.offset;
    for k in 0..n {
        for a in 0..2 {
            if weight[k][a] > 0.0 {
                offset[k][a] = sum[k][a] / weight[k][a];
            }
        }
    }
    share_axles(keys, &sum, &weight, offset);
    let g = offset[gauge];
    for o in offset.iter_mut() {
        o[0] -= g[0];
        o[1] -= g[1];
    }
    square_body(keys, &weight, offset, &mut fit.yaw);
}

/// Point `o`'s residual from the fit (body axes); `None` without a
/// reference at its time.
fn residual(o: &RigidPoint, fit: &RigidFit) -> Option<[f64; 2]> {
    fit.reference.get(&o.t).map(|(r, _)| {
        let d = rotate(fit.offset[o.k], yaw_at(&fit.yaw, o.t));
        [o.p[0] - r[0] - d[0], o.p[1] - r[1] - d[1]]
    })
}

/// The reference series in deck axes, the points inconsistent with the
/// motion along `v0` left out ([`consistent_with_motion`]).
fn reference_series(reference: &Reference, axes: &Axes, v0: [f64; 2]) -> Vec<Point> {
    let (u, across) = (axes.u, axes.across);
    let points: Vec<Point> = reference
        .iter()
        .map(|(&t, (r, var))| {
            let v = axes.var_world(*var);
            Point {
                t,
                x: r[0] * u[0] + r[1] * across[0],
                y: r[0] * u[1] + r[1] * across[1],
                sigma_x: v[0].sqrt(),
                sigma_y: v[1].sqrt(),
            }
        })
        .collect();
    let consistent = consistent_with_motion(&points, v0);
    points
        .into_iter()
        .zip(consistent)
        .filter_map(|(p, ok)| ok.then_some(p))
        .collect()
}

/// Half-width of the window of [`consistent_with_motion`] (ns).
pub(super) const MOTION_WINDOW_NS: i64 = 1_500_000_000;

/// [`consistent_with_motion`] keeps a point within this of its window's
/// median (m), or within 4 of its σ.
pub(super) const MOTION_TOLERANCE_M: f64 = 1.0;

/// Which points of a series agree with their neighbours in time: each
/// point of the window of ±[`MOTION_WINDOW_NS`] predicts, along velocity
/// `v`, where the series is at the point's time; the point is kept within
/// [`MOTION_TOLERANCE_M`] or 4σ (per axis) of the predictions' median.
/// A filter run forward takes a run of wrong points at a series' start for
/// its initial state; the median of the window, most of it right, does
/// not (`docs/aggregator.md`). Braking at 2 m/s² moves the median about
/// 0.6 m.
pub(super) fn consistent_with_motion(points: &[Point], v: [f64; 2]) -> Vec<bool> {
    points
        .iter()
        .map(|p| {
            let lo = points.partition_point(|q| q.t < p.t - MOTION_WINDOW_NS);
            let hi = points.partition_point(|q| q.t <= p.t + MOTION_WINDOW_NS);
            let window = &points[lo..hi];
            let median = |f: &dyn Fn(&Point) -> f64| {
                let mut xs: Vec<f64> = window.iter().map(f).collect();
                xs.sort_by(f64::total_cmp);
                xs[xs.len() / 2]
            };
            let dt = |q: &Point| (p.t - q.t) as f64 * 1e-9;
            let mx = median(&|q| q.x + v[0] * dt(q));
            let my = median(&|q| q.y + v[1] * dt(q));
            (p.x - mx).abs() <= MOTION_TOLERANCE_M.max(4.0 * p.sigma_x)
                && (p.y - my).abs() <= MOTION_TOLERANCE_M.max(4.0 * p.sigma_y)
        })
        .collect()
}

/// A point of the rigid fit, in the body's axes (along, across).
pub(super) struct RigidPoint {
    pub(super) t: i64,
    /// Index of its tire.
    pub(super) k: usize,
    pub(super) p: [f64; 2],
    pub(super) var: [f64; 2],
    /// Not an outlier.
    pub(super) used: bool,
}

/// The rigid fit's reference point per time: the weighted mean of the
/// used points there less their tires' offsets (turned by the body's yaw
/// then), with its variance (body axes).
pub(super) fn fit_reference(
    obs: &[RigidPoint],
    offset: &[[f64; 2]],
    scatter: &[[f64; 2]],
    yaw: &BTreeMap<i64, f64>,
) -> BTreeMap<i64, ([f64; 2], [f64; 2])> {
    let mut acc: BTreeMap<i64, ([f64; 2], [f64; 2])> = BTreeMap::new();
    for o in obs.iter().filter(|o| o.used) {
        let e = acc.entry(o.t).or_insert(([0.0; 2], [0.0; 2]));
        let d = rotate(offset[o.k], yaw.get(&o.t).copied().unwrap_or(0.0));
        for a in 0..2 {
            let w = 1.0 / (o.var[a] + scatter[o.k][a]);
            e.0[a] += w * (o.p[a] - d[a]);
            e.1[a] += w;
        }
    }
    acc.into_iter()
        .map(|(t, (sum, w))| {
            (
                t,
                ([sum[0] / w[0], sum[1] / w[1]], [1.0 / w[0], 1.0 / w[1]]),
            )
        })
        .collect()
}
