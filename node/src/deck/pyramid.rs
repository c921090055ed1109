//! Grey images, Gaussian pyramid windows and Scharr derivatives, with
//! OpenCV's arithmetic so that optical flow matches it to a few thousandths
//! of a pixel.
//!
//! OpenCV builds whole pyramids; a node needs them only around a few
//! landmarks, so [`level_window`] computes any window of any level from the
//! full-resolution image, visiting only the pixels it depends on. The values
//! are those of OpenCV's `pyrDown` (5×5 kernel [1 4 6 4 1]²/256, rounded to
//! 8 bits at every level, borders reflected as `BORDER_REFLECT_101`), and
//! level sizes are `((w + 1) / 2, (h + 1) / 2)`.

use crate::image::Gray;

/// OpenCV's `BORDER_REFLECT_101`: `-1 → 1`, `n → n - 2`.
#[inline]
pub fn reflect101(i: i64, n: usize) -> usize {
    let n = n as i64;
    if n == 1 {
        return 0;
    }
    let mut i = i;
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

/// Size of pyramid level `level` of a `w × h` image.
pub fn level_size(w: usize, h: usize, level: usize) -> (usize, usize) {
    let (mut w, mut h) = (w, h);
    for _ in 0..level {
        w = w.div_ceil(2);
        h = h.div_ceil(2);
    }
    (w, h)
}

/// A window of one pyramid level: pixels `[x0, x0 + w) × [y0, y0 + h)` in
/// level coordinates (they may reach outside the level; those read as the
/// reflected border, as in OpenCV's padded pyramids).
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub x0: i64,
    pub y0: i64,
    pub w: usize,
    pub h: usize,
    pub pix: Vec<u8>,
}

impl Window {
    #[inline]
    pub fn at(&self, x: i64, y: i64) -> u8 {
        self.pix[(y - self.y0) as usize * self.w + (x - self.x0) as usize]
    }

    pub fn contains(&self, x: i64, y: i64) -> bool {
        x >= self.x0 && y >= self.y0 && x < self.x0 + self.w as i64 && y < self.y0 + self.h as i64
    }
}

/// The range of in-image indices that the reflected indices of `[a, b]` hit.
fn reflected_span(a: i64, b: i64, n: usize) -> (usize, usize) {
    let (mut lo, mut hi) = (usize::MAX, 0);
    for i in a..=b {
        let r = reflect101(i, n);
        lo = lo.min(r);
        hi = hi.max(r);
    }
    (lo, hi)
}

/// Computes a window of pyramid level `level` of `img`.
pub fn level_window(img: Gray<'_>, level: usize, x0: i64, y0: i64, w: usize, h: usize) -> Window {
    let (lw, lh) = level_size(img.width, img.height, level);
    let (cx0, cx1) = reflected_span(x0, x0 + w as i64 - 1, lw);
    let (cy0, cy1) = reflected_span(y0, y0 + h as i64 - 1, lh);
    // The in-level block [cx0, cx1] × [cy0, cy1] that every requested pixel
    // reflects into.
    let (bw, bh) = (cx1 - cx0 + 1, cy1 - cy0 + 1);
    let block: Vec<u8> = if level == 0 {
        let mut b = Vec::with_capacity(bw * bh);
        for y in cy0..=cy1 {
            b.extend_from_slice(&img.data[y * img.width + cx0..=y * img.width + cx1]);
        }
        b
    } else {
        let sx0 = 2 * cx0 as i64 - 2;
        let sy0 = 2 * cy0 as i64 - 2;
        let src = level_window(img, level - 1, sx0, sy0, 2 * bw + 3, 2 * bh + 3);
        pyr_down_block(&src, cx0, cy0, bw, bh)
    };
    let mut pix = Vec::with_capacity(w * h);
    for y in y0..y0 + h as i64 {
        let by = reflect101(y, lh) - cy0;
        for x in x0..x0 + w as i64 {
            let bx = reflect101(x, lw) - cx0;
            pix.push(block[by * bw + bx]);
        }
    }
    Window { x0, y0, w, h, pix }
}

/// `pyrDown` of the source window (level L−1, already border-reflected)
/// into level-L pixels `[cx0, cx0 + bw) × [cy0, cy0 + bh)`.
fn pyr_down_block(src: &Window, cx0: usize, cy0: usize, bw: usize, bh: usize) -> Vec<u8> {
    const K: [u32; 5] = [1, 4, 6, 4, 1];
    // Horizontal pass on every source row at the even columns.
    let mut rows = vec![0u32; src.h * bw];
    for sy in 0..src.h {
        let row = &src.pix[sy * src.w..(sy + 1) * src.w];
        for bx in 0..bw {
            // Source column of level-L x = cx0 + bx is 2x, i.e. index 2x - sx0.
            let c = 2 * (cx0 + bx) as i64 - src.x0;
            let mut s = 0;
            for (k, &kv) in K.iter().enumerate() {
                s += kv * u32::from(row[(c - 2 + k as i64) as usize]);
            }
            rows[sy * bw + bx] = s;
        }
    }
    let mut out = Vec::with_capacity(bw * bh);
    for by in 0..bh {
        let r = 2 * (cy0 + by) as i64 - src.y0;
        for bx in 0..bw {
            let mut s = 0;
            for (k, &kv) in K.iter().enumerate() {
                s += kv * rows[(r - 2 + k as i64) as usize * bw + bx];
            }
            out.push(((s + 128) >> 8) as u8);
        }
    }
    out
}

/// Scharr derivatives of a level window, OpenCV's `calcSharrDeriv` (raw
/// sums, 32× the derivative in grey levels per pixel), zero outside the
/// level as OpenCV's constant-bordered derivative images are.
#[derive(Debug, Clone, PartialEq)]
pub struct Deriv {
    pub x0: i64,
    pub y0: i64,
    pub w: usize,
    pub h: usize,
    pub dx: Vec<i16>,
    pub dy: Vec<i16>,
}

impl Deriv {
    #[inline]
    pub fn at(&self, x: i64, y: i64) -> (i16, i16) {
        let i = (y - self.y0) as usize * self.w + (x - self.x0) as usize;
        (self.dx[i], self.dy[i])
    }
}

/// Derivatives over `[x0, x0 + w) × [y0, y0 + h)` of level `level`.
pub fn level_deriv(img: Gray<'_>, level: usize, x0: i64, y0: i64, w: usize, h: usize) -> Deriv {
    let (lw, lh) = level_size(img.width, img.height, level);
    // One pixel of context around; outside the level it reads reflected,
    // which is calcSharrDeriv's border rule.
    let win = level_window(img, level, x0 - 1, y0 - 1, w + 2, h + 2);
    let p = |x: i64, y: i64| i32::from(win.at(x, y));
    let mut dx = Vec::with_capacity(w * h);
    let mut dy = Vec::with_capacity(w * h);
    for y in y0..y0 + h as i64 {
        for x in x0..x0 + w as i64 {
            if x < 0 || y < 0 || x >= lw as i64 || y >= lh as i64 {
                dx.push(0);
                dy.push(0);
                continue;
            }
            let t0 = |xx: i64| (p(xx, y - 1) + p(xx, y + 1)) * 3 + p(xx, y) * 10;
            let t1 = |xx: i64| p(xx, y + 1) - p(xx, y - 1);
            dx.push((t0(x + 1) - t0(x - 1)) as i16);
            dy.push(((t1(x - 1) + t1(x + 1)) * 3 + t1(x) * 10) as i16);
        }
    }
    Deriv {
        x0,
        y0,
        w,
        h,
        dx,
        dy,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        let n = 5;
        let got: Vec<usize> = (-3..8).map(|i| reflect101(i, n)).collect();
        assert_eq!(got, vec![3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
    }

    #[test]
    fn windows_agree_with_whole_levels() {
        let (w, h) = (37, 23);
        let data: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        let img = Gray::new(w, h, &data).unwrap();
        for level in 0..3 {
            let (lw, lh) = level_size(w, h, level);
            let full = level_window(img, level, -3, -3, lw + 6, lh + 6);
            let part = level_window(img, level, 2, 1, 4, 5);
            for y in 1..6 {
                for x in 2..6 {
                    assert_eq!(part.at(x, y), full.at(x, y), "level {level} ({x},{y})");
                }
            }
            // Out-of-level pixels reflect.
            assert_eq!(full.at(-1, 0), full.at(1, 0));
            assert_eq!(full.at(lw as i64, 2), full.at(lw as i64 - 2, 2));
        }
    }

    #[test]
    fn pyr_down_of_a_constant_is_the_constant() {
        let data = vec![77u8; 40 * 30];
        let img = Gray::new(40, 30, &data).unwrap();
        let win = level_window(img, 2, 0, 0, 10, 8);
        assert!(win.pix.iter().all(|&v| v == 77));
        let d = level_deriv(img, 1, 0, 0, 20, 15);
        assert!(d.dx.iter().chain(&d.dy).all(|&v| v == 0));
    }

    #[test]
    fn scharr_of_a_ramp_is_32_times_its_slope() {
        let (w, h) = (20, 12);
        let data: Vec<u8> = (0..w * h)
            .map(|i| ((i % w) * 3 + (i / w) * 5) as u8)
            .collect();
        let img = Gray::new(w, h, &data).unwrap();
        let d = level_deriv(img, 0, 5, 4, 3, 3);
        assert!(d.dx.iter().all(|&v| v == 96), "{:?}", d.dx);
        assert!(d.dy.iter().all(|&v| v == 160), "{:?}", d.dy);
    }
}
