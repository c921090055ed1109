//! An instance mask over a region of an image.

use super::Region;

/// A decoded instance mask: the probability that each pixel of `region`
/// (whole image pixels, the detection's box) belongs to the instance;
/// 0 outside the box.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    pub region: Region,
    /// Row-major, `region.width × region.height`.
    pub prob: Vec<f32>,
}

impl Mask {
    /// Probability at image pixel `(x, y)` (0 outside the region).
    pub fn at(&self, x: usize, y: usize) -> f32 {
        let r = &self.region;
        if x < r.x || y < r.y || x >= r.x + r.width || y >= r.y + r.height {
            return 0.0;
        }
        self.prob[(y - r.y) * r.width + (x - r.x)]
    }
}
