//! Grey Gaussian pyramids, computed lazily tile by tile where they are read,
//! with OpenCV's arithmetic so that optical flow matches it to a few
//! thousandths of a pixel.
//!
//! OpenCV builds whole pyramids; a node reads them only around a few dozen
//! landmarks. A [`Pyramid`] keeps one buffer per level, reused from frame to
//! frame, and fills a [`TILE`]-square tile of a level the first time a frame
//! reads it (grey conversion at level 0, `pyrDown` above it, each from the
//! tiles of the level below that it needs). Values are those of OpenCV's
//! `pyrDown` (5×5 kernel [1 4 6 4 1]²/256, rounded to 8 bits at every level,
//! borders reflected as `BORDER_REFLECT_101`); level sizes are
//! `((w + 1) / 2, (h + 1) / 2)`. Every level has a border of `pad` pixels
//! (reflected) around it, where windows at the image's edge read. No frame
//! allocates: a new frame only advances the stamp that marks tiles current.

use crate::image::{grey_of, Gray, Rgb};

/// Side of a lazily computed tile, level pixels. At 8 a frame of `t07`
/// camera 4 (72 landmarks) converts 147 k level-0 pixels; at 16, 572 k.
pub const TILE: usize = 8;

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

/// The range of in-level indices that the reflected indices of `[a, b]` hit.
fn reflected_span(a: i64, b: i64, n: usize) -> (usize, usize) {
    if a >= 0 && b < n as i64 {
        return (a as usize, b as usize);
    }
    let (mut lo, mut hi) = (usize::MAX, 0);
    for i in a..=b {
        let r = reflect101(i, n);
        lo = lo.min(r);
        hi = hi.max(r);
    }
    (lo, hi)
}

/// The full-resolution image a pyramid is built from: grey as it is, or
/// RGB converted where it is read, as OpenCV's `cvtColor(RGB2GRAY)`.
#[derive(Debug, Clone, Copy)]
pub enum Source<'a> {
    Gray(Gray<'a>),
    Rgb(Rgb<'a>),
}

impl<'a> From<Gray<'a>> for Source<'a> {
    fn from(g: Gray<'a>) -> Self {
        Source::Gray(g)
    }
}

impl<'a> From<Rgb<'a>> for Source<'a> {
    fn from(g: Rgb<'a>) -> Self {
        Source::Rgb(g)
    }
}

impl<'a> From<&Rgb<'a>> for Source<'a> {
    fn from(g: &Rgb<'a>) -> Self {
        Source::Rgb(*g)
    }
}

impl Source<'_> {
    pub fn width(&self) -> usize {
        match self {
            Source::Gray(g) => g.width,
            Source::Rgb(c) => c.width,
        }
    }

    pub fn height(&self) -> usize {
        match self {
            Source::Gray(g) => g.height,
            Source::Rgb(c) => c.height,
        }
    }

    /// Grey level of pixel `(x, y)` (in the image).
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> u8 {
        match self {
            Source::Gray(g) => g.data[y * g.width + x],
            Source::Rgb(c) => grey_of(&c.data[(y * c.width + x) * 3..][..3]),
        }
    }

    /// The `N × N` grey levels from pixel `(x, y)` (all in the image).
    #[inline]
    pub fn block<const N: usize>(&self, x: usize, y: usize) -> [[u8; N]; N] {
        let mut out = [[0; N]; N];
        for (j, row) in out.iter_mut().enumerate() {
            self.row_into(y + j, x, row);
        }
        out
    }

    /// Grey levels of row `y` from column `x0` into `out`.
    #[inline]
    fn row_into(&self, y: usize, x0: usize, out: &mut [u8]) {
        match self {
            Source::Gray(g) => {
                let s = y * g.width + x0;
                out.copy_from_slice(&g.data[s..s + out.len()]);
            }
            Source::Rgb(c) => {
                let s = (y * c.width + x0) * 3;
                let row = &c.data[s..s + 3 * out.len()];
                for (o, p) in out.iter_mut().zip(row.chunks_exact(3)) {
                    *o = grey_of(p);
                }
            }
        }
    }
}

/// A read-only view of a level: pixel `(x, y)` in level coordinates.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    pix: &'a [u8],
    stride: i64,
    origin: i64,
}

impl View<'_> {
    #[inline]
    pub fn at(&self, x: i64, y: i64) -> u8 {
        self.pix[(self.origin + y * self.stride + x) as usize]
    }
}

/// Something Lucas–Kanade can read pyramid levels from.
pub trait Levels {
    /// Size of level `level` (pixels inside the image).
    fn level_size(&self, level: usize) -> (usize, usize);
    /// A view in which pixels `[x0, x1] × [y0, y1]` (inclusive) of level
    /// `level` can be read, or `None` where they are not available (too far
    /// outside the image, or outside a [`Patch`]).
    fn view(&mut self, level: usize, x0: i64, y0: i64, x1: i64, y1: i64) -> Option<View<'_>>;
}

#[derive(Debug, Clone)]
struct Level {
    w: usize,
    h: usize,
    /// `w + 2·pad`.
    stride: usize,
    /// `(h + 2·pad) × stride` pixels; pixel `(x, y)` at `(y + pad)·stride + x + pad`.
    buf: Vec<u8>,
    tiles_x: usize,
    /// The frame stamp each tile was last computed for.
    stamp: Vec<u32>,
}

/// A pyramid's buffers, reused from frame to frame ([`Pyramid::frame`]).
#[derive(Debug, Clone)]
pub struct Pyramid {
    max_level: usize,
    pad: usize,
    width: usize,
    height: usize,
    levels: Vec<Level>,
    stamp: u32,
}

impl Pyramid {
    /// Levels `0..=max_level`, each with a reflected border of `pad`
    /// pixels (at least 2, which `pyrDown` reads).
    pub fn new(max_level: usize, pad: usize) -> Self {
        Self {
            max_level,
            pad: pad.max(2),
            width: 0,
            height: 0,
            levels: Vec::new(),
            stamp: 0,
        }
    }

    pub fn max_level(&self) -> usize {
        self.max_level
    }

    /// Starts a new frame: every tile is stale until read. Buffers are
    /// allocated again only when the image size changes.
    pub fn frame<'a>(&'a mut self, src: Source<'a>) -> FramePyramid<'a> {
        let (w, h) = (src.width(), src.height());
        if (w, h) != (self.width, self.height) || self.levels.is_empty() {
            self.width = w;
            self.height = h;
            self.levels = (0..=self.max_level)
                .map(|l| {
                    let (lw, lh) = level_size(w, h, l);
                    let stride = lw + 2 * self.pad;
                    let tiles_x = lw.div_ceil(TILE);
                    Level {
                        w: lw,
                        h: lh,
                        stride,
                        buf: vec![0; (lh + 2 * self.pad) * stride],
                        tiles_x,
                        stamp: vec![0; tiles_x * lh.div_ceil(TILE)],
                    }
                })
                .collect();
            self.stamp = 0;
        }
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            for l in &mut self.levels {
                l.stamp.fill(0);
            }
            self.stamp = 1;
        }
        FramePyramid { pyr: self, src }
    }
}

/// A [`Pyramid`] bound to one frame's image.
#[derive(Debug)]
pub struct FramePyramid<'a> {
    pyr: &'a mut Pyramid,
    src: Source<'a>,
}

impl FramePyramid<'_> {
    pub fn source(&self) -> Source<'_> {
        self.src
    }

    pub fn max_level(&self) -> usize {
        self.pyr.max_level
    }

    /// Makes pixels `[x0, x1] × [y0, y1]` of level `level` current; false
    /// when the region reaches further outside the level than its border.
    fn ensure(&mut self, level: usize, x0: i64, y0: i64, x1: i64, y1: i64) -> bool {
        let pad = self.pyr.pad as i64;
        let Some(lv) = self.pyr.levels.get(level) else {
            return false;
        };
        let (w, h) = (lv.w, lv.h);
        if x0 > x1 || y0 > y1 || x0 < -pad || y0 < -pad || x1 >= w as i64 + pad {
            return false;
        }
        if y1 >= h as i64 + pad {
            return false;
        }
        let (cx0, cx1) = reflected_span(x0, x1, w);
        let (cy0, cy1) = reflected_span(y0, y1, h);
        let stamp = self.pyr.stamp;
        for ty in cy0 / TILE..=cy1 / TILE {
            for tx in cx0 / TILE..=cx1 / TILE {
                let k = ty * self.pyr.levels[level].tiles_x + tx;
                if self.pyr.levels[level].stamp[k] != stamp {
                    self.compute_tile(level, tx, ty);
                    self.pyr.levels[level].stamp[k] = stamp;
                }
            }
        }
        if x0 < 0 || y0 < 0 || x1 >= w as i64 || y1 >= h as i64 {
            let lv = &mut self.pyr.levels[level];
            let (stride, p) = (lv.stride as i64, pad);
            for y in y0..=y1 {
                let inside_row = y >= 0 && y < h as i64;
                for x in x0..=x1 {
                    if inside_row && x >= 0 && x < w as i64 {
                        continue;
                    }
                    let (rx, ry) = (reflect101(x, w) as i64, reflect101(y, h) as i64);
                    let v = lv.buf[((ry + p) * stride + rx + p) as usize];
                    lv.buf[((y + p) * stride + x + p) as usize] = v;
                }
            }
        }
        true
    }

    /// Fills tile `(tx, ty)` of `level`.
    fn compute_tile(&mut self, level: usize, tx: usize, ty: usize) {
        let pad = self.pyr.pad;
        let lv = &self.pyr.levels[level];
        let (x0, y0) = (tx * TILE, ty * TILE);
        let (x1, y1) = (((tx + 1) * TILE).min(lv.w), ((ty + 1) * TILE).min(lv.h));
        let n = x1 - x0;
        if level == 0 {
            let lv = &mut self.pyr.levels[0];
            for y in y0..y1 {
                let s = (y + pad) * lv.stride + x0 + pad;
                self.src.row_into(y, x0, &mut lv.buf[s..s + n]);
            }
            return;
        }
        // The rows and columns of the level below that pyrDown reads.
        let ok = self.ensure(
            level - 1,
            2 * x0 as i64 - 2,
            2 * y0 as i64 - 2,
            2 * x1 as i64,
            2 * y1 as i64,
        );
        debug_assert!(ok, "a level's border covers the pyrDown of the level above");
        let (below, above) = self.pyr.levels.split_at_mut(level);
        let (src, dst) = (&below[level - 1], &mut above[0]);
        // Horizontal pass on the 2·rows + 3 source rows, at even columns.
        let rows = 2 * (y1 - y0) + 3;
        let mut hsum = [0u16; (2 * TILE + 3) * TILE];
        for r in 0..rows {
            // Source row 2·y0 − 2 + r, at its padded index.
            let row = &src.buf[(2 * y0 + r + pad - 2) * src.stride..][..src.stride];
            let out = &mut hsum[r * TILE..r * TILE + n];
            for (i, o) in out.iter_mut().enumerate() {
                let c = 2 * (x0 + i) + pad - 2;
                let p = &row[c..c + 5];
                *o = u16::from(p[0])
                    + 4 * u16::from(p[1])
                    + 6 * u16::from(p[2])
                    + 4 * u16::from(p[3])
                    + u16::from(p[4]);
            }
        }
        for y in y0..y1 {
            let r = 2 * (y - y0);
            let out = &mut dst.buf[(y + pad) * dst.stride + x0 + pad..][..n];
            for (i, o) in out.iter_mut().enumerate() {
                let s = u32::from(hsum[r * TILE + i])
                    + 4 * u32::from(hsum[(r + 1) * TILE + i])
                    + 6 * u32::from(hsum[(r + 2) * TILE + i])
                    + 4 * u32::from(hsum[(r + 3) * TILE + i])
                    + u32::from(hsum[(r + 4) * TILE + i]);
                *o = ((s + 128) >> 8) as u8;
            }
        }
    }
}

impl Levels for FramePyramid<'_> {
    fn level_size(&self, level: usize) -> (usize, usize) {
        level_size(self.pyr.width, self.pyr.height, level)
    }

    fn view(&mut self, level: usize, x0: i64, y0: i64, x1: i64, y1: i64) -> Option<View<'_>> {
        if !self.ensure(level, x0, y0, x1, y1) {
            return None;
        }
        let pad = self.pyr.pad as i64;
        let lv = &self.pyr.levels[level];
        Some(View {
            pix: &lv.buf,
            stride: lv.stride as i64,
            origin: pad * lv.stride as i64 + pad,
        })
    }
}

/// A window of one level, owned.
#[derive(Debug, Clone, PartialEq)]
struct PatchLevel {
    x0: i64,
    y0: i64,
    w: usize,
    h: usize,
    pix: Vec<u8>,
}

/// Windows of every level of one frame around one point, kept after the
/// frame is gone: the backward check of a landmark tracks into the frame
/// its template was cut from, near the template's pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Patch {
    width: usize,
    height: usize,
    levels: Vec<PatchLevel>,
}

impl Patch {
    /// Cuts the pixels of every level `l` within `radius` (level pixels,
    /// in each direction) of `point / 2^l` out of `frame`.
    pub fn cut(frame: &mut FramePyramid<'_>, point: (f32, f32), radius: i64) -> Self {
        let (width, height) = (frame.pyr.width, frame.pyr.height);
        let pad = frame.pyr.pad as i64;
        let levels = (0..=frame.pyr.max_level)
            .map(|l| {
                let (lw, lh) = level_size(width, height, l);
                let s = 1.0 / (1u32 << l) as f32;
                let (cx, cy) = ((point.0 * s).floor() as i64, (point.1 * s).floor() as i64);
                // Clipped to the level and its border.
                let x0 = (cx - radius).clamp(-pad, lw as i64 + pad - 1);
                let x1 = (cx + radius).clamp(-pad, lw as i64 + pad - 1);
                let y0 = (cy - radius).clamp(-pad, lh as i64 + pad - 1);
                let y1 = (cy + radius).clamp(-pad, lh as i64 + pad - 1);
                let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
                let mut pix = Vec::with_capacity(w * h);
                if let Some(v) = frame.view(l, x0, y0, x1, y1) {
                    for y in y0..=y1 {
                        pix.extend((x0..=x1).map(|x| v.at(x, y)));
                    }
                }
                PatchLevel { x0, y0, w, h, pix }
            })
            .collect();
        Self {
            width,
            height,
            levels,
        }
    }
}

impl Levels for Patch {
    fn level_size(&self, level: usize) -> (usize, usize) {
        level_size(self.width, self.height, level)
    }

    fn view(&mut self, level: usize, x0: i64, y0: i64, x1: i64, y1: i64) -> Option<View<'_>> {
        let l = self.levels.get(level)?;
        let inside = x0 >= l.x0
            && y0 >= l.y0
            && x1 < l.x0 + l.w as i64
            && y1 < l.y0 + l.h as i64
            && l.pix.len() == l.w * l.h;
        inside.then(|| View {
            pix: &l.pix,
            stride: l.w as i64,
            origin: -(l.y0 * l.w as i64 + l.x0),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Whole levels computed the plain way: every pixel of level L from the
    /// reflected pixels of level L − 1.
    fn reference(w: usize, h: usize, data: &[u8], levels: usize) -> Vec<(usize, usize, Vec<u8>)> {
        const K: [u32; 5] = [1, 4, 6, 4, 1];
        let mut out = vec![(w, h, data.to_vec())];
        for _ in 0..levels {
            let (pw, ph, prev) = out.last().expect("level").clone();
            let (lw, lh) = (pw.div_ceil(2), ph.div_ceil(2));
            let mut cur = Vec::with_capacity(lw * lh);
            for y in 0..lh as i64 {
                for x in 0..lw as i64 {
                    let mut s = 0;
                    for (j, kj) in K.iter().enumerate() {
                        for (i, ki) in K.iter().enumerate() {
                            let sx = reflect101(2 * x - 2 + i as i64, pw);
                            let sy = reflect101(2 * y - 2 + j as i64, ph);
                            s += kj * ki * u32::from(prev[sy * pw + sx]);
                        }
                    }
                    cur.push(((s + 128) >> 8) as u8);
                }
            }
            out.push((lw, lh, cur));
        }
        out
    }

    fn noise(w: usize, h: usize, seed: usize) -> Vec<u8> {
        (0..w * h)
            .map(|i| ((i * 7919 + seed) % 251) as u8)
            .collect()
    }

    #[test]
    fn reflect101_matches_opencv() {
        let n = 5;
        let got: Vec<usize> = (-3..8).map(|i| reflect101(i, n)).collect();
        assert_eq!(got, vec![3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
    }

    #[test]
    fn lazy_tiles_equal_whole_levels_with_reflected_borders() {
        // Sizes that leave partial tiles and odd levels.
        for (w, h) in [(37, 23), (70, 41), (5, 3)] {
            let data = noise(w, h, w);
            let img = Gray::new(w, h, &data).unwrap();
            let want = reference(w, h, &data, 3);
            let mut pyr = Pyramid::new(3, 8);
            // Read in a scattered order, so that tiles are filled by
            // different paths (directly, or as the level above needs them).
            let mut f = pyr.frame(img.into());
            for (level, (lw, lh, pix)) in want.iter().enumerate().rev() {
                let (lw, lh) = (*lw as i64, *lh as i64);
                let v = f
                    .view(level, -8, -8, lw + 7, lh + 7)
                    .expect("within the border");
                for y in -8..lh + 8 {
                    for x in -8..lw + 8 {
                        let r = pix
                            [reflect101(y, lh as usize) * lw as usize + reflect101(x, lw as usize)];
                        assert_eq!(v.at(x, y), r, "{w}x{h} level {level} ({x},{y})");
                    }
                }
            }
            assert!(f.view(0, -9, 0, 0, 0).is_none(), "beyond the border");
        }
    }

    #[test]
    fn a_new_frame_recomputes_what_it_reads_and_rgb_reads_as_grey() {
        let (w, h) = (40, 30);
        let a = vec![40u8; w * h];
        let b = noise(w, h, 2);
        let rgb: Vec<u8> = b.iter().flat_map(|&g| [g, g, g]).collect();
        let mut pyr = Pyramid::new(2, 4);
        let va = pyr
            .frame(Gray::new(w, h, &a).unwrap().into())
            .view(2, 0, 0, 9, 7)
            .map(|v| v.at(3, 3));
        let want = reference(w, h, &b, 2);
        let mut f = pyr.frame(Rgb::new(w, h, &rgb).unwrap().into());
        let v = f.view(2, 0, 0, 9, 7).expect("level 2");
        assert_eq!(v.at(3, 3), want[2].2[3 * 10 + 3]);
        assert_eq!(va, Some(40));
        assert_ne!(v.at(3, 3), 40);
        // A grey RGB pixel converts to its own level.
        assert!((0..w).all(|x| f.source().at(x, 5) == b[5 * w + x]));
    }

    #[test]
    fn pyr_down_of_a_constant_is_the_constant() {
        let data = vec![77u8; 40 * 30];
        let img = Gray::new(40, 30, &data).unwrap();
        let mut pyr = Pyramid::new(2, 8);
        let mut f = pyr.frame(img.into());
        let v = f.view(2, -2, -2, 11, 9).unwrap();
        assert!((-2..10).all(|y| (-2..12).all(|x| v.at(x, y) == 77)));
    }

    #[test]
    fn a_patch_keeps_its_frames_pixels_near_the_point_only() {
        let (w, h) = (64, 48);
        let data = noise(w, h, 3);
        let want = reference(w, h, &data, 2);
        let mut pyr = Pyramid::new(2, 8);
        let mut patch = Patch::cut(
            &mut pyr.frame(Gray::new(w, h, &data).unwrap().into()),
            (20.0, 30.0),
            6,
        );
        // Another frame in the pyramid does not change the patch.
        let other = noise(w, h, 4);
        let _ = pyr
            .frame(Gray::new(w, h, &other).unwrap().into())
            .view(0, 0, 0, 63, 47);
        let v = patch.view(1, 8, 13, 12, 17).expect("near the point");
        assert_eq!(v.at(10, 15), want[1].2[15 * 32 + 10]);
        assert!(patch.view(0, 0, 0, 5, 5).is_none(), "far from the point");
    }
}
