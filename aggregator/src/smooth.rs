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

use std::collections::BTreeMap;

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::Side;

/// Settings of the smoother.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothParams {
    /// Spectral density of the white acceleration (m²/s³): how fast a
    /// vehicle may change speed or heading. 0.5 follows braking at 2 m/s²
    /// and a lane change at 80 km/h within a few centimetres.
    pub accel_psd: f64,
    /// Gaps (without points) up to this long are filled; a longer gap
    /// splits the series (GPS ns).
    pub max_gap_ns: i64,
    /// Innovations beyond this squared Mahalanobis distance are outliers
    /// (13.8: χ²(2) 99.9 %).
    pub gate_chi2: f64,
    /// So many outliers in a row restart the filter at the next point.
    pub reset_after: usize,
    /// 1σ of the initial velocity about the vehicle's mean velocity (m/s).
    pub velocity_sigma: f64,
    /// Smooth the vehicle as one rigid body ([`smooth_rigid`]) rather
    /// than each tire on its own.
    pub rigid: bool,
}

impl Default for SmoothParams {
    fn default() -> Self {
        Self {
            accel_psd: 0.5,
            max_gap_ns: 500_000_000,
            gate_chi2: 13.8,
            reset_after: 5,
            velocity_sigma: 2.0,
            rigid: true,
        }
    }
}

/// One observation of a tire on the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub t: i64,
    pub x: f64,
    pub y: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
}

/// One smoothed grid time of a tire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothed {
    pub t: i64,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub sigma_x: f64,
    pub sigma_y: f64,
    /// Whether a point was used at this time (false: filled or outlier).
    pub observed: bool,
}

/// Position and velocity along one axis with their covariance.
#[derive(Debug, Clone, Copy)]
struct Axis {
    s: [f64; 2],
    c: [[f64; 2]; 2],
}

impl Axis {
    fn predict(&self, dt: f64, q: f64) -> Self {
        let [p, v] = self.s;
        let c = self.c;
        // F C Fᵀ + Q with F = [[1, dt], [0, 1]].
        let c00 = c[0][0] + dt * (c[0][1] + c[1][0]) + dt * dt * c[1][1] + q * dt.powi(3) / 3.0;
        let c01 = c[0][1] + dt * c[1][1] + q * dt * dt / 2.0;
        let c11 = c[1][1] + q * dt;
        Self {
            s: [p + v * dt, v],
            c: [[c00, c01], [c01, c11]],
        }
    }

    /// Innovation and its variance for a position measurement.
    fn innovation(&self, z: f64, r: f64) -> (f64, f64) {
        (z - self.s[0], self.c[0][0] + r)
    }

    fn update(&self, z: f64, r: f64) -> Self {
        let (nu, s) = self.innovation(z, r);
        let k = [self.c[0][0] / s, self.c[1][0] / s];
        let c = self.c;
        Self {
            s: [self.s[0] + k[0] * nu, self.s[1] + k[1] * nu],
            c: [
                [c[0][0] - k[0] * c[0][0], c[0][1] - k[0] * c[0][1]],
                [c[1][0] - k[1] * c[0][0], c[1][1] - k[1] * c[0][1]],
            ],
        }
    }

    /// The RTS step: this filtered state, the prediction from it to the
    /// next time and the next time's smoothed state.
    fn smooth(&self, pred: &Self, next: &Self, dt: f64) -> Self {
        // G = C Fᵀ P⁻¹ (P: the predicted covariance).
        let c = self.c;
        let cf = [
            [c[0][0] + dt * c[0][1], c[0][1]],
            [c[1][0] + dt * c[1][1], c[1][1]],
        ];
        let p = pred.c;
        let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
        if !(det.is_finite() && det > 0.0) {
            return *self;
        }
        let pi = [
            [p[1][1] / det, -p[0][1] / det],
            [-p[1][0] / det, p[0][0] / det],
        ];
        let g = mul(&cf, &pi);
        let ds = [next.s[0] - pred.s[0], next.s[1] - pred.s[1]];
        let dc = [
            [next.c[0][0] - p[0][0], next.c[0][1] - p[0][1]],
            [next.c[1][0] - p[1][0], next.c[1][1] - p[1][1]],
        ];
        let gdc = mul(&mul(&g, &dc), &transpose(&g));
        Self {
            s: [
                self.s[0] + g[0][0] * ds[0] + g[0][1] * ds[1],
                self.s[1] + g[1][0] * ds[0] + g[1][1] * ds[1],
            ],
            c: [
                [c[0][0] + gdc[0][0], c[0][1] + gdc[0][1]],
                [c[1][0] + gdc[1][0], c[1][1] + gdc[1][1]],
            ],
        }
    }
}

/// The X and Y axes of one tire.
type State = (Axis, Axis);

fn mul(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j]))
}

fn transpose(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

/// Smooths one tire's series (`points` in time order, on a grid of
/// `period_ns`), starting from velocity `v0` (the vehicle's mean).
pub fn smooth_series(
    points: &[Point],
    v0: [f64; 2],
    period_ns: i64,
    params: &SmoothParams,
) -> Vec<Smoothed> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=points.len() {
        let split = i == points.len() || points[i].t - points[i - 1].t > params.max_gap_ns;
        if split {
            out.extend(smooth_segment(&points[start..i], v0, period_ns, params));
            start = i;
        }
    }
    out
}

fn smooth_segment(
    points: &[Point],
    v0: [f64; 2],
    period_ns: i64,
    params: &SmoothParams,
) -> Vec<Smoothed> {
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return Vec::new();
    };
    let q = params.accel_psd;
    let vv = params.velocity_sigma * params.velocity_sigma;
    let init = |p: &Point| {
        (
            Axis {
                s: [p.x, v0[0]],
                c: [[p.sigma_x * p.sigma_x, 0.0], [0.0, vv]],
            },
            Axis {
                s: [p.y, v0[1]],
                c: [[p.sigma_y * p.sigma_y, 0.0], [0.0, vv]],
            },
        )
    };
    let period = period_ns.max(1);
    let steps = ((last.t - first.t) / period) as usize + 1;
    let dt = period as f64 * 1e-9;
    // Forward: (predicted, filtered, observed) per grid time.
    let mut fwd: Vec<(State, State, bool)> = Vec::with_capacity(steps);
    let mut next = 0;
    let mut rejected = 0usize;
    let mut state = init(first);
    for k in 0..steps {
        let t = first.t + k as i64 * period;
        let pred = if k == 0 {
            state
        } else {
            (state.0.predict(dt, q), state.1.predict(dt, q))
        };
        let mut filt = pred;
        let mut observed = false;
        while next < points.len() && points[next].t <= t {
            let p = &points[next];
            next += 1;
            if p.t != t || !(p.sigma_x > 0.0 && p.sigma_y > 0.0) {
                continue;
            }
            if k == 0 {
                observed = true;
                continue;
            }
            let (rx, ry) = (p.sigma_x * p.sigma_x, p.sigma_y * p.sigma_y);
            let (nx, sx) = filt.0.innovation(p.x, rx);
            let (ny, sy) = filt.1.innovation(p.y, ry);
            let d2 = nx * nx / sx + ny * ny / sy;
            if d2 > params.gate_chi2 {
                rejected += 1;
                if rejected >= params.reset_after {
                    // The model lost the tire: start again from here.
                    let (ax, ay) = init(p);
                    let v = [filt.0.s[1], filt.1.s[1]];
                    filt = (
                        Axis {
                            s: [ax.s[0], v[0]],
                            ..ax
                        },
                        Axis {
                            s: [ay.s[0], v[1]],
                            ..ay
                        },
                    );
                    rejected = 0;
                    observed = true;
                }
                continue;
            }
            rejected = 0;
            filt = (filt.0.update(p.x, rx), filt.1.update(p.y, ry));
            observed = true;
        }
        fwd.push((pred, filt, observed));
        state = filt;
    }
    // Backward (RTS).
    let mut out = vec![
        Smoothed {
            t: 0,
            x: 0.0,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
            sigma_x: 0.0,
            sigma_y: 0.0,
            observed: false,
        };
        steps
    ];
    let mut s = fwd[steps - 1].1;
    for k in (0..steps).rev() {
        if k + 1 < steps {
            let (f, pn) = (fwd[k].1, fwd[k + 1].0);
            s = (f.0.smooth(&pn.0, &s.0, dt), f.1.smooth(&pn.1, &s.1, dt));
        }
        out[k] = Smoothed {
            t: first.t + k as i64 * period,
            x: s.0.s[0],
            y: s.1.s[0],
            vx: s.0.s[1],
            vy: s.1.s[1],
            sigma_x: s.0.c[0][0].max(0.0).sqrt(),
            sigma_y: s.1.c[0][0].max(0.0).sqrt(),
            observed: fwd[k].2,
        };
    }
    out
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

/// A tire with fewer points than this is not placed on the rigid vehicle.
const RIGID_MIN_POINTS: usize = 5;

/// Alternations of the rigid fit (reference, then offsets).
const RIGID_ITERATIONS: usize = 60;

/// A point whose residual from the rigid fit exceeds this many of its
/// tire's robust residual σ is left out.
const RIGID_OUTLIER_SIGMAS: f64 = 4.0;

/// Half-width of the window (ns) over which the body's yaw is averaged
/// ([`smooth_rigid`]): a lane change takes some seconds, the velocity's
/// direction is noisy from frame to frame.
const YAW_WINDOW_NS: i64 = 500_000_000;

/// The tires seen at one time fix the body's yaw only when they are this
/// far apart along it (m): the axles of a truck, not the two tires of one.
const YAW_MIN_SPREAD_M: f64 = 1.0;

/// An axle's N and S tires are written at one place along the body when
/// their own fits are within this of each other (m); farther apart, they
/// are taken for different things and kept apart.
const AXLE_SHARE_TOLERANCE_M: f64 = 0.3;

/// An axle's N and S tires lie on one line across the body (the axle), so
/// they share their offset along it: the weighted mean of both sides'
/// points. Each side is seen by its own shoulder's cameras, whose contact
/// points are off along the deck in different ways (`node/README.md`), so
/// the shared offset also cancels much of what the two sides' fits each
/// keep.
/// `sum` and `weight` are the offset fit's weighted sums per tire and
/// axis; `offset` has each tire's own fit and gets the shared ones.
fn share_axles(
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
fn square_body(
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
fn rotate(v: [f64; 2], angle: f64) -> [f64; 2] {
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
fn update_yaw(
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
    let across = [-u[1], u[0]];
    let to_body = |x: f64, y: f64| [x * u[0] + y * u[1], x * across[0] + y * across[1]];
    // Variances between the axes (correlations left out): the squared
    // direction cosines weigh them.
    let var_body = |sx: f64, sy: f64| {
        let (vx, vy) = (sx * sx, sy * sy);
        [
            u[0] * u[0] * vx + u[1] * u[1] * vy,
            across[0] * across[0] * vx + across[1] * across[1] * vy,
        ]
    };
    let var_world = |v: [f64; 2]| {
        [
            u[0] * u[0] * v[0] + across[0] * across[0] * v[1],
            u[1] * u[1] * v[0] + across[1] * across[1] * v[1],
        ]
    };
    // Tires with enough points, and their points in the body's axes.
    let mut count: BTreeMap<(u32, Side), usize> = BTreeMap::new();
    for r in records {
        *count.entry((r.axle, r.side)).or_default() += 1;
    }
    let keys: Vec<(u32, Side)> = count
        .iter()
        .filter(|(_, n)| **n >= RIGID_MIN_POINTS)
        .map(|(k, _)| *k)
        .collect();
    if keys.is_empty() {
        return None;
    }
    let mut obs: Vec<RigidPoint> = records
        .iter()
        .filter_map(|r| {
            let k = keys.iter().position(|k| *k == (r.axle, r.side))?;
            let var = var_body(r.sigma_x, r.sigma_y);
            (var[0] > 0.0 && var[1] > 0.0 && var.iter().all(|v| v.is_finite())).then(|| {
                RigidPoint {
                    t: r.time_ns,
                    k,
                    p: to_body(r.x, r.y),
                    var,
                    used: true,
                }
            })
        })
        .collect();
    obs.sort_by_key(|o| o.t);
    let n = keys.len();
    // The reference tire (the most seen) fixes the offsets' gauge.
    let gauge = (0..n).max_by_key(|&k| count[&keys[k]]).unwrap_or(0);
    let mut offset = vec![[0.0f64; 2]; n];
    let mut scatter = vec![[0.0f64; 2]; n];
    let mut reference: BTreeMap<i64, ([f64; 2], [f64; 2])> = BTreeMap::new();
    let mut yaw: BTreeMap<i64, f64> = obs.iter().map(|o| (o.t, 0.0)).collect();
    let yaw_at = |yaw: &BTreeMap<i64, f64>, t: i64| yaw.get(&t).copied().unwrap_or(0.0);
    for round in 0..3 {
        for _ in 0..RIGID_ITERATIONS {
            reference = fit_reference(&obs, &offset, &scatter, &yaw);
            let mut sum = vec![[0.0f64; 2]; n];
            let mut weight = vec![[0.0f64; 2]; n];
            for o in obs.iter().filter(|o| o.used) {
                let Some((r, _)) = reference.get(&o.t) else {
                    continue;
                };
                // The point less the reference, in the turned body's axes.
                let d = rotate([o.p[0] - r[0], o.p[1] - r[1]], -yaw_at(&yaw, o.t));
                for a in 0..2 {
                    let w = 1.0 / (o.var[a] + scatter[o.k][a]);
                    sum[o.k][a] += w * d[a];
                    weight[o.k][a] += w;
                }
            }
            for k in 0..n {
                for a in 0..2 {
                    if weight[k][a] > 0.0 {
                        offset[k][a] = sum[k][a] / weight[k][a];
                    }
                }
            }
            share_axles(&keys, &sum, &weight, &mut offset);
            let g = offset[gauge];
            for o in &mut offset {
                o[0] -= g[0];
                o[1] -= g[1];
            }
            square_body(&keys, &weight, &mut offset, &mut yaw);
        }
        // Each tire's robust residual scatter (1.4826 MAD), then outliers.
        let residual = |o: &RigidPoint, reference: &BTreeMap<i64, ([f64; 2], [f64; 2])>| {
            reference.get(&o.t).map(|(r, _)| {
                let d = rotate(offset[o.k], yaw_at(&yaw, o.t));
                [o.p[0] - r[0] - d[0], o.p[1] - r[1] - d[1]]
            })
        };
        for (k, sc) in scatter.iter_mut().enumerate() {
            for a in 0..2 {
                let mut res: Vec<f64> = obs
                    .iter()
                    .filter(|o| o.k == k && o.used)
                    .filter_map(|o| residual(o, &reference).map(|r| r[a].abs()))
                    .collect();
                res.sort_by(f64::total_cmp);
                let mad = res.get(res.len() / 2).copied().unwrap_or(0.0);
                sc[a] = (1.4826 * mad).powi(2);
            }
        }
        if round == 1 {
            for o in obs.iter_mut() {
                if let Some(r) = residual(o, &reference) {
                    o.used = (0..2).all(|a| {
                        r[a].abs() <= RIGID_OUTLIER_SIGMAS * (o.var[a] + scatter[o.k][a]).sqrt()
                    });
                }
            }
        }
        if round < 2 {
            update_yaw(&obs, &offset, &scatter, &reference, &mut yaw);
        }
    }
    // The reference series in world axes, smoothed.
    let points: Vec<Point> = reference
        .iter()
        .map(|(&t, (r, var))| {
            let v = var_world(*var);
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
    let points: Vec<Point> = points
        .into_iter()
        .zip(consistent)
        .filter_map(|(p, ok)| ok.then_some(p))
        .collect();
    // Each offset's own uncertainty: its tire's scatter over its points.
    let offset_var: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let m = obs.iter().filter(|o| o.k == k && o.used).count().max(1) as f64;
            [scatter[k][0] / m, scatter[k][1] / m]
        })
        .collect();
    let mut out = Vec::new();
    let mut velocity = Vec::new();
    let yaw_series: Vec<(i64, f64)> = yaw.into_iter().collect();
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
            let o = rotate(offset[k], delta);
            let [ovx, ovy] = var_world(offset_var[k]);
            out.push(FusedRecord {
                time_ns: s.t,
                vehicle: proto.vehicle,
                class: proto.class.clone(),
                axle,
                side,
                x: s.x + o[0] * u[0] + o[1] * across[0],
                y: s.y + o[0] * u[1] + o[1] * across[1],
                sigma_x: (s.sigma_x * s.sigma_x + ovx).sqrt(),
                sigma_y: (s.sigma_y * s.sigma_y + ovy).sqrt(),
            });
        }
    }
    out.sort_by_key(|r| (r.time_ns, r.axle, r.side));
    Some(SmoothedPassage {
        records: out,
        velocity,
    })
}

/// Half-width of the window of [`consistent_with_motion`] (ns).
const MOTION_WINDOW_NS: i64 = 1_500_000_000;

/// [`consistent_with_motion`] keeps a point within this of its window's
/// median (m), or within 4 of its σ.
const MOTION_TOLERANCE_M: f64 = 1.0;

/// Which points of a series agree with their neighbours in time: each
/// point of the window of ±[`MOTION_WINDOW_NS`] predicts, along velocity
/// `v`, where the series is at the point's time; the point is kept within
/// [`MOTION_TOLERANCE_M`] or 4σ (per axis) of the predictions' median.
/// A filter run forward takes a run of wrong points at a series' start for
/// its initial state (at 40 m, a node's tire id passing from one axle to
/// the next put the reference of `t09`'s westbound truck 3.8 m off for
/// 0.6 s); the median of the window, most of it right, does not. Braking
/// at 2 m/s² moves the median about 0.6 m.
fn consistent_with_motion(points: &[Point], v: [f64; 2]) -> Vec<bool> {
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
struct RigidPoint {
    t: i64,
    /// Index of its tire.
    k: usize,
    p: [f64; 2],
    var: [f64; 2],
    /// Not an outlier.
    used: bool,
}

/// The rigid fit's reference point per time: the weighted mean of the
/// used points there less their tires' offsets (turned by the body's yaw
/// then), with its variance (body axes).
fn fit_reference(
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
            out.push(FusedRecord {
                time_ns: s.t,
                vehicle: proto.vehicle,
                class: proto.class.clone(),
                axle,
                side,
                x: s.x,
                y: s.y,
                sigma_x: s.sigma_x,
                sigma_y: s.sigma_y,
            });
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

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME: i64 = 33_333_333;

    /// A deterministic pseudo-random normal sequence (Box–Muller on an LCG).
    fn normals(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        let mut u = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos())
            .collect()
    }

    fn truth(t: i64) -> (f64, f64) {
        let s = t as f64 * 1e-9;
        (5.0 + 22.0 * s, -1.2 + 0.3 * (0.8 * s).sin())
    }

    #[test]
    fn smoothing_reduces_noise_fills_gaps_and_stays_honest() {
        let sigma = 0.05;
        let e = normals(7, 400);
        let mut pts = Vec::new();
        for k in 0..150i64 {
            // A gap of 10 frames in the middle.
            if (70..80).contains(&k) {
                continue;
            }
            let t = k * FRAME;
            let (x, y) = truth(t);
            pts.push(Point {
                t,
                x: x + sigma * e[2 * k as usize],
                y: y + sigma * e[2 * k as usize + 1],
                sigma_x: sigma,
                sigma_y: sigma,
            });
        }
        let out = smooth_series(&pts, [20.0, 0.0], FRAME, &SmoothParams::default());
        assert_eq!(out.len(), 150, "every grid time, the gap filled");
        let mut raw2 = 0.0;
        for p in &pts {
            let (x, y) = truth(p.t);
            raw2 += (p.x - x).powi(2) + (p.y - y).powi(2);
        }
        let mut sm2 = 0.0;
        let mut inside = 0;
        for s in &out {
            let (x, y) = truth(s.t);
            sm2 += (s.x - x).powi(2) + (s.y - y).powi(2);
            let d2 = ((s.x - x) / s.sigma_x).powi(2) + ((s.y - y) / s.sigma_y).powi(2);
            inside += usize::from(d2 < 4.61);
        }
        let raw = (raw2 / pts.len() as f64).sqrt();
        let sm = (sm2 / out.len() as f64).sqrt();
        assert!(sm < raw / 2.0, "smoothed RMS {sm} against raw {raw}");
        assert!(
            inside as f64 >= 0.8 * out.len() as f64,
            "σ honest: {inside}/{}",
            out.len()
        );
        let gap = &out[75];
        assert!(!gap.observed);
        assert!(gap.sigma_x > out[20].sigma_x, "the gap is less certain");
        assert!((gap.vx - 22.0).abs() < 0.5, "velocity {}", gap.vx);
    }

    #[test]
    fn outliers_are_left_out_and_long_gaps_split() {
        let mut pts = Vec::new();
        for k in 0..60i64 {
            let t = k * FRAME;
            let (mut x, y) = truth(t);
            if k % 15 == 7 {
                x += 0.6; // a misplaced contact point, claiming 2 cm
            }
            pts.push(Point {
                t,
                x,
                y,
                sigma_x: 0.02,
                sigma_y: 0.02,
            });
        }
        // A second piece after a 2 s gap.
        for k in 120..140i64 {
            let t = k * FRAME;
            let (x, y) = truth(t);
            pts.push(Point {
                t,
                x,
                y,
                sigma_x: 0.02,
                sigma_y: 0.02,
            });
        }
        let out = smooth_series(&pts, [22.0, 0.0], FRAME, &SmoothParams::default());
        assert_eq!(out.len(), 80, "the long gap is not filled");
        for s in &out {
            let (x, y) = truth(s.t);
            assert!(
                (s.x - x).hypot(s.y - y) < 0.05,
                "t {} off by {}",
                s.t,
                (s.x - x).hypot(s.y - y)
            );
        }
        assert_eq!(out.iter().filter(|s| !s.observed).count(), 4);
    }

    #[test]
    fn a_passage_keeps_its_tires_apart_and_gives_the_velocity() {
        let mut recs = Vec::new();
        for k in 0..30i64 {
            let t = k * FRAME;
            for (axle, off) in [(0u32, 0.0), (1, 3.6)] {
                for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
                    recs.push(FusedRecord {
                        time_ns: t,
                        vehicle: 4,
                        class: "dump_truck".into(),
                        axle,
                        side,
                        x: 10.0 + 22.0 * t as f64 * 1e-9 - off,
                        y: dy,
                        sigma_x: 0.03,
                        sigma_y: 0.03,
                    });
                }
            }
        }
        let s = smooth_passage(&recs, [21.0, 0.0], FRAME, &SmoothParams::default());
        assert_eq!(s.records.len(), recs.len());
        for (a, b) in s.records.iter().zip(&recs) {
            assert_eq!((a.time_ns, a.axle, a.side), (b.time_ns, b.axle, b.side));
            assert!((a.x - b.x).abs() < 0.02 && (a.y - b.y).abs() < 0.02);
        }
        assert_eq!(s.velocity.len(), 30);
        assert!(s.velocity.iter().all(|(_, v)| (v[0] - 22.0).abs() < 0.5));
    }

    /// A truck tire's record at `p`, off by σ times the next two normals.
    fn noisy(
        t: i64,
        axle: usize,
        side: Side,
        p: (f64, f64),
        sigma: f64,
        normals: &mut impl Iterator<Item = f64>,
    ) -> FusedRecord {
        FusedRecord {
            time_ns: t,
            vehicle: 1,
            class: "dump_truck".into(),
            axle: axle as u32,
            side,
            x: p.0 + sigma * normals.next().unwrap_or(0.0),
            y: p.1 + sigma * normals.next().unwrap_or(0.0),
            sigma_x: sigma,
            sigma_y: sigma,
        }
    }

    #[test]
    fn a_rigid_vehicle_is_smoothed_as_one_and_keeps_every_tire() {
        // Three axles (0, 3.6, 4.9 m behind the front) on each side, 22 m/s
        // east, 5 cm noise; the rear S tire unseen for frames 40–79 (longer
        // than max_gap); the front N tire's first 12 frames 3.8 m ahead of
        // where it is (a node's tire id passing between axles).
        let sigma = 0.05;
        let e = normals(11, 4000);
        let mut next = e.iter().copied();
        let axles = [0.0, 3.6, 4.9];
        let place = |k: i64, axle: usize, side: Side| {
            let t = k * FRAME;
            let (x, y) = truth(t);
            let dy = if side == Side::N { 1.1 } else { -1.1 };
            (t, x - axles[axle], y + dy)
        };
        let mut records = Vec::new();
        for k in 0..120i64 {
            for (axle, _) in axles.iter().enumerate() {
                for side in [Side::N, Side::S] {
                    if axle == 2 && side == Side::S && (40..80).contains(&k) {
                        continue;
                    }
                    let (t, mut x, y) = place(k, axle, side);
                    if axle == 0 && side == Side::N && k < 12 {
                        x += 3.8;
                    }
                    records.push(noisy(t, axle, side, (x, y), sigma, &mut next));
                }
            }
        }
        let params = SmoothParams::default();
        let rigid = smooth_passage(&records, [22.0, 0.0], FRAME, &params);
        let alone = smooth_passage(
            &records,
            [22.0, 0.0],
            FRAME,
            &SmoothParams {
                rigid: false,
                ..params
            },
        );
        let errors = |s: &SmoothedPassage| -> Vec<f64> {
            s.records
                .iter()
                .map(|r| {
                    let k = r.time_ns / FRAME;
                    let (_, x, y) = place(k, r.axle as usize, r.side);
                    (r.x - x).hypot(r.y - y)
                })
                .collect()
        };
        let rms = |e: &[f64]| (e.iter().map(|e| e * e).sum::<f64>() / e.len() as f64).sqrt();
        let (er, ea) = (errors(&rigid), errors(&alone));
        // Every tire at every frame, the gap filled.
        assert_eq!(rigid.records.len(), 120 * 6);
        let worst = er.iter().copied().fold(0.0, f64::max);
        assert!(worst < 0.1, "rigid worst {worst}");
        assert!(
            rms(&er) < 0.6 * rms(&ea),
            "rigid {} alone {}",
            rms(&er),
            rms(&ea)
        );
        assert!(rms(&er) < 0.03, "rigid {}", rms(&er));
    }

    /// Where the test truck's tire (`axle`, at `along[axle]` m from the
    /// reference, `side` ±1.2 m across) is at grid time `k`.
    fn place(along: &[f64], k: i64, axle: usize, side: Side) -> (f64, f64) {
        let (x, y) = truth(k * FRAME);
        let dy = if side == Side::N { 1.2 } else { -1.2 };
        (x + along[axle], y + dy)
    }

    /// The mean error along X of the written points of one tire of the
    /// test truck.
    fn mean_x_error(records: &[FusedRecord], along: &[f64], axle: usize, side: Side) -> f64 {
        let ex: Vec<f64> = records
            .iter()
            .filter(|r| r.axle as usize == axle && r.side == side)
            .map(|r| r.x - place(along, r.time_ns / FRAME, axle, side).0)
            .collect();
        ex.iter().sum::<f64>() / ex.len().max(1) as f64
    }

    /// 120 frames of every tire of the test truck, each `bias(axle, side)`
    /// off along X, with 2 cm noise (seed `seed`).
    fn truck_records(
        along: &[f64],
        seed: u64,
        bias: impl Fn(usize, Side) -> f64,
    ) -> Vec<FusedRecord> {
        let e = normals(seed, 4000);
        let mut next = e.iter().copied();
        let mut records = Vec::new();
        for k in 0..120i64 {
            for axle in 0..along.len() {
                for side in [Side::N, Side::S] {
                    let (x, y) = place(along, k, axle, side);
                    let p = (x + bias(axle, side), y);
                    records.push(noisy(k * FRAME, axle, side, p, 0.02, &mut next));
                }
            }
        }
        records
    }

    #[test]
    fn a_mean_velocity_off_the_trucks_heading_leaves_its_axles_square() {
        // The truck runs straight along X, but the passage's mean velocity
        // (which sets the body's axes) points 3° off it, as after a lane
        // change elsewhere. Each side's tires still lie on a line along the
        // truck; the body turned to that line keeps each axle's two tires
        // at one X (unturned, their shared place along the tilted axes puts
        // N 6 cm behind and S 6 cm ahead).
        let along = [0.0, -3.6, -4.9];
        let records = truck_records(&along, 23, |_, _| 0.0);
        let tilt = 3f64.to_radians().tan();
        let s = smooth_passage(
            &records,
            [22.0, 22.0 * tilt],
            FRAME,
            &SmoothParams::default(),
        );
        for axle in 0..3 {
            let mean = |side: Side| mean_x_error(&s.records, &along, axle, side);
            let (n, s) = (mean(Side::N), mean(Side::S));
            assert!(
                (n - s).abs() < 0.02,
                "axle {axle}: mean X error N {n:.3}, S {s:.3} m"
            );
        }
    }

    #[test]
    fn an_axles_two_tires_share_their_place_along_the_truck() {
        // Each shoulder's cameras place their side's tires 6 cm off along
        // the deck, N ahead and S behind; the axle's two tires on one line
        // across the truck cancel that. A third "axle" whose N and S slots
        // are 1 m apart along (not one axle) keeps them apart.
        let along = [0.0, -3.6, -4.9, -8.0];
        let bias = |axle: usize, side: Side| match (axle, side) {
            (3, Side::N) => 1.0,
            (_, Side::N) => 0.06,
            _ => -0.06,
        };
        let records = truck_records(&along, 17, bias);
        let s = smooth_passage(&records, [22.0, 0.0], FRAME, &SmoothParams::default());
        assert_eq!(s.records.len(), 120 * 8);
        for axle in 0..4 {
            for side in [Side::N, Side::S] {
                let mean = mean_x_error(&s.records, &along, axle, side);
                // The gauge tire's bias moves every tire alike: compare
                // with what the fit kept for the N and S tires apart.
                let want = if axle == 3 { bias(axle, side) } else { 0.0 };
                assert!(
                    (mean - want).abs() < 0.02,
                    "axle {axle} {side:?}: mean along error {mean:.3} m, want {want}"
                );
            }
        }
    }

    #[test]
    fn a_truck_changing_lanes_keeps_its_tires_on_their_paths() {
        // A truck at 9 m/s east moves 3.5 m across over 3 s (a cosine lane
        // change): its body yaws by up to 0.2 rad, so its rear axles, 3.8
        // and 5.15 m behind the front, sit up to a metre across from where
        // a body that does not turn would put them. Each tire at the front
        // axle's path point a body length back in time would be the
        // bicycle model; here the body simply points along its centre's
        // velocity, which the fit must follow.
        let sigma = 0.05;
        let e = normals(5, 6000);
        let mut next = e.iter().copied();
        let along = [0.0, -3.8, -5.15];
        let centre = |t: f64| {
            let x = 9.0 * t;
            let y = if t < 2.0 {
                0.0
            } else if t < 5.0 {
                -1.75 * (1.0 - (std::f64::consts::PI * (t - 2.0) / 3.0).cos())
            } else {
                -3.5
            };
            (x, y)
        };
        let yaw = |t: f64| {
            let (a, b) = (centre(t - 0.01), centre(t + 0.01));
            (b.1 - a.1).atan2(b.0 - a.0)
        };
        let place = |k: i64, axle: usize, side: Side| {
            let t = k as f64 * FRAME as f64 * 1e-9;
            let (x, y) = centre(t);
            let o = [
                along[axle] + 2.5,
                if side == Side::N { 1.38 } else { -1.38 },
            ];
            let d = rotate(o, yaw(t));
            (x + d[0], y + d[1])
        };
        let mut records = Vec::new();
        for k in 0..210i64 {
            for axle in 0..3 {
                for side in [Side::N, Side::S] {
                    let (x, y) = place(k, axle, side);
                    records.push(noisy(k * FRAME, axle, side, (x, y), sigma, &mut next));
                }
            }
        }
        let s = smooth_passage(&records, [9.0, -0.5], FRAME, &SmoothParams::default());
        assert_eq!(s.records.len(), 210 * 6);
        let worst = s
            .records
            .iter()
            .map(|r| {
                let (x, y) = place(r.time_ns / FRAME, r.axle as usize, r.side);
                (r.x - x).hypot(r.y - y)
            })
            .fold(0.0, f64::max);
        assert!(worst < 0.15, "worst {worst} m");
    }
}
