//! The one frame type, from capture to publish.
//!
//! A capture back-end makes a [`Frame`] (picture, number, the capture
//! clock's time, the host time where the GPS clock must stamp it); the
//! daemon stamps it with GPS time ([`GpsStamp`]) unless the source already
//! knew it (a recording); the pipeline reads it and writes its number and
//! times into the `tires` message.

use deckwatch_proto::SyncState;

use crate::image::Rgb;

/// A frame's time on the GPS clock: UTC (ns since the Unix epoch), the
/// clock's state, and its 1σ uncertainty (ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GpsStamp {
    pub gps_ns: i64,
    pub sync: SyncState,
    pub sigma_ns: u64,
}

impl GpsStamp {
    /// 1σ given to a time no clock vouches for (1 s).
    pub const UNSYNCED_SIGMA_NS: u64 = 1_000_000_000;

    /// Host time `ns` taken as it is, with no clock to vouch for it.
    pub fn unsynced(ns: i64) -> Self {
        Self {
            gps_ns: ns,
            sync: SyncState::Unsynced,
            sigma_ns: Self::UNSYNCED_SIGMA_NS,
        }
    }
}

/// A decoded frame with its times.
#[derive(Debug, Clone)]
pub struct Frame {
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
    /// GPS time: from the source when it knows it (replay), else set by
    /// the daemon's clock.
    pub gps: Option<GpsStamp>,
}

impl Frame {
    /// The picture, borrowed.
    pub fn image(&self) -> Rgb<'_> {
        Rgb {
            data: &self.rgb,
            width: self.width as usize,
            height: self.height as usize,
        }
    }

    /// The host time the GPS clock stamps: `host_ns`, or the capture
    /// clock's where there is none.
    pub fn host_time_ns(&self) -> i64 {
        self.host_ns.unwrap_or(self.capture_ns)
    }

    /// The frame's GPS stamp; without one, its host time unsynced.
    pub fn stamp(&self) -> GpsStamp {
        self.gps
            .unwrap_or_else(|| GpsStamp::unsynced(self.host_time_ns()))
    }
}
