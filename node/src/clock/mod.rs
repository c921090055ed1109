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

use crate::config::{ClockSection, ClockSourceKind};
use gpsd::{GpsdClient, GpsdParams};
use model::{ClockModel, ClockParams, Stamp};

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
    pub fn stamp(&self, local_ns: i64) -> Stamp {
        match self {
            Self::System => Stamp {
                gps_ns: local_ns,
                sync: SyncState::Coarse,
                sigma_ns: SYSTEM_SIGMA_NS,
            },
            Self::Gpsd { model, .. } => match model.lock() {
                Ok(m) => m.stamp(local_ns, gpsd::now_ns()),
                Err(_) => Stamp {
                    gps_ns: local_ns,
                    sync: SyncState::Unsynced,
                    sigma_ns: 1_000_000_000,
                },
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
