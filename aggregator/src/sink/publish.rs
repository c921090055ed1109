//! Zenoh publishing of the completed passages, and of the acknowledgements
//! to the cameras.

use anyhow::{anyhow, Result};
use deckwatch_proto::message::{
    ack_key, fused_tires_key, fused_vehicles_key, AckMessage, FusedPoint, FusedTiresMessage,
    SeqRanges,
};
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use crate::chain::Completed;

/// The publishers of `deckwatch/<bridge>/fused/tires` and
/// `…/fused/vehicles`, declared once.
pub struct Publisher {
    session: zenoh::Session,
    bridge: String,
    tires: zenoh::pubsub::Publisher<'static>,
    vehicles: zenoh::pubsub::Publisher<'static>,
    /// Messages published so far (points parts and passage records).
    published: u64,
}

impl Publisher {
    /// Declares bridge `bridge`'s publishers on `session` (JSON, blocking
    /// when congested: nothing accepted is dropped).
    pub async fn declare(session: &zenoh::Session, bridge: &str) -> Result<Self> {
        let publisher = |key: String| {
            let session = session.clone();
            async move {
                session
                    .declare_publisher(key.clone())
                    .encoding(Encoding::APPLICATION_JSON)
                    .congestion_control(CongestionControl::Block)
                    .await
                    .map_err(|e| anyhow!("declaring the publisher {key}: {e}"))
            }
        };
        Ok(Self {
            session: session.clone(),
            bridge: bridge.into(),
            tires: publisher(fused_tires_key(bridge)).await?,
            vehicles: publisher(fused_vehicles_key(bridge)).await?,
            published: 0,
        })
    }

    /// Tells `camera` every sequence number of it merged
    /// (`deckwatch/<bridge>/cam/<camera>/ack`).
    pub fn ack(&self, camera: &str, merged: SeqRanges) -> Result<()> {
        let m = AckMessage::new(&self.bridge, camera, merged);
        self.session
            .put(ack_key(&self.bridge, camera), m.encode())
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
            .map_err(|e| anyhow!("acknowledging {camera}: {e}"))
    }

    pub fn published(&self) -> u64 {
        self.published
    }

    /// Publishes completed passage `c`: its points in parts, then its
    /// summary.
    pub fn write(&mut self, c: &Completed) -> Result<()> {
        let p = &c.passage;
        let points: Vec<FusedPoint> = p.records.iter().map(FusedPoint::from).collect();
        let zerr = |e: zenoh::Error| anyhow!("publishing vehicle {}: {e}", p.vehicle);
        for part in FusedTiresMessage::split(&self.bridge, p.vehicle, &p.class, &points) {
            self.tires.put(part.encode()).wait().map_err(zerr)?;
            self.published += 1;
        }
        self.vehicles.put(c.summary.encode()).wait().map_err(zerr)?;
        self.published += 1;
        Ok(())
    }
}
