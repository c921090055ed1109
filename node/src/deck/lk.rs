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
//! tracking drift-free. Images are read through [`Levels`]: a frame's
//! lazily built [`super::pyramid::Pyramid`], or a [`super::pyramid::Patch`]
//! kept from an earlier frame.

use super::pyramid::Levels;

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

impl LkParams {
    /// The border a pyramid needs around each level for these windows:
    /// a window may start `win` pixels outside the level, and its
    /// derivatives read one pixel further.
    pub fn pad(&self) -> usize {
        self.win + 2
    }
}

const W_BITS: i32 = 14;
const W_BITS1: i32 = 14;
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

#[inline]
fn descale(x: i64, n: i32) -> i64 {
    (x + (1 << (n - 1))) >> n
}

/// `x` rounded half to even, for `0 ≤ x < 2²²`: adding 2²³ leaves no
/// fraction bits, so the addition rounds as the FPU does (to nearest, ties
/// to even), without a library call where the target has no rounding
/// instruction.
#[inline]
fn round_even(x: f32) -> i64 {
    const M: f32 = 8_388_608.0;
    ((x + M) - M) as i64
}

/// `⌊x⌋` for the pixel coordinates LK handles (|x| < 2³¹).
#[inline]
fn floor(x: f32) -> i64 {
    let t = x as i64;
    t - i64::from(x < t as f32)
}

/// 14-bit bilinear weights of fractional offsets `(a, b)`, as OpenCV.
#[inline]
fn weights(a: f32, b: f32) -> [i64; 4] {
    let s = (1 << W_BITS) as f32;
    let w00 = round_even((1.0 - a) * (1.0 - b) * s);
    let w01 = round_even(a * (1.0 - b) * s);
    let w10 = round_even((1.0 - a) * b * s);
    [w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10]
}

/// The source side of one point at one level.
#[derive(Debug, Clone, PartialEq, Default)]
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
    /// Window intensities ×32 and Scharr derivatives, bilinearly sampled
    /// at the point (`win²` each, row-major); empty when out of the image.
    ival: Vec<i32>,
    ix: Vec<i32>,
    iy: Vec<i32>,
    /// Scratch: raw derivatives over the `(win + 1)²` pixels sampled.
    dx: Vec<i32>,
    dy: Vec<i32>,
}

impl LevelTemplate {
    /// Cuts this level's template of `point` (level pixels) from `img`.
    fn cut(&mut self, img: &mut impl Levels, level: usize, p: (f32, f32), params: &LkParams) {
        let n = params.win;
        let win = n as i64;
        let half = (n / 2) as f32;
        self.point = p;
        self.usable = false;
        (self.a11, self.a12, self.a22, self.d_inv, self.min_eig) = (0.0, 0.0, 0.0, 0.0, 0.0);
        self.ival.clear();
        self.ix.clear();
        self.iy.clear();
        let (lw, lh) = img.level_size(level);
        let (px, py) = (p.0 - half, p.1 - half);
        let (ix0, iy0) = (floor(px), floor(py));
        if ix0 < -win || ix0 >= lw as i64 || iy0 < -win || iy0 >= lh as i64 {
            return;
        }
        let Some(v) = img.view(level, ix0 - 1, iy0 - 1, ix0 + win + 1, iy0 + win + 1) else {
            return;
        };
        // OpenCV's calcSharrDeriv: raw sums (32× the derivative), zero
        // outside the level; neighbours outside it read reflected.
        let m = n + 1;
        self.dx.clear();
        self.dy.clear();
        for y in iy0..iy0 + m as i64 {
            for x in ix0..ix0 + m as i64 {
                if x < 0 || y < 0 || x >= lw as i64 || y >= lh as i64 {
                    self.dx.push(0);
                    self.dy.push(0);
                    continue;
                }
                let p = |xx: i64, yy: i64| i32::from(v.at(xx, yy));
                let t0 = |xx: i64| (p(xx, y - 1) + p(xx, y + 1)) * 3 + p(xx, y) * 10;
                let t1 = |xx: i64| p(xx, y + 1) - p(xx, y - 1);
                self.dx.push(t0(x + 1) - t0(x - 1));
                self.dy.push((t1(x - 1) + t1(x + 1)) * 3 + t1(x) * 10);
            }
        }
        let w = weights(px - ix0 as f32, py - iy0 as f32);
        let (mut a11, mut a12, mut a22) = (0f64, 0f64, 0f64);
        for y in 0..n {
            for x in 0..n {
                let (gx, gy) = (ix0 + x as i64, iy0 + y as i64);
                let pix = i64::from(v.at(gx, gy)) * w[0]
                    + i64::from(v.at(gx + 1, gy)) * w[1]
                    + i64::from(v.at(gx, gy + 1)) * w[2]
                    + i64::from(v.at(gx + 1, gy + 1)) * w[3];
                let k = y * m + x;
                let d = |a: &[i32]| {
                    i64::from(a[k]) * w[0]
                        + i64::from(a[k + 1]) * w[1]
                        + i64::from(a[k + m]) * w[2]
                        + i64::from(a[k + m + 1]) * w[3]
                };
                let ival = descale(pix, W_BITS1 - 5);
                let ixv = descale(d(&self.dx), W_BITS1);
                let iyv = descale(d(&self.dy), W_BITS1);
                self.ival.push(ival as i32);
                self.ix.push(ixv as i32);
                self.iy.push(iyv as i32);
                a11 += (ixv * ixv) as f64;
                a12 += (ixv * iyv) as f64;
                a22 += (iyv * iyv) as f64;
            }
        }
        self.a11 = a11 as f32 * FLT_SCALE;
        self.a12 = a12 as f32 * FLT_SCALE;
        self.a22 = a22 as f32 * FLT_SCALE;
        let d = self.a11 * self.a22 - self.a12 * self.a12;
        self.min_eig = (self.a22 + self.a11
            - ((self.a11 - self.a22).powi(2) + 4.0 * self.a12 * self.a12).sqrt())
            / (2 * n * n) as f32;
        self.usable = f64::from(self.min_eig) >= params.min_eig && d >= f32::EPSILON;
        self.d_inv = if self.usable { 1.0 / d } else { 0.0 };
    }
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
    pub fn new(img: &mut impl Levels, point: (f32, f32), params: &LkParams) -> Self {
        let mut t = Self {
            point,
            params: *params,
            levels: vec![LevelTemplate::default(); params.max_level + 1],
        };
        t.recut(img, point);
        t
    }

    /// Cuts this template again at `point` of `img`, reusing its buffers.
    pub fn recut(&mut self, img: &mut impl Levels, point: (f32, f32)) {
        self.point = point;
        for (level, lt) in self.levels.iter_mut().enumerate() {
            let scale = 1.0 / (1u32 << level) as f32;
            lt.cut(img, level, (point.0 * scale, point.1 * scale), &self.params);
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
    /// The window left the image (or the part of it that is available).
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

/// Bilinear samples (OpenCV's fixed point: intensity × 32, rounded) of the
/// `win × win` window at `(ix, iy)` + fraction, minus the template's,
/// handed to `f` in the template's order.
#[inline]
fn window_diffs(
    img: &mut impl Levels,
    level: usize,
    (ix, iy): (i64, i64),
    w: &[i64; 4],
    lt: &LevelTemplate,
    win: usize,
    mut f: impl FnMut(usize, i64),
) -> bool {
    let n = win as i64;
    let Some(v) = img.view(level, ix, iy, ix + n, iy + n) else {
        return false;
    };
    let mut k = 0;
    for y in iy..iy + n {
        for x in ix..ix + n {
            let s = i64::from(v.at(x, y)) * w[0]
                + i64::from(v.at(x + 1, y)) * w[1]
                + i64::from(v.at(x, y + 1)) * w[2]
                + i64::from(v.at(x + 1, y + 1)) * w[3];
            f(k, descale(s, W_BITS1 - 5) - i64::from(lt.ival[k]));
            k += 1;
        }
    }
    true
}

/// Tracks a template into `img`, starting from `guess` (OpenCV's
/// `OPTFLOW_USE_INITIAL_FLOW`) or from the template's own position.
pub fn track(t: &PointTemplate, img: &mut impl Levels, guess: Option<(f32, f32)>) -> LkResult {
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
        let (lw, lh) = img.level_size(level);
        let outside =
            |ix: i64, iy: i64| ix < -win || ix >= lw as i64 || iy < -win || iy >= lh as i64;
        let mut np = (next.0 - half, next.1 - half);
        let mut prev_delta = (0.0f32, 0.0f32);
        for j in 0..p.max_iter {
            let (ix, iy) = (floor(np.0), floor(np.1));
            let w = weights(np.0 - ix as f32, np.1 - iy as f32);
            let (mut b1, mut b2) = (0i64, 0i64);
            if outside(ix, iy)
                || !window_diffs(img, level, (ix, iy), &w, lt, p.win, |k, diff| {
                    b1 += diff * i64::from(lt.ix[k]);
                    b2 += diff * i64::from(lt.iy[k]);
                })
            {
                if level == 0 {
                    status = Err(LkFailure::OutOfImage);
                }
                break;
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
            let (ix, iy) = (floor(np.0), floor(np.1));
            let w = weights(np.0 - ix as f32, np.1 - iy as f32);
            let mut sum = 0.0f32;
            if outside(ix, iy)
                || !window_diffs(img, level, (ix, iy), &w, lt, p.win, |_, diff| {
                    sum += (diff as f32).abs();
                })
            {
                status = Err(LkFailure::OutOfImage);
            } else {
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
    use crate::deck::pyramid::Pyramid;
    use crate::image::Gray;

    fn pyramid(params: &LkParams) -> Pyramid {
        Pyramid::new(params.max_level, params.pad())
    }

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
        let (mut pa, mut pb) = (pyramid(&params), pyramid(&params));
        let t = PointTemplate::new(&mut pa.frame(ia.into()), (37.0, 30.0), &params);
        let r = track(&t, &mut pb.frame(ib.into()), None);
        assert!(r.status.is_ok());
        assert!(
            (r.point.0 - 40.3).abs() < 0.1 && (r.point.1 - 28.6).abs() < 0.1,
            "{:?}",
            r.point
        );
    }

    #[test]
    fn rounding_and_floor_match_the_library_functions() {
        for x in [
            0.0f32, 0.5, 1.5, 2.5, 16383.5, 16384.0, 7.499_999, 1234.5001,
        ] {
            assert_eq!(round_even(x), x.round_ties_even() as i64, "{x}");
        }
        for x in [-6.0f32, -5.5, -0.25, 0.0, 0.75, 3.0, 1279.999] {
            assert_eq!(floor(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn flat_windows_are_textureless() {
        let data = vec![100u8; 50 * 50];
        let img = Gray::new(50, 50, &data).unwrap();
        let params = LkParams::default();
        let mut p = pyramid(&params);
        let mut f = p.frame(img.into());
        let t = PointTemplate::new(&mut f, (25.0, 25.0), &params);
        assert_eq!(track(&t, &mut f, None).status, Err(LkFailure::Textureless));
    }
}
