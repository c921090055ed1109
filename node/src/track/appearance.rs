//! Appearance descriptors for Deep SORT's association.
//!
//! The tracker compares unit-length feature vectors by cosine distance.
//! [`Embedder`] is the plug: [`ColourHistogram`] needs no model and is the
//! default; a re-identification network can implement the same trait.

use crate::image::{BoxXyxy, Rgb};

/// Turns detection boxes of an image into unit-length feature vectors.
pub trait Embedder {
    /// One feature per box, each of unit length (or empty when the box
    /// holds no pixel).
    fn embed(&mut self, img: &Rgb<'_>, boxes: &[BoxXyxy]) -> Vec<Vec<f32>>;
}

/// A joint RGB histogram of the box's central part (`bins³` cells, every
/// `stride`-th pixel of every `stride`-th row), its
/// square root taken so that the cosine of two descriptors is the
/// Bhattacharyya coefficient of the histograms: 0 for identical colours,
/// towards 1 for disjoint ones. The centre (`inner` of the box's width and
/// height) leaves out the road at the box's corners.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColourHistogram {
    pub bins: usize,
    pub inner: f32,
    pub stride: usize,
}

impl Default for ColourHistogram {
    fn default() -> Self {
        Self {
            bins: 4,
            inner: 0.8,
            stride: 2,
        }
    }
}

impl ColourHistogram {
    fn one(&self, img: &Rgb<'_>, b: &BoxXyxy) -> Vec<f32> {
        let bins = self.bins.clamp(1, 16);
        let (cx, cy) = ((b.x1 + b.x2) / 2.0, (b.y1 + b.y2) / 2.0);
        let (hw, hh) = (
            (b.x2 - b.x1) * self.inner / 2.0,
            (b.y2 - b.y1) * self.inner / 2.0,
        );
        let clip = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
        let (x0, x1) = (clip(cx - hw, img.width), clip(cx + hw, img.width));
        let (y0, y1) = (clip(cy - hh, img.height), clip(cy + hh, img.height));
        let mut h = vec![0f32; bins * bins * bins];
        let cell = |c: u8| usize::from(c) * bins / 256;
        let mut n = 0usize;
        let stride = self.stride.max(1);
        for y in (y0..y1).step_by(stride) {
            let row = &img.data[(y * img.width + x0) * 3..(y * img.width + x1) * 3];
            for px in row.chunks_exact(3).step_by(stride) {
                h[(cell(px[0]) * bins + cell(px[1])) * bins + cell(px[2])] += 1.0;
                n += 1;
            }
        }
        if n == 0 {
            return Vec::new();
        }
        h.iter_mut().for_each(|v| *v = (*v / n as f32).sqrt());
        h
    }
}

impl Embedder for ColourHistogram {
    fn embed(&mut self, img: &Rgb<'_>, boxes: &[BoxXyxy]) -> Vec<Vec<f32>> {
        boxes.iter().map(|b| self.one(img, b)).collect()
    }
}

/// Cosine distance `1 − a·b` of unit vectors (2 when either is empty).
pub fn cosine_distance(a: &[f32], b: &[f32]) -> f32 {
    if a.is_empty() || a.len() != b.len() {
        return 2.0;
    }
    1.0 - a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_colours_are_close_and_other_colours_far() {
        // Left half red, right half blue, 40×20.
        let mut data = vec![0u8; 40 * 20 * 3];
        for y in 0..20 {
            for x in 0..40 {
                let p = (y * 40 + x) * 3;
                if x < 20 {
                    data[p] = 220;
                } else {
                    data[p + 2] = 220;
                }
            }
        }
        let img = Rgb::new(40, 20, &data).unwrap();
        let bx = |x1: f32, x2: f32| BoxXyxy {
            x1,
            y1: 0.0,
            x2,
            y2: 20.0,
        };
        let f =
            ColourHistogram::default().embed(&img, &[bx(0.0, 18.0), bx(2.0, 19.0), bx(21.0, 40.0)]);
        let norm: f32 = f[0].iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-5);
        assert!(cosine_distance(&f[0], &f[1]) < 1e-5);
        assert!(cosine_distance(&f[0], &f[2]) > 0.99);
        assert_eq!(cosine_distance(&f[0], &[]), 2.0);
        let outside = ColourHistogram::default().embed(
            &img,
            &[BoxXyxy {
                x1: 50.0,
                y1: 0.0,
                x2: 60.0,
                y2: 10.0,
            }],
        );
        assert!(outside[0].is_empty());
    }
}
