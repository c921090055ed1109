//! Where frames come from, behind one trait.
//!
//! - [`replay`]: a recorded stream (the project's format, or what a Pi
//!   records with `rpicam-vid --save-pts`), decoded frame by frame with the
//!   times it was recorded with.
//! - [`v4l2`]: a V4L2 device (cargo feature `v4l2`, on by default).
//! - `libcamera`: the Pi camera through libcamera ≥ 0.4 (cargo feature
//!   `libcamera`, off by default; the `deckwatch-libcamera` crate); a build
//!   without it refuses such a config with a clear error.
//! - [`queue`]: the bounded queue between the capture thread and the
//!   processing thread: live capture never waits (the newest frame wins and
//!   drops are counted), replay never drops (the reader waits).
//! - [`h264`]: access units, picture kinds and `frame_num` of an H.264
//!   stream, read from its headers (replay counts frames it cannot decode).
//! - [`timing`]: a live frame's time from where its driver stamped it, and
//!   the sensor's line period a driver reports.
//!
//! A frame a source cannot deliver (it does not decode, or its buffer is
//! short) is skipped, not fatal: the source goes on with the next frame it
//! can deliver, the frames after keep their numbers, and [`Skips`] counts
//! the skipped ones and logs one warning per run of them.

pub mod h264;
#[cfg(feature = "libcamera")]
pub mod libcamera;
pub mod queue;
pub mod replay;
pub mod timing;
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

/// What a source could not deliver, so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Losses {
    /// Frames skipped: they could not be decoded or read.
    pub skipped: u64,
    /// Frames of a recording's index beyond the end of its video.
    pub missing: u64,
}

/// Counts skipped frames and logs each run of consecutive ones once, when
/// it ends: a warning naming the first and last frame of the run, how many
/// frames it holds and why its first frame was skipped.
#[derive(Debug)]
pub struct Skips {
    source: String,
    /// Frames in runs already logged.
    logged: u64,
    run: Option<SkipRun>,
}

#[derive(Debug)]
struct SkipRun {
    first: u64,
    last: u64,
    reason: String,
}

impl Skips {
    /// No frames skipped yet; `source` (a path) names the source in the log.
    pub fn new(source: impl Into<String>) -> Self {
        Self {
            source: source.into(),
            logged: 0,
            run: None,
        }
    }

    /// Counts frames `first..=last` as skipped. They extend the current run
    /// when they follow it or overlap it (a frame counted twice counts
    /// once); otherwise the current run is logged and they begin a new one,
    /// and `reason` (asked for only then) says why `first` was skipped.
    pub fn skip(&mut self, first: u64, last: u64, reason: impl FnOnce() -> String) {
        if let Some(r) = &mut self.run {
            if first <= r.last.saturating_add(1) && last >= r.first {
                r.first = r.first.min(first);
                r.last = r.last.max(last);
                return;
            }
        }
        self.end_run();
        self.run = Some(SkipRun {
            first,
            last: last.max(first),
            reason: reason(),
        });
    }

    /// Logs the current run, if any: the next skipped frame begins a new one.
    pub fn end_run(&mut self) {
        if let Some(r) = self.run.take() {
            let frames = r.last - r.first + 1;
            self.logged += frames;
            let which = if frames == 1 {
                format!("frame {}", r.first)
            } else {
                format!("frames {}–{} ({frames} frames)", r.first, r.last)
            };
            tracing::warn!(
                source = %self.source,
                first = r.first,
                last = r.last,
                frames,
                reason = %r.reason,
                "skipped {which}: {}",
                r.reason
            );
        }
    }

    /// Frames skipped so far, the current run's included.
    pub fn total(&self) -> u64 {
        self.logged + self.run.as_ref().map_or(0, |r| r.last - r.first + 1)
    }
}

/// A source of frames.
pub trait Capture: Send {
    /// Width, height and nominal frame rate.
    fn format(&self) -> (u32, u32, f64);
    /// Whether frames come at the camera's pace (and may be dropped when
    /// processing falls behind) rather than on demand.
    fn live(&self) -> bool;
    /// The next frame, `None` at the end of the stream. Frames that cannot
    /// be delivered are skipped (counted in [`Capture::losses`]); an error
    /// means the source cannot go on.
    fn next_frame(&mut self) -> Result<Option<Frame>, CaptureError>;
    /// What the source could not deliver, so far.
    fn losses(&self) -> Losses {
        Losses::default()
    }
    /// The sensor's line period (ns) as its driver reports it, if it does
    /// ([`timing::sensor_timing`]).
    fn line_period_ns(&self) -> Option<f64> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skips_merge_runs_and_count_each_frame_once() {
        let mut s = Skips::new("test");
        s.skip(7, 7, || "bad".into());
        s.skip(8, 29, || unreachable!("the run goes on"));
        s.skip(20, 25, || unreachable!("inside the run"));
        assert_eq!(s.total(), 23);
        s.skip(40, 40, || "again".into());
        assert_eq!(s.total(), 24);
        s.end_run();
        s.end_run();
        assert_eq!(s.total(), 24);
    }
}
