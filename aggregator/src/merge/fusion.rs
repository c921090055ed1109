//! Fusion: a grid time's observations of one tire carried to it along
//! the vehicle's velocity and combined by their inverse covariances.

use deckwatch_proto::fused::FusedRecord;

use super::axles::AxleBins;
use super::slot::TirePoint;
use super::vehicle::Vehicle;

impl Vehicle {
    /// The records of the passage: each (axle, side) and grid bin of
    /// `axles` fused at the bin's time, in time order.
    pub(super) fn fused(&self, axles: &AxleBins, period_ns: i64) -> Vec<FusedRecord> {
        let class = self.class();
        let mut out = Vec::new();
        for ((axle, side), bins) in axles {
            for (&bin, pts) in bins {
                let t = bin * period_ns;
                if let Some((x, y, sx, sy)) = self.fuse(pts, t) {
                    out.push(FusedRecord {
                        time_ns: t,
                        vehicle: self.id,
                        class: class.clone(),
                        axle: *axle,
                        side: *side,
                        x,
                        y,
                        sigma_x: sx,
                        sigma_y: sy,
                    });
                }
            }
        }
        out.sort_by_key(|r| (r.time_ns, r.axle, r.side));
        out
    }

    /// Inverse-covariance fusion of `pts` carried to time `t`.
    pub(super) fn fuse(&self, pts: &[TirePoint], t: i64) -> Option<(f64, f64, f64, f64)> {
        let mut info = [[0.0f64; 2]; 2];
        let mut vec = [0.0f64; 2];
        for p in pts {
            let (x, y) = self.predict(p, t);
            let dt = (t - p.t) as f64 * 1e-9;
            let speed2 = self.v[0] * self.v[0] + self.v[1] * self.v[1];
            // Timing error moves the point along the motion.
            let tv = speed2 * p.sigma_t * p.sigma_t;
            let ux = if speed2 > 0.0 {
                self.v[0] * self.v[0] / speed2
            } else {
                1.0
            };
            let uy = 1.0 - ux;
            let c = [
                [p.cov[0][0] + tv * ux + 1e-8 * dt.abs(), p.cov[0][1]],
                [p.cov[1][0], p.cov[1][1] + tv * uy + 1e-8 * dt.abs()],
            ];
            let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
            if !(det.is_finite() && det > 0.0) {
                continue;
            }
            let inv = [
                [c[1][1] / det, -c[0][1] / det],
                [-c[1][0] / det, c[0][0] / det],
            ];
            for i in 0..2 {
                for j in 0..2 {
                    info[i][j] += inv[i][j];
                }
            }
            vec[0] += inv[0][0] * x + inv[0][1] * y;
            vec[1] += inv[1][0] * x + inv[1][1] * y;
        }
        let det = info[0][0] * info[1][1] - info[0][1] * info[1][0];
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let cov = [
            [info[1][1] / det, -info[0][1] / det],
            [-info[1][0] / det, info[0][0] / det],
        ];
        let x = cov[0][0] * vec[0] + cov[0][1] * vec[1];
        let y = cov[1][0] * vec[0] + cov[1][1] * vec[1];
        Some((x, y, cov[0][0].sqrt(), cov[1][1].sqrt()))
    }
}
