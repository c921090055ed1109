//! libcamera capture (cargo feature `libcamera`): the Pi camera, through
//! the `deckwatch-libcamera` crate, as a [`Capture`].
//!
//! The crate opens the camera named by `[capture]` (its id or model) at
//! the camera config's size and frame rate, converts each frame to RGB
//! and stamps it with the middle of its first row's exposure (the sensor's
//! timestamp, `CLOCK_BOOTTIME`, plus half the frame's `ExposureTime`: the
//! frame's `capture_ns`) and that instant on the realtime clock (its
//! `host_ns`, which the GPS clock model stamps). libcamera does not tell
//! applications the sensor's line timing: the camera config's `[sensor]`
//! gives it. Frames the camera lost
//! (failed requests, gaps in its frame sequence) are skipped: counted and
//! logged once per run ([`Skips`]); too many failures in a row end
//! capture with an error naming the camera and the step.

use deckwatch_libcamera::{Delivery, LibcameraCapture, Options, Settings};

use super::timing::{frame_time_ns, StampPoint};
use super::{Capture, CaptureError, Losses, Skips};
use crate::frame::Frame;

/// An open libcamera camera, streaming.
pub struct Libcamera {
    inner: LibcameraCapture,
    skips: Skips,
}

/// The crate's error as the node's; its message names the camera.
fn source_error(e: deckwatch_libcamera::Error) -> CaptureError {
    CaptureError::Source {
        path: "libcamera".into(),
        message: e.to_string(),
    }
}

impl Libcamera {
    /// Opens the camera `options` name at `width`×`height` and `fps`.
    pub fn open(
        options: &Options,
        width: u32,
        height: u32,
        fps: f64,
    ) -> Result<Self, CaptureError> {
        let settings = Settings {
            options: options.clone(),
            width,
            height,
            fps,
        };
        let inner = LibcameraCapture::open(&settings).map_err(source_error)?;
        Ok(Self {
            skips: Skips::new(format!("libcamera {}", inner.camera().id)),
            inner,
        })
    }
}

impl Capture for Libcamera {
    fn format(&self) -> (u32, u32, f64) {
        self.inner.format()
    }

    fn live(&self) -> bool {
        true
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        let (width, height, _) = self.inner.format();
        loop {
            match self.inner.next_frame() {
                Ok(Delivery::Frame(c)) => {
                    self.skips.end_run();
                    // SensorTimestamp: the first row's exposure begins.
                    let exposure = c.exposure_us.map(|us| i64::from(us) * 1000);
                    let at =
                        |t| frame_time_ns(t, StampPoint::FirstRowExposure, exposure, 0.0, height);
                    return Ok(Some(Frame {
                        frame: c.frame,
                        width,
                        height,
                        rgb: c.rgb,
                        capture_ns: at(c.sensor_ns),
                        host_ns: Some(at(c.realtime_ns)),
                        gps: None,
                    }));
                }
                Ok(Delivery::Skipped {
                    first,
                    last,
                    reason,
                }) => self.skips.skip(first, last, move || reason),
                Err(e) => {
                    self.skips.end_run();
                    return Err(source_error(e));
                }
            }
        }
    }

    fn losses(&self) -> Losses {
        Losses {
            skipped: self.skips.total(),
            missing: 0,
        }
    }
}
