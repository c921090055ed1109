//! Borrowed views of a frame's pixels: RGB as captured, grey for landmark
//! tracking and the motion test.

/// An RGB image (interleaved, row-major, 3 bytes per pixel).
#[derive(Debug, Clone, Copy)]
pub struct Rgb<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

impl<'a> Rgb<'a> {
    pub fn new(width: usize, height: usize, data: &'a [u8]) -> Option<Self> {
        (width > 0 && height > 0 && data.len() == width * height * 3).then_some(Self {
            width,
            height,
            data,
        })
    }

    /// Grey level of pixel `(x, y)`, with the BT.601 weights of
    /// [`rgb_to_gray`] (unrounded).
    pub fn grey(&self, x: usize, y: usize) -> f32 {
        let p = &self.data[(y * self.width + x) * 3..][..3];
        0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])
    }
}

/// A borrowed 8-bit grey image.
#[derive(Debug, Clone, Copy)]
pub struct Gray<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

impl<'a> Gray<'a> {
    /// `None` if `data` is not `width × height` bytes or the image is empty.
    pub fn new(width: usize, height: usize, data: &'a [u8]) -> Option<Self> {
        (width > 0 && height > 0 && data.len() == width * height).then_some(Self {
            width,
            height,
            data,
        })
    }
}

/// The grey level of one RGB pixel (`p[..3]`) as OpenCV's
/// `cvtColor(RGB2GRAY)` computes it for 8 bits:
/// `(R·4899 + G·9617 + B·1868 + 2¹³) >> 14`.
#[inline]
pub fn grey_of(p: &[u8]) -> u8 {
    ((u32::from(p[0]) * 4899 + u32::from(p[1]) * 9617 + u32::from(p[2]) * 1868 + (1 << 13)) >> 14)
        as u8
}

/// Converts interleaved RGB to grey with [`grey_of`].
pub fn rgb_to_gray(rgb: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.extend(rgb.chunks_exact(3).map(grey_of));
}
