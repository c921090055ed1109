//! Where frames come from, behind one trait.
//!
//! - [`replay`]: a recorded stream (the project's format, or what a Pi
//!   records with `rpicam-vid --save-pts`), decoded frame by frame with the
//!   times it was recorded with.
//! - [`v4l2`]: a V4L2 device (cargo feature `v4l2`, on by default).
//! - libcamera: not built yet (the `libcamera` crate needs libcamera ≥ 0.4);
//!   a config asking for it gets a clear error.
//! - [`queue`]: the bounded queue between the capture thread and the
//!   processing thread: live capture never waits (the newest frame wins and
//!   drops are counted), replay never drops (the reader waits).

pub mod queue;
pub mod replay;
#[cfg(feature = "v4l2")]
pub mod v4l2;

use crate::frame::Frame;

/// Why capture failed.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    #[error("{path}: {message}")]
    Source { path: String, message: String },
    #[error(transparent)]
    Proto(#[from] deckwatch_proto::ProtoError),
}

/// A source of frames.
pub trait Capture: Send {
    /// Width, height and nominal frame rate.
    fn format(&self) -> (u32, u32, f64);
    /// Whether frames come at the camera's pace (and may be dropped when
    /// processing falls behind) rather than on demand.
    fn live(&self) -> bool;
    /// The next frame, `None` at the end of the stream.
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError>;
}
