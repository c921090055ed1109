//! V4L2 capture (the `v4l` crate): USB cameras, and the Pi camera through
//! its V4L2 interface.
//!
//! The device is asked for the camera config's size and frame rate in
//! `YUYV` (4:2:2, converted to RGB with BT.601 limited-range coefficients)
//! or `RGB3`; a device that offers neither at that size is an error naming
//! what it offered instead. Memory-mapped streaming with four buffers.
//!
//! Times: V4L2 stamps buffers with `CLOCK_MONOTONIC`, at the start of
//! exposure (`V4L2_BUF_FLAG_TSTAMP_SRC_SOE`) or, by default, at the end of
//! the frame; the frame's time is its first row's ([`super::timing`]:
//! the readout is taken off an end-of-frame stamp). Its host time (the
//! clock the GPS model disciplines) is the realtime clock now minus the
//! frame's age on the monotonic clock. The sensor's line period is read
//! from the device's `V4L2_CID_HBLANK` and `V4L2_CID_PIXEL_RATE` where the
//! driver exposes them (sensor drivers do; USB cameras do not), else taken
//! from the camera config.
//!
//! A frame that cannot be read (a failed dequeue, a short buffer) is
//! skipped: counted, logged once per run ([`Skips`]), and its number is not
//! reused; after a failed dequeue the next waits a frame's time.
//! [`MAX_FAILURES`] failures in a row are an error: the camera is gone.

use std::path::{Path, PathBuf};

use rustix::time::{clock_gettime, ClockId};
use v4l::buffer::Type;
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture as _;
use v4l::{Device, FourCC};

use deckwatch_proto::Sensor;

use super::timing::{frame_time_ns, line_period_from_controls, StampPoint};
use super::{Capture, CaptureError, Losses, Skips};
use crate::frame::Frame;

/// `V4L2_CID_HBLANK` and `V4L2_CID_PIXEL_RATE` (`linux/v4l2-controls.h`:
/// the image-source and image-processing classes' bases plus 2).
const CID_HBLANK: u32 = 0x009e_0902;
const CID_PIXEL_RATE: u32 = 0x009f_0902;

/// The sensor's line period (ns) from the device's controls, if it has them.
fn driver_line_period(dev: &Device, width: u32) -> Option<f64> {
    let int = |id: u32| match dev.control(id).ok()?.value {
        v4l::control::Value::Integer(v) => Some(v),
        _ => None,
    };
    line_period_from_controls(width, int(CID_HBLANK)?, int(CID_PIXEL_RATE)?)
}

fn ns(t: rustix::time::Timespec) -> i64 {
    t.tv_sec * 1_000_000_000 + t.tv_nsec
}

/// BT.601 limited range YUYV → RGB.
pub fn yuyv_to_rgb(yuyv: &[u8], width: usize, height: usize, rgb: &mut [u8]) {
    let px = width * height;
    for i in 0..px / 2 {
        let (y0, u, y1, v) = (
            i32::from(yuyv[4 * i]),
            i32::from(yuyv[4 * i + 1]) - 128,
            i32::from(yuyv[4 * i + 2]),
            i32::from(yuyv[4 * i + 3]) - 128,
        );
        for (k, y) in [y0, y1].into_iter().enumerate() {
            let c = 298 * (y - 16);
            let r = (c + 409 * v + 128) >> 8;
            let g = (c - 100 * u - 208 * v + 128) >> 8;
            let b = (c + 516 * u + 128) >> 8;
            let o = 3 * (2 * i + k);
            rgb[o] = r.clamp(0, 255) as u8;
            rgb[o + 1] = g.clamp(0, 255) as u8;
            rgb[o + 2] = b.clamp(0, 255) as u8;
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pixels {
    Yuyv,
    Rgb3,
}

/// Failures to read a frame in a row after which capture fails.
pub const MAX_FAILURES: u32 = 30;

/// An open V4L2 device, streaming.
pub struct V4l2 {
    path: PathBuf,
    stream: Stream<'static>,
    pixels: Pixels,
    width: u32,
    height: u32,
    fps: f64,
    frame: u64,
    skips: Skips,
    /// Failures to read a frame since the last frame read.
    failures: u32,
    /// The line period the driver reports, ns.
    driver_line_ns: Option<f64>,
    /// The line period end-of-frame stamps are carried back by, ns: the
    /// driver's, else the camera config's.
    line_ns: f64,
}

impl V4l2 {
    /// Opens `device` at `width`×`height` and `fps`; `sensor` is the camera
    /// config's row timing.
    pub fn open(
        device: &Path,
        width: u32,
        height: u32,
        fps: f64,
        sensor: Sensor,
    ) -> Result<Self, CaptureError> {
        let err = |message: String| CaptureError::Source {
            path: device.display().to_string(),
            message,
        };
        let dev = Device::with_path(device).map_err(|e| err(format!("cannot open: {e}")))?;
        let mut chosen = None;
        let mut offered = Vec::new();
        for (fourcc, pixels) in [(b"YUYV", Pixels::Yuyv), (b"RGB3", Pixels::Rgb3)] {
            let mut fmt = dev.format().map_err(|e| err(format!("format: {e}")))?;
            fmt.width = width;
            fmt.height = height;
            fmt.fourcc = FourCC::new(fourcc);
            let got = dev
                .set_format(&fmt)
                .map_err(|e| err(format!("set format: {e}")))?;
            if got.fourcc == fmt.fourcc && got.width == width && got.height == height {
                chosen = Some(pixels);
                break;
            }
            offered.push(format!("{} {}x{}", got.fourcc, got.width, got.height));
        }
        let pixels = chosen.ok_or_else(|| {
            err(format!(
                "no YUYV or RGB3 at {width}x{height}; the device offered {}",
                offered.join(", ")
            ))
        })?;
        let params = v4l::video::capture::Parameters::with_fps(fps.round().max(1.0) as u32);
        if let Err(e) = dev.set_params(&params) {
            tracing::warn!(device = %device.display(), error = %e, "could not set the frame rate");
        }
        let stream = Stream::with_buffers(&dev, Type::VideoCapture, 4)
            .map_err(|e| err(format!("streaming: {e}")))?;
        let driver_line_ns = driver_line_period(&dev, width);
        tracing::info!(device = %device.display(), width, height, fps, ?pixels, line_period_ns = ?driver_line_ns, "V4L2 capture");
        Ok(Self {
            driver_line_ns,
            line_ns: driver_line_ns.unwrap_or_else(|| sensor.line_period_ns(height)),
            path: device.to_path_buf(),
            stream,
            pixels,
            width,
            height,
            fps,
            frame: 0,
            skips: Skips::new(device.display().to_string()),
            failures: 0,
        })
    }
}

impl Capture for V4l2 {
    fn format(&self) -> (u32, u32, f64) {
        (self.width, self.height, self.fps)
    }

    fn live(&self) -> bool {
        true
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError> {
        loop {
            let k = self.frame;
            let (w, h) = (self.width as usize, self.height as usize);
            let failure = match self.stream.next() {
                Err(e) => {
                    // Give the device a frame's time before asking again.
                    std::thread::sleep(std::time::Duration::from_secs_f64(1.0 / self.fps.max(1.0)));
                    format!("capture: {e}")
                }
                Ok((buf, meta)) => {
                    let mut rgb = vec![0u8; w * h * 3];
                    let used = (meta.bytesused as usize).min(buf.len());
                    let read = match self.pixels {
                        Pixels::Yuyv if used >= w * h * 2 => {
                            yuyv_to_rgb(&buf[..w * h * 2], w, h, &mut rgb);
                            true
                        }
                        Pixels::Rgb3 if used >= w * h * 3 => {
                            rgb.copy_from_slice(&buf[..w * h * 3]);
                            true
                        }
                        _ => false,
                    };
                    if read {
                        let stamp =
                            meta.timestamp.sec * 1_000_000_000 + meta.timestamp.usec * 1_000;
                        let at = if meta.flags.contains(v4l::buffer::Flags::TSTAMP_SRC_SOE) {
                            StampPoint::FirstRowExposure
                        } else {
                            StampPoint::FrameEnd
                        };
                        let mono = frame_time_ns(stamp, at, None, self.line_ns, self.height);
                        let age = ns(clock_gettime(ClockId::Monotonic)) - mono;
                        let host = ns(clock_gettime(ClockId::Realtime)) - age.max(0);
                        self.frame += 1;
                        self.failures = 0;
                        self.skips.end_run();
                        return Ok(Some(Frame {
                            frame: k,
                            width: self.width,
                            height: self.height,
                            rgb,
                            capture_ns: mono,
                            host_ns: Some(host),
                            gps: None,
                        }));
                    }
                    format!("short buffer ({used} bytes)")
                }
            };
            self.frame += 1;
            self.failures += 1;
            if self.failures >= MAX_FAILURES {
                self.skips.end_run();
                return Err(CaptureError::Source {
                    path: self.path.display().to_string(),
                    message: format!(
                        "frame {k}: {failure}; {} frames in a row could not be read",
                        self.failures
                    ),
                });
            }
            self.skips.skip(k, k, || failure);
        }
    }

    fn line_period_ns(&self) -> Option<f64> {
        self.driver_line_ns
    }

    fn losses(&self) -> Losses {
        Losses {
            skipped: self.skips.total(),
            missing: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_grey_and_colours() {
        // Black, white (limited range 16/235) and a saturated red.
        let yuyv = [16, 128, 235, 128, 81, 90, 81, 240];
        let mut rgb = [0u8; 12];
        yuyv_to_rgb(&yuyv, 4, 1, &mut rgb);
        assert_eq!(&rgb[..6], &[0, 0, 0, 255, 255, 255]);
        assert!(
            rgb[6] > 240 && rgb[7] < 10 && rgb[8] < 10,
            "{:?}",
            &rgb[6..9]
        );
    }
}
