//! The rigid body: one anchor point moving with the vehicle, each slot
//! at an offset from it.

use super::slot::{Slot, TirePoint};
use super::vehicle::Vehicle;

/// A point moving with a vehicle: (time ns, X, Y).
#[derive(Debug, Clone, Copy)]
pub(super) struct Anchor {
    pub(super) t: i64,
    pub(super) x: f64,
    pub(super) y: f64,
}

/// The share of a slot's innovation the anchor takes, once the slot's
/// offset is known: the vehicle's common motion error (its velocity's)
/// is corrected by every tire seen; the slot's own error by the rest.
pub(super) const ANCHOR_GAIN: f64 = 0.3;

/// A slot's offset from the anchor is the mean of its last this many
/// innovations (at several cameras and 30 fps, well under a second: the
/// offsets follow the small turn of a lane change).
pub(super) const OFFSET_MEMORY: usize = 30;

impl Vehicle {
    pub(super) fn predict(&self, p: &TirePoint, t: i64) -> (f64, f64) {
        self.carry(p.t, p.x, p.y, t)
    }

    /// The point (`x`, `y`) at time `from` carried along the velocity to `t`.
    pub(super) fn carry(&self, from: i64, x: f64, y: f64, t: i64) -> (f64, f64) {
        let dt = (t - from) as f64 * 1e-9;
        (x + self.v[0] * dt, y + self.v[1] * dt)
    }

    /// Where slot `s` is predicted at `t`: the anchor carried to `t` plus
    /// the slot's offset — the vehicle is rigid, so a slot unseen for
    /// seconds is predicted as well as the anchor is by the tires seen
    /// meanwhile (a slot's own last sighting, carried along a velocity
    /// 0.1 m/s off, would be 0.5 m off after 5 s: far enough to take a
    /// false detection between two axles for its tire). From the slot's
    /// last sighting while the velocity is unknown.
    pub(super) fn slot_at(&self, s: &Slot, t: i64) -> Option<(f64, f64)> {
        if let (Some(a), Some(o)) = (self.anchor, s.offset) {
            let (x, y) = self.carry(a.t, a.x, a.y, t);
            return Some((x + o[0], y + o[1]));
        }
        s.last.as_ref().map(|q| self.predict(q, t))
    }

    /// Updates the rigid body with an observation `p` of slot `i`: the
    /// first time the velocity is known, the anchor is set and every slot
    /// placed from its last sighting; then the innovation is shared
    /// between the anchor and the slot's offset ([`ANCHOR_GAIN`],
    /// [`OFFSET_MEMORY`]).
    pub(super) fn track_body(&mut self, i: usize, p: &TirePoint) {
        if self.v_weight <= 0.0 {
            return;
        }
        let anchor = match self.anchor {
            Some(a) => a,
            None => {
                let a = Anchor {
                    t: p.t,
                    x: p.x,
                    y: p.y,
                };
                for k in 0..self.slots.len() {
                    let o = self.slots[k].last.map(|q| {
                        let (x, y) = self.predict(&q, p.t);
                        [x - a.x, y - a.y]
                    });
                    self.slots[k].offset = o;
                    self.slots[k].offset_n = usize::from(o.is_some());
                }
                self.anchor = Some(a);
                a
            }
        };
        let (ax, ay) = self.carry(anchor.t, anchor.x, anchor.y, p.t);
        let slot = &mut self.slots[i];
        let Some(o) = slot.offset else {
            slot.offset = Some([p.x - ax, p.y - ay]);
            slot.offset_n = 1;
            self.anchor = Some(Anchor {
                t: p.t,
                x: ax,
                y: ay,
            });
            return;
        };
        let e = [p.x - ax - o[0], p.y - ay - o[1]];
        let n = slot.offset_n as f64;
        let ka = ANCHOR_GAIN * n / (n + 1.0);
        let ko = (1.0 - ka) / (slot.offset_n + 1).min(OFFSET_MEMORY) as f64;
        slot.offset = Some([o[0] + ko * e[0], o[1] + ko * e[1]]);
        slot.offset_n += 1;
        self.anchor = Some(Anchor {
            t: p.t,
            x: ax + ka * e[0],
            y: ay + ka * e[1],
        });
    }
}
