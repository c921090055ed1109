//! The deck→pixel mapping of a *calibrated* camera: `H = K·[r₁ r₂ t]`.
//!
//! A general homography has 8 degrees of freedom; with the intrinsics known
//! (the camera config has them), the deck plane's image is fixed by the
//! camera's pose alone — 6. Fitting the pose rather than a free homography
//! uses that knowledge: it needs fewer landmarks, and it extrapolates far
//! better beyond them (towards the camera, where landmarks are scarce).
//! The pose is initialised from a homography ([`super::homography`]),
//! refined by Gauss–Newton on the pixel reprojection error, and carries the
//! covariance of its six parameters.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use deckwatch_proto::Intrinsics;

use super::homography::Homography;
use super::DeckError;

/// Rotation `exp([ω]×)` (Rodrigues).
fn rodrigues(w: &Vector3<f64>) -> Matrix3<f64> {
    let th = w.norm();
    let k = if th > 1e-12 { w / th } else { Vector3::zeros() };
    let kx = skew(&k);
    Matrix3::identity() + kx * th.sin() + kx * kx * (1.0 - th.cos())
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A camera pose relative to the deck: `p_cam = R·(X, Y, 0) + t`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseFit {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    /// Deck → undistorted pixel, `K·[r₁ r₂ t]`, normalised.
    pub h: Homography,
    pub residuals: Vec<f64>,
    pub rms: f64,
    pub sigma: f64,
    /// Covariance of (ω, t), the rotation perturbation and translation.
    cov: SMatrix<f64, 6, 6>,
    k: Intrinsics,
}

/// Pixel of deck point `(x, y)` and its derivatives with respect to the six
/// pose parameters (perturbation of R on the right, then t).
fn project(
    k: &Intrinsics,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    x: f64,
    y: f64,
) -> Option<([f64; 2], [[f64; 6]; 2])> {
    let p = Vector3::new(x, y, 0.0);
    let pc = r * p + t;
    if pc.z <= 1e-9 {
        return None;
    }
    let (iz, iz2) = (1.0 / pc.z, 1.0 / (pc.z * pc.z));
    let du = [k.fx * iz, 0.0, -k.fx * pc.x * iz2];
    let dv = [0.0, k.fy * iz, -k.fy * pc.y * iz2];
    // ∂pc/∂ω = −R·[p]×, ∂pc/∂t = I.
    let dw = -(r * skew(&p));
    let mut j = [[0.0; 6]; 2];
    for (row, d) in [du, dv].iter().enumerate() {
        for c in 0..3 {
            j[row][c] = (0..3).map(|i| d[i] * dw[(i, c)]).sum();
            j[row][3 + c] = d[c];
        }
    }
    Some(([k.fx * pc.x * iz + k.cx, k.fy * pc.y * iz + k.cy], j))
}

/// How far a camera may move between two frames (1σ): sway turns it, and
/// a pole or tripod carries its centre a little. The next frame's prior is
/// this frame's pose with its covariance widened by this motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseMotion {
    /// Rotation per frame, radians.
    pub rotation: f64,
    /// Displacement of the camera's centre per frame, metres.
    pub position: f64,
}

/// A Gaussian prior on the pose (from the previous frame): mean and
/// information matrix of `(ω, t)` about that mean.
#[derive(Debug, Clone, PartialEq)]
pub struct PosePrior {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    info: SMatrix<f64, 6, 6>,
}

impl PosePrior {
    /// `(ω, dt)` that take pose `(r, t)` to the prior's mean:
    /// `R_prior = r·exp([ω]×)`, `t_prior = t + dt`.
    fn offset(&self, r: &Matrix3<f64>, t: &Vector3<f64>) -> SVector<f64, 6> {
        let w = log_rotation(&(r.transpose() * self.rotation));
        let dt = self.translation - t;
        SVector::<f64, 6>::from_column_slice(&[w.x, w.y, w.z, dt.x, dt.y, dt.z])
    }
}

/// `ω` with `exp([ω]×) = m` for a rotation `m`.
fn log_rotation(m: &Matrix3<f64>) -> Vector3<f64> {
    let v = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    let c = ((m.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    let th = c.acos();
    if th < 1e-9 {
        v / 2.0
    } else {
        v * (th / (2.0 * th.sin()))
    }
}

/// The initial pose a homography implies (Zhang's decomposition,
/// orthonormalised), with the sign that puts the landmarks in front.
fn pose_from_homography(
    k: &Intrinsics,
    world: &[[f64; 2]],
    init: &Homography,
) -> Result<(Matrix3<f64>, Vector3<f64>), DeckError> {
    let kinv = Matrix3::new(
        1.0 / k.fx,
        0.0,
        -k.cx / k.fx,
        0.0,
        1.0 / k.fy,
        -k.cy / k.fy,
        0.0,
        0.0,
        1.0,
    );
    let m = kinv * init.0;
    let (m1, m2, m3) = (
        m.column(0).into_owned(),
        m.column(1).into_owned(),
        m.column(2).into_owned(),
    );
    let mut lambda = 2.0 / (m1.norm() + m2.norm());
    // The deck's origin may well be behind the camera: the sign comes from
    // the landmarks' centroid.
    let n = world.len().max(1) as f64;
    let (cx, cy) = world
        .iter()
        .fold((0.0, 0.0), |(a, b), w| (a + w[0], b + w[1]));
    if ((m1 * (cx / n) + m2 * (cy / n) + m3) * lambda).z < 0.0 {
        lambda = -lambda;
    }
    let (r1, r2) = (m1 * lambda, m2 * lambda);
    let approx = Matrix3::from_columns(&[r1, r2, r1.cross(&r2)]);
    let svd = approx.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(DeckError::Homography("pose initialisation failed".into()));
    };
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        r = -r;
    }
    Ok((r, m3 * lambda))
}

/// Normal equations of the reprojection error at `(r, t)`: `JᵀJ`, `Jᵀr`
/// and the residual norms.
fn normal_equations(
    k: &Intrinsics,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    world: &[[f64; 2]],
    pixels: &[[f64; 2]],
) -> (SMatrix<f64, 6, 6>, SVector<f64, 6>, Vec<f64>) {
    let mut jtj = SMatrix::<f64, 6, 6>::zeros();
    let mut jtr = SVector::<f64, 6>::zeros();
    let mut residuals = Vec::with_capacity(world.len());
    for (w, p) in world.iter().zip(pixels) {
        let Some((q, j)) = project(k, r, t, w[0], w[1]) else {
            residuals.push(f64::INFINITY);
            continue;
        };
        for c in 0..2 {
            let jr = SVector::<f64, 6>::from_row_slice(&j[c]);
            jtj += jr * jr.transpose();
            jtr += jr * (p[c] - q[c]);
        }
        residuals.push(((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt());
    }
    (jtj, jtr, residuals)
}

/// Gauss–Newton on the reprojection error (pixel noise `sigma`) plus, when
/// given, the prior's Mahalanobis term; returns the pose and the
/// information matrix at it.
fn gauss_newton(
    k: &Intrinsics,
    world: &[[f64; 2]],
    pixels: &[[f64; 2]],
    (mut r, mut t): (Matrix3<f64>, Vector3<f64>),
    sigma: f64,
    prior: Option<&PosePrior>,
) -> (Matrix3<f64>, Vector3<f64>, SMatrix<f64, 6, 6>) {
    let w = 1.0 / (sigma * sigma);
    let information = |r: &Matrix3<f64>, t: &Vector3<f64>| {
        let (jtj, jtr, _) = normal_equations(k, r, t, world, pixels);
        let (mut h, mut g) = (jtj * w, jtr * w);
        if let Some(p) = prior {
            h += p.info;
            g += p.info * p.offset(r, t);
        }
        (h, g)
    };
    for _ in 0..15 {
        let (h, g) = information(&r, &t);
        let Some(step) = h.lu().solve(&g) else {
            break;
        };
        r *= rodrigues(&Vector3::new(step[0], step[1], step[2]));
        t += Vector3::new(step[3], step[4], step[5]);
        if step.norm() < 1e-12 {
            break;
        }
    }
    let (h, _) = information(&r, &t);
    (r, t, h)
}

impl PoseFit {
    /// Refines the pose from deck points and their undistorted pixels,
    /// starting from a deck→pixel homography. The pixel noise is taken as
    /// `sigma_scale` times the residual scatter, and at least `sigma_floor`.
    /// With a `prior` (the previous frame's pose, see [`PoseFit::predict`])
    /// the pose is its Bayesian update: directions the landmarks leave
    /// unconstrained — all of them on one row, say, when a truck hides the
    /// other — keep the prior's value and uncertainty instead of wandering.
    pub fn refine(
        k: &Intrinsics,
        world: &[[f64; 2]],
        pixels: &[[f64; 2]],
        init: &Homography,
        sigma_floor: f64,
        sigma_scale: f64,
        prior: Option<&PosePrior>,
    ) -> Result<Self, DeckError> {
        let n = world.len();
        if n < 3 || n != pixels.len() {
            return Err(DeckError::Homography(format!(
                "{n} correspondences for a pose; at least 3 are needed"
            )));
        }
        // Least squares alone gives the residual scatter, i.e. the noise.
        let start = pose_from_homography(k, world, init)?;
        let (r, t, _) = gauss_newton(k, world, pixels, start, 1.0, None);
        let (_, _, residuals) = normal_equations(k, &r, &t, world, pixels);
        let sse: f64 = residuals.iter().map(|e| e * e).sum();
        let dof = 2 * n as i64 - 6;
        let scatter = if dof > 0 {
            (sse / dof as f64).sqrt()
        } else {
            0.0
        };
        let sigma = (scatter * sigma_scale).max(sigma_floor);
        let (r, t, info) = match prior {
            Some(p) => gauss_newton(
                k,
                world,
                pixels,
                (p.rotation, p.translation),
                sigma,
                Some(p),
            ),
            // Without a prior the least-squares pose stands; only the
            // information needs the noise.
            None => {
                let (jtj, _, _) = normal_equations(k, &r, &t, world, pixels);
                (r, t, jtj / (sigma * sigma))
            }
        };
        let (_, _, residuals) = normal_equations(k, &r, &t, world, pixels);
        let rms = (residuals.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
        let cov = info
            .try_inverse()
            .unwrap_or_else(SMatrix::<f64, 6, 6>::zeros);
        let kmat = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let h = Homography(
            kmat * Matrix3::from_columns(&[r.column(0).into_owned(), r.column(1).into_owned(), t]),
        )
        .normalised();
        Ok(Self {
            rotation: r,
            translation: t,
            h,
            residuals,
            rms,
            sigma,
            cov,
            k: *k,
        })
    }

    /// The prior for a frame `frames` after this one: this pose, its
    /// covariance widened by `frames` times `motion` (rotation about the
    /// camera and displacement of its centre, independent).
    pub fn predict(&self, motion: &PoseMotion, frames: u64) -> Option<PosePrior> {
        let f = frames.max(1) as f64;
        let (sr, sp) = ((motion.rotation * f).powi(2), (motion.position * f).powi(2));
        // (ω, dC) → (ω, dt): dt = R[C]×ω − R·dC, with C = −Rᵀt.
        let r = self.rotation;
        let c = -(r.transpose() * self.translation);
        let rc = r * skew(&c);
        let mut j = SMatrix::<f64, 6, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        j.fixed_view_mut::<3, 3>(3, 0).copy_from(&rc);
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-r));
        let q0 = SMatrix::<f64, 6, 6>::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[
            sr, sr, sr, sp, sp, sp,
        ]));
        let q = j * q0 * j.transpose();
        let info = (self.cov + q).try_inverse()?;
        Some(PosePrior {
            rotation: self.rotation,
            translation: self.translation,
            info,
        })
    }

    /// True when deck point `x` is in front of the camera.
    pub fn in_front(&self, x: [f64; 2]) -> bool {
        (self.rotation * Vector3::new(x[0], x[1], 0.0) + self.translation).z > 0.0
    }

    /// Covariance (px²) of the pixel of deck point `x` due to the pose's
    /// uncertainty, and ∂pixel/∂x there.
    pub fn propagate(&self, x: [f64; 2]) -> ([[f64; 2]; 2], [[f64; 2]; 2]) {
        let Some((_, j)) = project(&self.k, &self.rotation, &self.translation, x[0], x[1]) else {
            return ([[f64::INFINITY; 2]; 2], [[0.0; 2]; 2]);
        };
        let mut c = [[0.0; 2]; 2];
        for a in 0..2 {
            for b in 0..2 {
                let ja = SVector::<f64, 6>::from_row_slice(&j[a]);
                let jb = SVector::<f64, 6>::from_row_slice(&j[b]);
                c[a][b] = (ja.transpose() * self.cov * jb)[(0, 0)];
            }
        }
        (c, self.h.jacobian(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::deck::homography::{fit, FitOptions};

    #[test]
    fn recovers_a_camera_pose_from_a_homography() {
        let k = Intrinsics {
            fx: 772.0,
            fy: 772.0,
            cx: 639.5,
            cy: 359.5,
        };
        // A shoulder camera well along the deck: the deck's origin is
        // behind it, the landmarks ahead.
        let mount = deckwatch_proto::Pose {
            position: [26.0, 6.0, 5.0],
            yaw_deg: -30.0,
            pitch_deg: 30.0,
            roll_deg: 0.4,
        };
        let wc = Matrix3::from_fn(|i, j| mount.world_from_camera()[i][j]);
        let r = wc.transpose();
        let t = -(r * Vector3::new(26.0, 6.0, 5.0));
        assert!(t.z < 0.0, "origin behind the camera");
        let world: Vec<[f64; 2]> = (0..24)
            .map(|i| {
                [
                    27.5 + 5.0 * (i / 2) as f64,
                    if i % 2 == 0 { 4.2 } else { -4.2 },
                ]
            })
            .collect();
        let (pix, world): (Vec<[f64; 2]>, Vec<[f64; 2]>) = world
            .iter()
            .filter_map(|w| project(&k, &r, &t, w[0], w[1]).map(|(p, _)| (p, *w)))
            .unzip();
        assert!(pix.len() >= 6);
        let h = fit(&world, &pix, &FitOptions::default()).unwrap().h;
        let pose = PoseFit::refine(&k, &world, &pix, &h, 0.05, 1.0, None).unwrap();
        assert!((pose.rotation - r).norm() < 1e-9, "{}", pose.rotation - r);
        assert!((pose.translation - t).norm() < 1e-7);
        assert!(pose.rms < 1e-6);
        assert!(pose.in_front(world[0]));
    }
}
