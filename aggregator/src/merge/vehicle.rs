//! A vehicle on the deck: its slots, its one velocity, and how an
//! observation is taken into them.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use deckwatch_proto::Side;

use super::body::Anchor;
use super::slot::{Slot, TireKey, TirePoint};
use super::MergeParams;

/// No vehicle on the deck is faster than this (m/s): how far a tire may
/// have moved while its vehicle's velocity is unknown.
pub(super) const MAX_SPEED_M_S: f64 = 45.0;

/// A node's tire id keeps its slot while seen within this (ns).
pub(super) const TIRE_MEMORY_NS: i64 = 500_000_000;

/// A sibling tire seen within this (ns) holds its slot against others.
pub(super) const SIBLING_NS: i64 = 100_000_000;

/// Time constant of the velocity estimate's memory (s).
pub(super) const VELOCITY_MEMORY_S: f64 = 1.0;

#[derive(Debug, Clone)]
pub(super) struct Vehicle {
    pub(super) id: u64,
    pub(super) classes: BTreeMap<String, usize>,
    pub(super) cameras: BTreeSet<String>,
    pub(super) slots: Vec<Slot>,
    /// (camera, camera track, node tire id) → (slot, when last seen).
    pub(super) tire_slots: HashMap<TireKey, (usize, i64)>,
    /// Velocity estimate (m/s) with its weight sum, forgotten with a time
    /// constant of [`VELOCITY_MEMORY_S`] (vehicles change lanes and speed).
    pub(super) v: [f64; 2],
    pub(super) v_weight: f64,
    pub(super) v_time: i64,
    pub(super) last_ns: i64,
    /// The rigid body: a point moving with the vehicle, from which each
    /// slot sits at its `offset` (set once the velocity is known).
    pub(super) anchor: Option<Anchor>,
}

impl Vehicle {
    /// Takes observation `p` of node tire `key` on `side`: into the slot
    /// it belongs to ([`Vehicle::slot_for`]), the velocity, the rigid body
    /// and the slot's grid bin.
    pub(super) fn observe(&mut self, key: TireKey, side: Side, p: TirePoint, params: &MergeParams) {
        let i = match self.slot_for(&key, side, &p, params) {
            Some(i) => i,
            None => {
                self.slots.push(Slot {
                    side: Some(side),
                    ..Slot::default()
                });
                self.slots.len() - 1
            }
        };
        self.tire_slots.insert(key, (i, p.t));
        self.update_velocity(i, &p);
        self.track_body(i, &p);
        let bin = (p.t + params.period_ns / 2).div_euclid(params.period_ns);
        let s = &mut self.slots[i];
        s.add(bin, p);
        s.last = Some(p);
        self.last_ns = self.last_ns.max(p.t);
    }

    /// The slot observation `p` of node tire `key` goes to: the tire's own
    /// slot while seen within [`TIRE_MEMORY_NS`] and still where that slot
    /// goes, else the nearest slot of its side within `slot_gate_m` that no
    /// sibling tire holds ([`SIBLING_NS`]); `None`: a new slot.
    fn slot_for(
        &self,
        key: &TireKey,
        side: Side,
        p: &TirePoint,
        params: &MergeParams,
    ) -> Option<usize> {
        let previous = self
            .tire_slots
            .get(key)
            .filter(|(_, seen)| p.t - seen <= TIRE_MEMORY_NS)
            .copied();
        // While the velocity is unknown, a tire may have moved as far as a
        // vehicle does.
        let reach = |q: &TirePoint| {
            let dt = (p.t - q.t) as f64 * 1e-9;
            if self.v_weight > 0.0 {
                params.slot_gate_m
            } else {
                params.slot_gate_m + MAX_SPEED_M_S * dt
            }
        };
        let known = previous.map(|(i, _)| i).filter(|&i| {
            // The id's slot, if the tire is still where that slot goes.
            self.slots.get(i).is_some_and(|s| {
                s.side == Some(side)
                    && s.last.is_some_and(|q| {
                        self.slot_at(s, p.t)
                            .is_some_and(|(x, y)| (x - p.x).hypot(y - p.y) <= reach(&q))
                    })
            })
        });
        // Slots a sibling tire (same camera track, seen lately) holds are
        // not this one's.
        let held: BTreeSet<usize> = self
            .tire_slots
            .iter()
            .filter(|(k, (_, seen))| {
                k.0 == key.0 && k.1 == key.1 && k.2 != key.2 && p.t - seen <= SIBLING_NS
            })
            .map(|(_, (i, _))| *i)
            .collect();
        let best = self
            .slots
            .iter()
            .enumerate()
            .filter(|(i, s)| s.side == Some(side) && !held.contains(i))
            .filter_map(|(i, s)| {
                let (x, y) = self.slot_at(s, p.t)?;
                Some((i, (x - p.x).hypot(y - p.y)))
            })
            .filter(|(_, d)| *d <= params.slot_gate_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        known.or(best.map(|b| b.0))
    }

    /// Rigid motion: every slot's displacement updates the one velocity.
    /// (From the slot's last sighting, whichever camera's: the same tire
    /// seen by two cameras at once weighs little, dt² / var.)
    fn update_velocity(&mut self, i: usize, p: &TirePoint) {
        if let Some(q) = self.slots[i].last {
            let dt = (p.t - q.t) as f64 * 1e-9;
            if dt > 1e-3 {
                let var = (p.cov[0][0] + q.cov[0][0] + p.cov[1][1] + q.cov[1][1]) / 2.0;
                let w = dt * dt / var.max(1e-6);
                let vx = (p.x - q.x) / dt;
                let vy = (p.y - q.y) / dt;
                let decay = (-((p.t - self.v_time).max(0) as f64) * 1e-9 / VELOCITY_MEMORY_S).exp();
                self.v_weight *= decay;
                self.v_time = p.t;
                let total = self.v_weight + w;
                self.v[0] = (self.v[0] * self.v_weight + vx * w) / total;
                self.v[1] = (self.v[1] * self.v_weight + vy * w) / total;
                self.v_weight = total;
            }
        }
    }

    /// The velocity over the whole passage: per axis, the median of the
    /// slots' own velocities ([`Slot::velocity`]) weighted by their hits;
    /// the running estimate if no slot has one. (The running estimate
    /// forgets within a second, and a vehicle's last sightings are often
    /// far off.)
    pub(super) fn passage_velocity(&self) -> [f64; 2] {
        let mut vs: Vec<([f64; 2], usize)> = self
            .slots
            .iter()
            .filter_map(|s| Some((s.velocity()?, s.hits)))
            .collect();
        if vs.is_empty() {
            return self.v;
        }
        let mut out = [0.0; 2];
        for (a, o) in out.iter_mut().enumerate() {
            vs.sort_by(|p, q| p.0[a].total_cmp(&q.0[a]));
            let half = vs.iter().map(|v| v.1).sum::<usize>() / 2;
            let mut acc = 0;
            *o = vs
                .iter()
                .find(|v| {
                    acc += v.1;
                    acc > half
                })
                .map_or(self.v[a], |v| v.0[a]);
        }
        out
    }

    pub(super) fn class(&self) -> String {
        self.classes
            .iter()
            .max_by_key(|(_, n)| **n)
            .map_or_else(|| "vehicle".into(), |(c, _)| c.clone())
    }
}
