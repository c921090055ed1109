//! Where frames come from, behind one trait.
//!
//! - [`replay`]: a recorded stream (the project's format, or what a Pi
//!   records with `rpicam-vid --save-pts`), decoded frame by frame with the
//!   times it was recorded with.
//! - [`v4l2`]: a V4L2 device (cargo feature `v4l2`, on by default).
//! - libcamera: the `libcamera` crate needs libcamera ≥ 0.4 (Raspberry Pi
//!   OS); Debian 12's is too old, so the back-end is not built here and a
//!   config asking for it gets a clear error.
//! - [`queue`]: the bounded queue between the capture thread and the
//!   processing thread: live capture never waits (the newest frame wins and
//!   drops are counted), replay never drops (the reader waits).

pub mod queue;
pub mod replay;
#[cfg(feature = "v4l2")]
pub mod v4l2;

use deckwatch_proto::SyncState;

use crate::detect::yolo::Rgb;
use crate::pipeline::Frame;

/// A decoded frame with its times.
#[derive(Debug, Clone)]
pub struct CapturedFrame {
    /// Frame number, from 0, without gaps in a recorded stream.
    pub frame: u64,
    pub width: u32,
    pub height: u32,
    /// RGB, row-major, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// The capture clock's own timestamp (ns, its own epoch).
    pub capture_ns: i64,
    /// The capture time on the host clock (ns since the Unix epoch), which
    /// the GPS clock model stamps; `None` when the time is already known.
    pub host_ns: Option<i64>,
    /// GPS time, state and uncertainty, when the source knows them (replay).
    pub gps: Option<(i64, SyncState, u64)>,
}

impl CapturedFrame {
    /// The picture, borrowed.
    pub fn image(&self) -> Rgb<'_> {
        Rgb {
            data: &self.rgb,
            width: self.width as usize,
            height: self.height as usize,
        }
    }

    /// The pipeline's view of this frame with its GPS stamp
    /// `(gps_ns, sync, sigma_ns)`.
    pub fn with_stamp(&self, (gps_ns, sync, gps_sigma_ns): (i64, SyncState, u64)) -> Frame<'_> {
        Frame {
            image: self.image(),
            frame: self.frame,
            capture_ns: self.capture_ns,
            gps_ns,
            sync,
            gps_sigma_ns,
        }
    }
}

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
    fn next_frame(&mut self) -> Result<Option<CapturedFrame>, CaptureError>;
}
