//! Phase 1: where the deck plane is in every frame.
//!
//! Wind sways the camera, so the pixel→deck mapping is re-solved in every
//! frame from landmarks at known FE coordinates (thesis §4.1.1):
//!
//! - [`pyramid`]: Gaussian pyramid windows (OpenCV's `pyrDown`,
//!   computed only where needed) and Scharr derivatives.
//! - [`lk`]: pyramidal Lucas–Kanade for single points, following OpenCV's
//!   `calcOpticalFlowPyrLK` (window, levels, stop criteria, minimum
//!   eigenvalue test).
//! - [`undistort`]: Brown–Conrady undistortion of points (OpenCV's
//!   iteration).
//! - [`homography`]: exact 4-point solve (thesis Eq. 4.8,
//!   `getPerspectiveTransform`), normalised DLT with Gauss–Newton
//!   refinement, outlier rejection, and covariance.
//! - [`tracker`]: drift-free landmark tracking against each landmark's
//!   first-frame appearance, loss and re-acquisition.
//! - [`readout`]: under a rolling shutter, each pixel carried to the
//!   frame's time by the camera's turn since (the rate from the last two
//!   fits).
//! - [`mapping`]: the per-frame [`mapping::DeckMapping`] with its quality
//!   state, mapping pixels to deck X/Y with a 2×2 covariance.
//! - [`geometry`]: road and travel directions, the camera's shoulder and
//!   the mapping's summary, as the tire stage asks them of a mapping.

pub mod geometry;
pub mod homography;
pub mod lk;
pub mod mapping;
pub mod pose;
pub mod pyramid;
pub mod readout;
pub mod tracker;
pub mod undistort;

/// An error of phase 1.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeckError {
    #[error("homography: {0}")]
    Homography(String),
    #[error("image: {0}")]
    Image(String),
}
