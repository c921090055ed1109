//! Plane-to-plane homographies: the exact four-point solve, the normalised
//! DLT with Gauss–Newton refinement, outlier rejection, and the covariance
//! of the fit.
//!
//! A homography `H` maps `(x, y)` to `(X, Y)` by thesis Eq. 4.8:
//! `[X·w, Y·w, w]ᵀ = H · [x, y, 1]ᵀ`, normalised so that `h₃₃ = 1`.

use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector3};

use super::DeckError;

/// A 3×3 homography.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Homography(pub Matrix3<f64>);

impl Homography {
    /// Maps a point; `None` when it maps to infinity (on the horizon line).
    pub fn map(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        let v = self.0 * Vector3::new(p[0], p[1], 1.0);
        (v.z.abs() > 1e-12 * (v.x.abs() + v.y.abs()).max(1.0)).then(|| [v.x / v.z, v.y / v.z])
    }

    /// ∂(mapped point)/∂p at `p`.
    pub fn jacobian(&self, p: [f64; 2]) -> [[f64; 2]; 2] {
        let h = &self.0;
        let w = h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
        let x = (h[(0, 0)] * p[0] + h[(0, 1)] * p[1] + h[(0, 2)]) / w;
        let y = (h[(1, 0)] * p[0] + h[(1, 1)] * p[1] + h[(1, 2)]) / w;
        [
            [
                (h[(0, 0)] - x * h[(2, 0)]) / w,
                (h[(0, 1)] - x * h[(2, 1)]) / w,
            ],
            [
                (h[(1, 0)] - y * h[(2, 0)]) / w,
                (h[(1, 1)] - y * h[(2, 1)]) / w,
            ],
        ]
    }

    pub fn inverse(&self) -> Option<Self> {
        self.0.try_inverse().map(|m| Self(m).normalised())
    }

    /// Scaled so that `h₃₃ = 1` (left as is if `h₃₃` is 0).
    pub fn normalised(&self) -> Self {
        let s = self.0[(2, 2)];
        if s.abs() > 0.0 {
            Self(self.0 / s)
        } else {
            *self
        }
    }
}

/// The exact homography of four correspondences (OpenCV's
/// `getPerspectiveTransform`): the 8×8 linear system with `h₃₃ = 1`, solved
/// by LU decomposition with partial pivoting.
pub fn from_four(src: &[[f64; 2]; 4], dst: &[[f64; 2]; 4]) -> Result<Homography, DeckError> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for i in 0..4 {
        let ([x, y], [u, v]) = (src[i], dst[i]);
        let r = [x, y, 1.0, 0.0, 0.0, 0.0, -x * u, -y * u];
        let s = [0.0, 0.0, 0.0, x, y, 1.0, -x * v, -y * v];
        for j in 0..8 {
            a[(i, j)] = r[j];
            a[(i + 4, j)] = s[j];
        }
        b[i] = u;
        b[i + 4] = v;
    }
    let h = a.lu().solve(&b).ok_or_else(|| {
        DeckError::Homography("four-point system is singular (three points on a line?)".into())
    })?;
    Ok(Homography(Matrix3::new(
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0,
    )))
}

/// Hartley's normalisation: centroid to the origin, mean distance √2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    pub cx: f64,
    pub cy: f64,
    pub scale: f64,
}

impl Normalisation {
    pub fn of(pts: &[[f64; 2]]) -> Self {
        let n = pts.len().max(1) as f64;
        let cx = pts.iter().map(|p| p[0]).sum::<f64>() / n;
        let cy = pts.iter().map(|p| p[1]).sum::<f64>() / n;
        let mean = pts
            .iter()
            .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
            .sum::<f64>()
            / n;
        let scale = if mean > 0.0 {
            std::f64::consts::SQRT_2 / mean
        } else {
            1.0
        };
        Self { cx, cy, scale }
    }

    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        [(p[0] - self.cx) * self.scale, (p[1] - self.cy) * self.scale]
    }

    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.scale,
            0.0,
            -self.scale * self.cx,
            0.0,
            self.scale,
            -self.scale * self.cy,
            0.0,
            0.0,
            1.0,
        )
    }
}

/// The DLT solution in normalised coordinates (no refinement).
fn dlt_normalised(src: &[[f64; 2]], dst: &[[f64; 2]]) -> Result<Matrix3<f64>, DeckError> {
    let n = src.len();
    let mut a = DMatrix::<f64>::zeros(2 * n.max(5), 9);
    for i in 0..n {
        let ([x, y], [u, v]) = (src[i], dst[i]);
        let r = [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u];
        let s = [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v];
        for j in 0..9 {
            a[(2 * i, j)] = r[j];
            a[(2 * i + 1, j)] = s[j];
        }
    }
    // Rows of zeros pad exactly four points to a square-or-taller system.
    let svd = a.svd(false, true);
    let vt = svd
        .v_t
        .ok_or_else(|| DeckError::Homography("SVD failed".into()))?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or_else(|| DeckError::Homography("no singular values".into()))?;
    let h = vt.row(imin);
    Ok(Matrix3::new(
        h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8],
    ))
}

/// 8 parameters of a homography with `h₃₃ = 1`.
type Params = SVector<f64, 8>;

fn params_of(h: &Matrix3<f64>) -> Params {
    let h = h / h[(2, 2)];
    Params::from_column_slice(&[
        h[(0, 0)],
        h[(0, 1)],
        h[(0, 2)],
        h[(1, 0)],
        h[(1, 1)],
        h[(1, 2)],
        h[(2, 0)],
        h[(2, 1)],
    ])
}

fn matrix_of(p: &Params) -> Matrix3<f64> {
    Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 1.0)
}

/// Mapped point and its derivatives with respect to the 8 parameters.
fn map_with_jacobian(p: &Params, x: f64, y: f64) -> ([f64; 2], [[f64; 8]; 2]) {
    let w = p[6] * x + p[7] * y + 1.0;
    let u = (p[0] * x + p[1] * y + p[2]) / w;
    let v = (p[3] * x + p[4] * y + p[5]) / w;
    (
        [u, v],
        [
            [x / w, y / w, 1.0 / w, 0.0, 0.0, 0.0, -u * x / w, -u * y / w],
            [0.0, 0.0, 0.0, x / w, y / w, 1.0 / w, -v * x / w, -v * y / w],
        ],
    )
}

/// A least-squares homography `src → dst` with what is known about it.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The homography in the original coordinates.
    pub h: Homography,
    /// Per correspondence: used in the final fit.
    pub inliers: Vec<bool>,
    /// Residuals `|H(src) − dst|` of every correspondence, in dst units.
    pub residuals: Vec<f64>,
    /// RMS residual over the inliers.
    pub rms: f64,
    /// The per-coordinate noise used for the covariance (dst units).
    pub sigma: f64,
    src_norm: Normalisation,
    dst_norm: Normalisation,
    /// Parameters in normalised coordinates and their covariance.
    params: Params,
    cov: SMatrix<f64, 8, 8>,
}

/// Options of [`fit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Reject correspondences whose residual exceeds
    /// `max(reject_sigmas · robust σ, reject_floor)`; 0 disables rejection.
    pub reject_sigmas: f64,
    pub reject_floor: f64,
    /// The noise assumed at least, per coordinate, for the covariance (dst
    /// units): the residuals of a few points underestimate it.
    pub sigma_floor: f64,
    pub gauss_newton_iterations: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            reject_sigmas: 3.0,
            reject_floor: 0.5,
            sigma_floor: 0.05,
            gauss_newton_iterations: 10,
        }
    }
}

/// Normalised DLT, Gauss–Newton on the geometric error in dst, then
/// (optionally) rejection of outliers and refit until the inlier set is
/// stable.
pub fn fit(src: &[[f64; 2]], dst: &[[f64; 2]], opts: &FitOptions) -> Result<Fit, DeckError> {
    let n = src.len();
    if n != dst.len() || n < 4 {
        return Err(DeckError::Homography(format!(
            "{n} correspondences; at least 4 are needed"
        )));
    }
    let mut inliers = vec![true; n];
    let mut result = None;
    for _round in 0..6 {
        let s: Vec<[f64; 2]> = (0..n).filter(|&i| inliers[i]).map(|i| src[i]).collect();
        let d: Vec<[f64; 2]> = (0..n).filter(|&i| inliers[i]).map(|i| dst[i]).collect();
        if s.len() < 4 {
            return Err(DeckError::Homography(format!(
                "only {} inliers left",
                s.len()
            )));
        }
        let f = fit_once(&s, &d, src, dst, opts)?;
        if opts.reject_sigmas <= 0.0 {
            let mut f = f;
            f.inliers = inliers;
            return Ok(f);
        }
        let mut inl: Vec<f64> = (0..n)
            .filter(|&i| inliers[i])
            .map(|i| f.residuals[i])
            .collect();
        inl.sort_by(f64::total_cmp);
        let median = inl[inl.len() / 2];
        let thr = (opts.reject_sigmas * 1.4826 * median).max(opts.reject_floor);
        let next: Vec<bool> = f.residuals.iter().map(|&r| r <= thr).collect();
        let stable = next == inliers;
        result = Some((f, inliers.clone()));
        if stable {
            break;
        }
        inliers = next;
    }
    let (mut f, inl) = result.ok_or_else(|| DeckError::Homography("no fit".into()))?;
    f.inliers = inl;
    Ok(f)
}

fn fit_once(
    src: &[[f64; 2]],
    dst: &[[f64; 2]],
    all_src: &[[f64; 2]],
    all_dst: &[[f64; 2]],
    opts: &FitOptions,
) -> Result<Fit, DeckError> {
    let sn = Normalisation::of(src);
    let dn = Normalisation::of(dst);
    let s: Vec<[f64; 2]> = src.iter().map(|&p| sn.apply(p)).collect();
    let d: Vec<[f64; 2]> = dst.iter().map(|&p| dn.apply(p)).collect();
    let h0 = dlt_normalised(&s, &d)?;
    if h0[(2, 2)].abs() < 1e-12 {
        return Err(DeckError::Homography("degenerate configuration".into()));
    }
    let mut p = params_of(&h0);
    let mut jtj = SMatrix::<f64, 8, 8>::zeros();
    for _ in 0..opts.gauss_newton_iterations {
        jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = Params::zeros();
        for (a, b) in s.iter().zip(&d) {
            let (m, j) = map_with_jacobian(&p, a[0], a[1]);
            for c in 0..2 {
                let r = b[c] - m[c];
                let jr = SVector::<f64, 8>::from_row_slice(&j[c]);
                jtj += jr * jr.transpose();
                jtr += jr * r;
            }
        }
        let Some(step) = jtj.lu().solve(&jtr) else {
            break;
        };
        p += step;
        if step.norm() < 1e-15 * p.norm().max(1.0) {
            break;
        }
    }
    let h = Homography(
        dn.matrix().try_inverse().unwrap_or_else(Matrix3::identity) * matrix_of(&p) * sn.matrix(),
    )
    .normalised();
    // Squared distance between the mapped source point and its destination.
    let sq_err = |a: &[f64; 2], b: &[f64; 2]| {
        h.map(*a).map_or(f64::INFINITY, |m| {
            (m[0] - b[0]).powi(2) + (m[1] - b[1]).powi(2)
        })
    };
    let residuals: Vec<f64> = all_src
        .iter()
        .zip(all_dst)
        .map(|(a, b)| sq_err(a, b).sqrt())
        .collect();
    let used: Vec<f64> = src.iter().zip(dst).map(|(a, b)| sq_err(a, b)).collect();
    let sse: f64 = used.iter().sum();
    let rms = (sse / used.len() as f64).sqrt();
    let dof = 2 * used.len() as i64 - 8;
    let sigma_est = if dof > 0 {
        (sse / dof as f64).sqrt()
    } else {
        0.0
    };
    let sigma = sigma_est.max(opts.sigma_floor);
    // Covariance of the normalised parameters: σ̂² (JᵀJ)⁻¹ with σ̂ the noise
    // in normalised dst units.
    let sigma_n = sigma * dn.scale;
    let cov = jtj
        .try_inverse()
        .map_or(SMatrix::<f64, 8, 8>::zeros(), |inv| inv * sigma_n * sigma_n);
    Ok(Fit {
        h,
        inliers: Vec::new(),
        residuals,
        rms,
        sigma,
        src_norm: sn,
        dst_norm: dn,
        params: p,
        cov,
    })
}

impl Fit {
    /// True when `x` lies on the same side of the homography's vanishing
    /// line as the fitted source points (for a deck→pixel fit: in front of
    /// the camera).
    pub fn in_front(&self, x: [f64; 2]) -> bool {
        let w = |p: [f64; 2]| self.h.0[(2, 0)] * p[0] + self.h.0[(2, 1)] * p[1] + self.h.0[(2, 2)];
        w(x) * w([self.src_norm.cx, self.src_norm.cy]) > 0.0
    }

    /// The covariance (dst units²) of `H(x)` due to the fit's uncertainty,
    /// and ∂H(x)/∂x, at source point `x`.
    pub fn propagate(&self, x: [f64; 2]) -> ([[f64; 2]; 2], [[f64; 2]; 2]) {
        let xn = self.src_norm.apply(x);
        let (_, j) = map_with_jacobian(&self.params, xn[0], xn[1]);
        let inv_d = 1.0 / self.dst_norm.scale;
        let mut c = [[0.0; 2]; 2];
        for a in 0..2 {
            for b in 0..2 {
                let ja = SVector::<f64, 8>::from_row_slice(&j[a]);
                let jb = SVector::<f64, 8>::from_row_slice(&j[b]);
                c[a][b] = (ja.transpose() * self.cov * jb)[(0, 0)] * inv_d * inv_d;
            }
        }
        (c, self.h.jacobian(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h_true() -> Homography {
        Homography(Matrix3::new(
            0.9, 0.05, 12.0, -0.03, 1.1, -4.0, 1e-4, -2e-4, 1.0,
        ))
    }

    #[test]
    fn four_points_and_dlt_recover_an_exact_homography() {
        let h = h_true();
        let src = [[10.0, 20.0], [900.0, 35.0], [870.0, 600.0], [40.0, 640.0]];
        let dst = src.map(|p| h.map(p).unwrap());
        let h4 = from_four(&src, &dst).unwrap();
        let more: Vec<[f64; 2]> = (0..20)
            .map(|i| [30.0 * i as f64, 17.0 * i as f64 + 5.0 * (i % 3) as f64])
            .collect();
        let md: Vec<[f64; 2]> = more.iter().map(|&p| h.map(p).unwrap()).collect();
        let hf = fit(&more, &md, &FitOptions::default()).unwrap().h;
        for (a, b) in [(h4, h), (hf, h)] {
            for i in 0..3 {
                for j in 0..3 {
                    let (x, y) = (a.0[(i, j)], b.0[(i, j)]);
                    assert!((x - y).abs() <= 1e-9 * y.abs().max(1e-6), "{x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn outliers_are_rejected() {
        let h = h_true();
        let src: Vec<[f64; 2]> = (0..30)
            .map(|i| [37.0 * (i % 6) as f64, 41.0 * (i / 6) as f64])
            .collect();
        let mut dst: Vec<[f64; 2]> = src.iter().map(|&p| h.map(p).unwrap()).collect();
        for i in [3, 11, 17] {
            dst[i][0] += 15.0;
        }
        let f = fit(&src, &dst, &FitOptions::default()).unwrap();
        assert_eq!(f.inliers.iter().filter(|&&x| !x).count(), 3);
        assert!(!f.inliers[3] && !f.inliers[11] && !f.inliers[17]);
        assert!(f.rms < 1e-6);
    }
}
