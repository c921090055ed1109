//! GPS time for every frame.
//!
//! - [`model`]: the pure clock model (offset and drift between the host
//!   clock and GPS time, fitted robustly from PPS; coarse from TPV/TOFF) and
//!   the state `unsynced → coarse → locked → holdover`.
//! - [`gpsd`]: the thread that reads gpsd and feeds the model, reconnecting
//!   with back-off.
//!
//! [`Clock`] is what the daemon holds: it stamps a capture time (host
//! clock, ns since the Unix epoch) with GPS UTC, the state and the
//! uncertainty. In replay, the stream's recorded GPS times are used and no
//! clock runs.

pub mod gpsd;
pub mod model;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use deckwatch_proto::SyncState;
use serde::{Deserialize, Serialize};

use crate::frame::GpsStamp;
use gpsd::{GpsdClient, GpsdParams};
use model::{ClockModel, ClockParams};

/// 1σ assumed of a host clock trusted as is (`source = "system"`, e.g.
/// chrony disciplined by a network GPS time server).
pub const SYSTEM_SIGMA_NS: u64 = 1_000_000;

/// The node's clock.
pub enum Clock {
    Gpsd {
        model: Arc<Mutex<ClockModel>>,
        client: GpsdClient,
    },
    System,
}

impl Clock {
    /// Starts the configured clock (for gpsd: the client thread).
    pub fn start(cfg: &ClockSection) -> std::io::Result<Self> {
        match cfg.source {
            ClockSourceKind::System => Ok(Self::System),
            ClockSourceKind::Gpsd => {
                let addr = cfg.gpsd.parse().map_err(|_| {
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!("clock.gpsd: \"{}\" is not an address", cfg.gpsd),
                    )
                })?;
                let model = Arc::new(Mutex::new(ClockModel::new(ClockParams::from(cfg))));
                let client = GpsdClient::spawn(
                    GpsdParams {
                        addr,
                        reconnect_min: Duration::from_secs_f64(cfg.reconnect_min_s),
                        reconnect_max: Duration::from_secs_f64(cfg.reconnect_max_s),
                    },
                    model.clone(),
                )?;
                Ok(Self::Gpsd { model, client })
            }
        }
    }

    /// Stamps a capture at host time `local_ns`.
    pub fn stamp(&self, local_ns: i64) -> GpsStamp {
        match self {
            Self::System => GpsStamp {
                gps_ns: local_ns,
                sync: SyncState::Coarse,
                sigma_ns: SYSTEM_SIGMA_NS,
            },
            Self::Gpsd { model, .. } => match model.lock() {
                Ok(m) => m.stamp(local_ns, gpsd::now_ns()),
                Err(_) => GpsStamp::unsynced(local_ns),
            },
        }
    }

    /// The state now and GPS − host offset (ns), for logs and status.
    pub fn summary(&self) -> (SyncState, Option<f64>) {
        let now = gpsd::now_ns();
        match self {
            Self::System => (SyncState::Coarse, Some(0.0)),
            Self::Gpsd { model, .. } => model
                .lock()
                .map(|m| (m.state(now), m.offset_ns(now)))
                .unwrap_or((SyncState::Unsynced, None)),
        }
    }

    /// Stops the gpsd thread.
    pub fn stop(self) {
        if let Self::Gpsd { client, .. } = self {
            client.stop();
        }
    }
}

/// `[clock]`: where GPS time comes from, and the clock model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClockSection {
    /// `gpsd` (PPS/TOFF and TPV) or `system` (trust the host clock, e.g.
    /// chrony disciplined by a GPS time server; stamped `coarse`).
    pub source: ClockSourceKind,
    /// gpsd's address.
    pub gpsd: String,
    /// PPS/TOFF samples agreeing with the fit before the clock is `locked`.
    pub lock_after: usize,
    /// Samples kept for the offset-and-drift fit.
    pub window: usize,
    /// Without PPS/TOFF for this long, a locked clock is in `holdover`.
    pub holdover_after_s: f64,
    /// Holdover ends (back to coarse or unsynced) after this long.
    pub max_holdover_s: f64,
    /// A sample further than this from the fit is an outlier (µs).
    pub outlier_us: f64,
    /// Reconnect back-off to gpsd: first and longest wait (s).
    pub reconnect_min_s: f64,
    pub reconnect_max_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockSourceKind {
    Gpsd,
    System,
}

impl Default for ClockSection {
    fn default() -> Self {
        Self {
            source: ClockSourceKind::Gpsd,
            gpsd: "127.0.0.1:2947".into(),
            lock_after: 5,
            window: 64,
            holdover_after_s: 3.0,
            max_holdover_s: 3600.0,
            outlier_us: 50.0,
            reconnect_min_s: 0.5,
            reconnect_max_s: 30.0,
        }
    }
}

impl From<&ClockSection> for ClockParams {
    fn from(c: &ClockSection) -> Self {
        Self {
            lock_after: c.lock_after,
            window: c.window,
            holdover_after_ns: (c.holdover_after_s * 1e9) as i64,
            max_holdover_ns: (c.max_holdover_s * 1e9) as i64,
            outlier_ns: c.outlier_us * 1e3,
        }
    }
}

impl Default for ClockParams {
    fn default() -> Self {
        Self::from(&ClockSection::default())
    }
}
