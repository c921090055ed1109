//! The image types every stage shares: pixel views ([`Rgb`], [`Gray`]),
//! boxes and regions in edge pixel coordinates ([`BoxXyxy`], [`Region`],
//! [`greedy_nms`]), instance masks ([`Mask`]). Capture, detection, tracking
//! and the tire stage import them from here.

mod boxes;
mod mask;
mod pixels;

pub use boxes::{greedy_nms, BoxXyxy, Region};
pub use mask::Mask;
pub use pixels::{grey_of, rgb_to_gray, Gray, Rgb};
