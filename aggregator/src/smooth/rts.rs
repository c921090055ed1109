//! The Rauch–Tung–Striebel smoother of one series: a constant-velocity
//! Kalman filter per axis run forward over the grid, then backward.

use super::SmoothParams;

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
pub(super) struct Axis {
    pub(super) s: [f64; 2],
    pub(super) c: [[f64; 2]; 2],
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
pub(super) type State = (Axis, Axis);

pub(super) fn mul(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j]))
}

pub(super) fn transpose(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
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

pub(super) fn smooth_segment(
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
