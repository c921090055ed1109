//! What the tire stage asks of a frame's deck mapping: directions on the
//! road in the image, the camera's shoulder, the mapping's summary for the
//! message.

use deckwatch_proto::message::MappingInfo;
use deckwatch_proto::Side;

use super::mapping::DeckMapping;

impl DeckMapping {
    /// Which side of the deck the camera sees tires on: its own shoulder's
    /// (N where the camera's position is unknown).
    pub fn camera_side(&self) -> Side {
        match self.camera_centre() {
            Some(c) if c[1] < 0.0 => Side::S,
            _ => Side::N,
        }
    }

    /// The image direction a vehicle travels in at `centre`: the tracker's
    /// `velocity` (pixels a frame) when it moves by at least a pixel a
    /// frame, otherwise the image of the deck's X axis there (vehicles
    /// drive along the bridge), `(1, 0)` where the mapping cannot say.
    pub fn travel_direction(&self, velocity: (f32, f32), centre: (f32, f32)) -> (f32, f32) {
        if velocity.0.hypot(velocity.1) >= 1.0 {
            return velocity;
        }
        let deck = self.map(f64::from(centre.0), f64::from(centre.1), [[0.0; 2]; 2]);
        if let Some(p) = deck {
            if let (Some(a), Some(b)) = (self.project(p.x, p.y), self.project(p.x + 1.0, p.y)) {
                return ((b.0 - a.0) as f32, (b.1 - a.1) as f32);
            }
        }
        (1.0, 0.0)
    }

    /// The image of the deck's X axis at pixel `at`: the road's direction
    /// under a tire there (a lane change's yaw of a few degrees is left
    /// out); `None` where the mapping cannot say.
    pub fn road_direction(&self, at: (f32, f32)) -> Option<(f32, f32)> {
        let p = self.map(f64::from(at.0), f64::from(at.1), [[0.0; 2]; 2])?;
        let a = self.project(p.x, p.y)?;
        let b = self.project(p.x + 1.0, p.y)?;
        Some(((b.0 - a.0) as f32, (b.1 - a.1) as f32))
    }

    /// The deck direction (unit) of image direction `travel` at pixel
    /// `at`; `None` where the mapping cannot say.
    pub fn world_direction(&self, travel: (f32, f32), at: (f32, f32)) -> Option<[f64; 2]> {
        let l = travel.0.hypot(travel.1).max(1e-6);
        let step = 10.0 / l;
        let a = self.map(f64::from(at.0), f64::from(at.1), [[0.0; 2]; 2])?;
        let b = self.map(
            f64::from(at.0 + travel.0 * step),
            f64::from(at.1 + travel.1 * step),
            [[0.0; 2]; 2],
        )?;
        let (dx, dy) = (b.x - a.x, b.y - a.y);
        let n = dx.hypot(dy);
        (n > 1e-9).then(|| [dx / n, dy / n])
    }

    /// The mapping's state as the `tires` message reports it.
    pub fn info(&self) -> MappingInfo {
        MappingInfo {
            state: self.quality,
            landmarks: self.trusted.len() as u32,
            rms_px: self.rms_px(),
            held_frames: self.held_frames,
        }
    }
}
