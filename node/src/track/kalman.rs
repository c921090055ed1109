//! Deep SORT's constant-velocity Kalman filter on a box's
//! `(x, y, a, h)` — centre, aspect ratio `w / h`, height — and their
//! velocities, in pixels and frames. The noise scales with the box height
//! (standard deviations `h / 20` for position, `h / 160` for velocity), as
//! in Wojke et al. (2017).

use nalgebra::{SMatrix, SVector};

pub type State = SVector<f64, 8>;
pub type StateCov = SMatrix<f64, 8, 8>;
pub type Measurement = SVector<f64, 4>;
pub type MeasurementCov = SMatrix<f64, 4, 4>;

const STD_POSITION: f64 = 1.0 / 20.0;
const STD_VELOCITY: f64 = 1.0 / 160.0;

/// χ²(4) 95 % quantile: Mahalanobis gate on `(x, y, a, h)`.
pub const GATE_CHI2_4: f64 = 9.4877;

/// χ²(2) 95 % quantile: Mahalanobis gate on the centre `(x, y)` alone.
pub const GATE_CHI2_2: f64 = 5.9915;

/// `(x, y, a, h)` of a box given by its corners.
pub fn xyah(x1: f32, y1: f32, x2: f32, y2: f32) -> Measurement {
    let (w, h) = (f64::from(x2 - x1), f64::from(y2 - y1).max(1e-6));
    Measurement::new(f64::from(x1) + w / 2.0, f64::from(y1) + h / 2.0, w / h, h)
}

/// Box corners `(x1, y1, x2, y2)` of a state's `(x, y, a, h)`.
pub fn corners(mean: &State) -> [f64; 4] {
    let (h, w) = (mean[3], mean[2] * mean[3]);
    [
        mean[0] - w / 2.0,
        mean[1] - h / 2.0,
        mean[0] + w / 2.0,
        mean[1] + h / 2.0,
    ]
}

fn diag8(v: [f64; 8]) -> StateCov {
    StateCov::from_diagonal(&State::from_column_slice(&v.map(|s| s * s)))
}

fn diag4(v: [f64; 4]) -> MeasurementCov {
    MeasurementCov::from_diagonal(&Measurement::from_column_slice(&v.map(|s| s * s)))
}

/// A track's state: mean and covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    pub mean: State,
    pub cov: StateCov,
}

impl Gaussian {
    /// A new track from its first measurement (velocities unknown).
    pub fn initiate(z: &Measurement) -> Self {
        let h = z[3];
        let mut mean = State::zeros();
        mean.fixed_rows_mut::<4>(0).copy_from(z);
        let (p, v) = (STD_POSITION * h, STD_VELOCITY * h);
        Self {
            mean,
            cov: diag8([
                2.0 * p,
                2.0 * p,
                1e-2,
                2.0 * p,
                10.0 * v,
                10.0 * v,
                1e-5,
                10.0 * v,
            ]),
        }
    }

    /// One frame ahead.
    pub fn predict(&mut self) {
        let h = self.mean[3];
        let (p, v) = (STD_POSITION * h, STD_VELOCITY * h);
        let mut f = StateCov::identity();
        for i in 0..4 {
            f[(i, i + 4)] = 1.0;
        }
        self.mean = f * self.mean;
        self.cov = f * self.cov * f.transpose() + diag8([p, p, 1e-2, p, v, v, 1e-5, v]);
    }

    /// The predicted measurement and its covariance.
    pub fn project(&self) -> (Measurement, MeasurementCov) {
        let h = self.mean[3];
        let p = STD_POSITION * h;
        let mean = self.mean.fixed_rows::<4>(0).into_owned();
        let cov = self.cov.fixed_view::<4, 4>(0, 0).into_owned() + diag4([p, p, 1e-1, p]);
        (mean, cov)
    }

    /// The Kalman update with measurement `z`.
    pub fn update(&mut self, z: &Measurement) {
        let (zm, s) = self.project();
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        // K = P Hᵀ S⁻¹; H picks the first four components.
        let pht = self.cov.fixed_view::<8, 4>(0, 0).into_owned();
        let k = pht * s_inv;
        self.mean += k * (z - zm);
        self.cov -= k * s * k.transpose();
    }

    /// Squared Mahalanobis distance of the centre of measurement `z` from
    /// the predicted centre (aspect and height left out).
    pub fn centre_distance(&self, z: &Measurement) -> f64 {
        let (zm, s) = self.project();
        let d = nalgebra::Vector2::new(z[0] - zm[0], z[1] - zm[1]);
        s.fixed_view::<2, 2>(0, 0)
            .into_owned()
            .try_inverse()
            .map_or(f64::INFINITY, |si| (d.transpose() * si * d)[(0, 0)])
    }

    /// Squared Mahalanobis distance of measurement `z` from the prediction.
    pub fn gating_distance(&self, z: &Measurement) -> f64 {
        let (zm, s) = self.project();
        let d = z - zm;
        s.try_inverse()
            .map_or(f64::INFINITY, |si| (d.transpose() * si * d)[(0, 0)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_a_box_moving_at_constant_speed() {
        let mut g = Gaussian::initiate(&xyah(100.0, 100.0, 180.0, 140.0));
        for k in 1..30 {
            g.predict();
            let dx = 5.0 * k as f32;
            let z = xyah(100.0 + dx, 100.0, 180.0 + dx, 140.0);
            assert!(g.gating_distance(&z) < GATE_CHI2_4 || k < 3, "frame {k}");
            g.update(&z);
        }
        // Velocity learned; the prediction lands on the next box.
        g.predict();
        let z = xyah(250.0, 100.0, 330.0, 140.0);
        assert!((g.mean[0] - z[0]).abs() < 0.5, "{}", g.mean[0]);
        assert!((g.mean[4] - 5.0).abs() < 0.2);
        // A box elsewhere is far outside the gate.
        assert!(g.gating_distance(&xyah(600.0, 300.0, 680.0, 340.0)) > 100.0);
        let c = corners(&g.mean);
        assert!((c[2] - c[0] - 80.0).abs() < 0.5 && (c[3] - c[1] - 40.0).abs() < 0.5);
    }
}
