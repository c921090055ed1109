//! Pyramidal Lucas–Kanade for single points, with OpenCV's arithmetic
//! (`calcOpticalFlowPyrLK`, lkpyramid.cpp): bilinear sampling with 14-bit
//! fixed-point weights, intensities scaled by 32, Scharr derivatives, the
//! minimum-eigenvalue test, the stop criteria, and the half-step on
//! oscillation. Results agree with OpenCV's to about a thousandth of a pixel
//! on the same images (see the fixture tests).
//!
//! The source side of a point (its patch, derivatives and normal matrix at
//! every level) is a [`PointTemplate`], computed once: a landmark's template
//! from the first frame is reused in every later frame, which is what makes
//! tracking drift-free.

use super::pyramid::{level_deriv, level_size, level_window, Window};
use crate::image::Gray;

/// Lucas–Kanade parameters, OpenCV's names and meaning. Defaults are the
/// thesis's (§4.1.1): 5×5 window, `max_level` 2, stop at 0.01 px or 50
/// iterations, minimum eigenvalue 1e-4 (OpenCV's default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkParams {
    /// Window side in pixels (odd).
    pub win: usize,
    /// Highest pyramid level (0 = no pyramid; 2 = levels 0, 1, 2).
    pub max_level: usize,
    pub max_iter: usize,
    /// Stop when an update moves less than this, pixels.
    pub epsilon: f64,
    /// Reject windows whose normal matrix's smaller eigenvalue, divided by
    /// the window area (in OpenCV's scaling), is below this: textureless.
    pub min_eig: f64,
}

impl Default for LkParams {
    fn default() -> Self {
        Self {
            win: 5,
            max_level: 2,
            max_iter: 50,
            epsilon: 0.01,
            min_eig: 1e-4,
        }
    }
}

const W_BITS: i32 = 14;
const W_BITS1: i32 = 14;
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

#[inline]
fn descale(x: i64, n: i32) -> i64 {
    (x + (1 << (n - 1))) >> n
}

/// 14-bit bilinear weights of fractional offsets `(a, b)`, as OpenCV.
#[inline]
fn weights(a: f32, b: f32) -> [i64; 4] {
    let s = (1 << W_BITS) as f32;
    let w00 = ((1.0 - a) * (1.0 - b) * s).round_ties_even() as i64;
    let w01 = (a * (1.0 - b) * s).round_ties_even() as i64;
    let w10 = ((1.0 - a) * b * s).round_ties_even() as i64;
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

/// Bilinear sample of a target window at `(x, y) + fraction`, in OpenCV's
/// fixed point: intensity × 32, rounded.
#[inline]
fn sample32(jw: &Window, x: i64, y: i64, w: &[i64; 4]) -> i64 {
    let s = i64::from(jw.at(x, y)) * w[0]
        + i64::from(jw.at(x + 1, y)) * w[1]
        + i64::from(jw.at(x, y + 1)) * w[2]
        + i64::from(jw.at(x + 1, y + 1)) * w[3];
    descale(s, W_BITS1 - 5)
}

/// The source side of one point at one level.
#[derive(Debug, Clone, PartialEq)]
struct LevelTemplate {
    /// The point at this level (not shifted by the half window).
    point: (f32, f32),
    /// False when the window is out of the image or fails the eigenvalue test.
    usable: bool,
    a11: f32,
    a12: f32,
    a22: f32,
    d_inv: f32,
    min_eig: f32,
    ival: Vec<i64>,
    ix: Vec<i64>,
    iy: Vec<i64>,
}

/// The source side of a point at every level.
#[derive(Debug, Clone, PartialEq)]
pub struct PointTemplate {
    pub point: (f32, f32),
    params: LkParams,
    levels: Vec<LevelTemplate>,
}

impl PointTemplate {
    /// Builds the template of `point` in image `img`.
    pub fn new(img: Gray<'_>, point: (f32, f32), params: &LkParams) -> Self {
        let win = params.win as i64;
        let half = (params.win / 2) as f32;
        let levels = (0..=params.max_level)
            .map(|level| {
                let scale = 1.0 / (1u32 << level) as f32;
                let p = (point.0 * scale, point.1 * scale);
                let (lw, lh) = level_size(img.width, img.height, level);
                let (px, py) = (p.0 - half, p.1 - half);
                let (ix0, iy0) = (px.floor() as i64, py.floor() as i64);
                let mut t = LevelTemplate {
                    point: p,
                    usable: false,
                    a11: 0.0,
                    a12: 0.0,
                    a22: 0.0,
                    d_inv: 0.0,
                    min_eig: 0.0,
                    ival: Vec::new(),
                    ix: Vec::new(),
                    iy: Vec::new(),
                };
                if ix0 < -win || ix0 >= lw as i64 || iy0 < -win || iy0 >= lh as i64 {
                    return t;
                }
                let pix = level_window(img, level, ix0, iy0, params.win + 1, params.win + 1);
                let der = level_deriv(img, level, ix0, iy0, params.win + 1, params.win + 1);
                let w = weights(px - ix0 as f32, py - iy0 as f32);
                let (mut a11, mut a12, mut a22) = (0f64, 0f64, 0f64);
                for y in 0..win {
                    for x in 0..win {
                        let (gx, gy) = (ix0 + x, iy0 + y);
                        let s = |f: &dyn Fn(i64, i64) -> i64| {
                            f(gx, gy) * w[0]
                                + f(gx + 1, gy) * w[1]
                                + f(gx, gy + 1) * w[2]
                                + f(gx + 1, gy + 1) * w[3]
                        };
                        let ival = descale(s(&|a, b| i64::from(pix.at(a, b))), W_BITS1 - 5);
                        let ixv = descale(s(&|a, b| i64::from(der.at(a, b).0)), W_BITS1);
                        let iyv = descale(s(&|a, b| i64::from(der.at(a, b).1)), W_BITS1);
                        t.ival.push(ival);
                        t.ix.push(ixv);
                        t.iy.push(iyv);
                        a11 += (ixv * ixv) as f64;
                        a12 += (ixv * iyv) as f64;
                        a22 += (iyv * iyv) as f64;
                    }
                }
                t.a11 = a11 as f32 * FLT_SCALE;
                t.a12 = a12 as f32 * FLT_SCALE;
                t.a22 = a22 as f32 * FLT_SCALE;
                let d = t.a11 * t.a22 - t.a12 * t.a12;
                t.min_eig = (t.a22 + t.a11
                    - ((t.a11 - t.a22).powi(2) + 4.0 * t.a12 * t.a12).sqrt())
                    / (2 * params.win * params.win) as f32;
                t.usable = f64::from(t.min_eig) >= params.min_eig && d >= f32::EPSILON;
                t.d_inv = if t.usable { 1.0 / d } else { 0.0 };
                t
            })
            .collect();
        Self {
            point,
            params: *params,
            levels,
        }
    }

    /// The smaller eigenvalue of the level-0 normal matrix over the window
    /// area (OpenCV's `minEig`): how well textured the point is.
    pub fn min_eig(&self) -> f32 {
        self.levels.first().map_or(0.0, |l| l.min_eig)
    }

    /// False when the level-0 window is out of the image or textureless: no
    /// frame can track such a template.
    pub fn is_usable(&self) -> bool {
        self.levels.first().is_some_and(|l| l.usable)
    }
}

/// Why tracking a point failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LkFailure {
    /// The window left the image.
    OutOfImage,
    /// The level-0 window is textureless (minimum eigenvalue test).
    Textureless,
}

/// Where the point went, and how well the window matched there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkResult {
    pub point: (f32, f32),
    pub status: Result<(), LkFailure>,
    /// Mean absolute difference between the windows at the final position,
    /// grey levels (OpenCV's `err`).
    pub error: f32,
}

/// Level windows of the target image, recomputed only when the point
/// leaves the cached window.
struct TargetLevel {
    win: Option<Window>,
}

impl TargetLevel {
    fn ensure(&mut self, img: Gray<'_>, level: usize, ix: i64, iy: i64, size: usize) -> &Window {
        let need =
            |w: &Window| w.contains(ix, iy) && w.contains(ix + size as i64, iy + size as i64);
        if !self.win.as_ref().is_some_and(need) {
            const MARGIN: i64 = 8;
            self.win = Some(level_window(
                img,
                level,
                ix - MARGIN,
                iy - MARGIN,
                size + 1 + 2 * MARGIN as usize,
                size + 1 + 2 * MARGIN as usize,
            ));
        }
        self.win.as_ref().expect("window was just set")
    }
}

/// Tracks a template into `img`, starting from `guess` (OpenCV's
/// `OPTFLOW_USE_INITIAL_FLOW`) or from the template's own position.
pub fn track(t: &PointTemplate, img: Gray<'_>, guess: Option<(f32, f32)>) -> LkResult {
    let p = &t.params;
    let win = p.win as i64;
    let half = (p.win / 2) as f32;
    let eps2 = p.epsilon * p.epsilon;
    let mut next = guess.unwrap_or(t.point);
    let mut status = Ok(());
    let mut error = 0.0;
    for level in (0..=p.max_level).rev() {
        let lt = &t.levels[level];
        next = if level == p.max_level {
            match guess {
                Some(g) => {
                    let s = 1.0 / (1u32 << level) as f32;
                    (g.0 * s, g.1 * s)
                }
                None => lt.point,
            }
        } else {
            (next.0 * 2.0, next.1 * 2.0)
        };
        if !lt.usable {
            if level == 0 {
                status = Err(if lt.ival.is_empty() {
                    LkFailure::OutOfImage
                } else {
                    LkFailure::Textureless
                });
            }
            continue;
        }
        let (lw, lh) = level_size(img.width, img.height, level);
        let mut target = TargetLevel { win: None };
        let mut np = (next.0 - half, next.1 - half);
        let mut prev_delta = (0.0f32, 0.0f32);
        for j in 0..p.max_iter {
            let (ix, iy) = (np.0.floor() as i64, np.1.floor() as i64);
            if ix < -win || ix >= lw as i64 || iy < -win || iy >= lh as i64 {
                if level == 0 {
                    status = Err(LkFailure::OutOfImage);
                }
                break;
            }
            let w = weights(np.0 - ix as f32, np.1 - iy as f32);
            let jw = target.ensure(img, level, ix, iy, p.win);
            let (mut b1, mut b2) = (0i64, 0i64);
            let mut k = 0;
            for y in 0..win {
                for x in 0..win {
                    let diff = sample32(jw, ix + x, iy + y, &w) - lt.ival[k];
                    b1 += diff * lt.ix[k];
                    b2 += diff * lt.iy[k];
                    k += 1;
                }
            }
            let (b1, b2) = (b1 as f32 * FLT_SCALE, b2 as f32 * FLT_SCALE);
            let delta = (
                (lt.a12 * b2 - lt.a22 * b1) * lt.d_inv,
                (lt.a12 * b1 - lt.a11 * b2) * lt.d_inv,
            );
            np = (np.0 + delta.0, np.1 + delta.1);
            next = (np.0 + half, np.1 + half);
            if f64::from(delta.0).powi(2) + f64::from(delta.1).powi(2) <= eps2 {
                break;
            }
            if j > 0
                && (delta.0 + prev_delta.0).abs() < 0.01
                && (delta.1 + prev_delta.1).abs() < 0.01
            {
                next = (next.0 - delta.0 * 0.5, next.1 - delta.1 * 0.5);
                break;
            }
            prev_delta = delta;
        }
        if level == 0 && status.is_ok() {
            let np = (next.0 - half, next.1 - half);
            let (ix, iy) = (np.0.floor() as i64, np.1.floor() as i64);
            if ix < -win || ix >= lw as i64 || iy < -win || iy >= lh as i64 {
                status = Err(LkFailure::OutOfImage);
            } else {
                let w = weights(np.0 - ix as f32, np.1 - iy as f32);
                let jw = target.ensure(img, level, ix, iy, p.win);
                let mut sum = 0.0f32;
                let mut k = 0;
                for y in 0..win {
                    for x in 0..win {
                        sum += ((sample32(jw, ix + x, iy + y, &w) - lt.ival[k]) as f32).abs();
                        k += 1;
                    }
                }
                error = sum / (32 * p.win * p.win) as f32;
            }
        }
    }
    LkResult {
        point: next,
        status,
        error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth blob image.
    fn blob(w: usize, h: usize, cx: f32, cy: f32) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let r2 = (x - cx).powi(2) + (y - cy).powi(2);
                (40.0 + 180.0 * (-r2 / 30.0).exp()) as u8
            })
            .collect()
    }

    #[test]
    fn tracks_a_shifted_blob() {
        let (w, h) = (80, 60);
        let a = blob(w, h, 40.0, 30.0);
        let b = blob(w, h, 43.3, 28.6);
        let ia = Gray::new(w, h, &a).unwrap();
        let ib = Gray::new(w, h, &b).unwrap();
        let params = LkParams::default();
        let t = PointTemplate::new(ia, (37.0, 30.0), &params);
        let r = track(&t, ib, None);
        assert!(r.status.is_ok());
        assert!(
            (r.point.0 - 40.3).abs() < 0.1 && (r.point.1 - 28.6).abs() < 0.1,
            "{:?}",
            r.point
        );
    }

    #[test]
    fn flat_windows_are_textureless() {
        let data = vec![100u8; 50 * 50];
        let img = Gray::new(50, 50, &data).unwrap();
        let t = PointTemplate::new(img, (25.0, 25.0), &LkParams::default());
        assert_eq!(track(&t, img, None).status, Err(LkFailure::Textureless));
    }
}
