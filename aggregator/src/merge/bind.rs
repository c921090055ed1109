//! Binding camera tracks into vehicles, and vehicles found to be one
//! vehicle into one.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use deckwatch_proto::message::{TiresMessage, VehicleObservation};
use deckwatch_proto::Side;

use super::body::Anchor;
use super::slot::{tire_tag, TirePoint};
use super::vehicle::Vehicle;
use super::Merger;

/// The lateral distance (m) between a vehicle's N and S tires of one
/// axle: how a tire seen from the other shoulder is matched.
pub(super) const TRACK_WIDTH_M: std::ops::RangeInclusive<f64> = 1.2..=3.0;

/// A vehicle's body, for [`Vehicle::covers`]: its slots seen at least
/// this often, grown by [`BODY_MARGIN_M`] along and across.
pub(super) const BODY_MIN_HITS: usize = 10;

/// How far (m) a vehicle's body reaches beyond its slots, along and
/// across: a tire's contact point is not the vehicle's edge.
pub(super) const BODY_MARGIN_M: f64 = 0.5;

/// A tire of a camera track: (node tire id, side, the observation).
type ObservedTire = (u32, Side, TirePoint);

/// The tires of vehicle `v` of `msg` that have a deck point.
fn observed_tires(msg: &TiresMessage, v: &VehicleObservation) -> Vec<ObservedTire> {
    let sigma_t = msg.gps_sigma_ns as f64 * 1e-9;
    v.tires
        .iter()
        .filter_map(|t| {
            let w = t.world?;
            Some((
                t.tire,
                t.side,
                TirePoint {
                    t: t.time_ns(msg.gps_ns),
                    x: w.x,
                    y: w.y,
                    cov: w.cov,
                    sigma_t,
                    tire: tire_tag(&msg.camera, v.track, t.tire),
                },
            ))
        })
        .collect()
}

/// A tire this many `gate_m` from its camera track's vehicle, and within
/// `gate_m` of another, goes to the other; a track all of whose tires do
/// is bound to it ([`Merger::push`]).
pub(super) const REBIND_GATES: f64 = 2.0;

impl Merger {
    /// Takes one message (in event-time order).
    pub fn push(&mut self, msg: &TiresMessage) {
        for v in &msg.vehicles {
            let observed = observed_tires(msg, v);
            if observed.is_empty() {
                continue;
            }
            let key = (msg.camera.clone(), v.track);
            let id = self.bind(&key, &observed, msg.gps_ns);
            let Some(targets) = self.targets(&key, id, &observed) else {
                continue;
            };
            let mut touched = BTreeSet::new();
            for ((tire, side, p), target) in observed.into_iter().zip(targets) {
                let Some(veh) = self.vehicles.iter_mut().find(|x| x.id == target) else {
                    continue;
                };
                if touched.insert(target) {
                    *veh.classes.entry(v.class.clone()).or_default() += 1;
                    veh.cameras.insert(msg.camera.clone());
                }
                veh.observe((msg.camera.clone(), v.track, tire), side, p, &self.params);
            }
            for target in touched {
                self.merge_across(target, msg.gps_ns);
            }
        }
    }

    /// The vehicle camera track `key` is bound to: its binding while that
    /// vehicle is on the deck, else the vehicle nearest its `observed`
    /// tires within `gate_m` ([`Vehicle::distance`]), else a new one
    /// first seen at `t`.
    fn bind(&mut self, key: &(String, u64), observed: &[ObservedTire], t: i64) -> u64 {
        if let Some(&id) = self.bindings.get(key) {
            if self.vehicles.iter().any(|x| x.id == id) {
                return id;
            }
        }
        let tires: Vec<(Side, TirePoint)> = observed.iter().map(|o| (o.1, o.2)).collect();
        let near = self
            .vehicles
            .iter()
            .filter_map(|x| Some((x.id, x.distance(&tires)?)))
            .filter(|(_, d)| *d <= self.params.gate_m)
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let id = match near {
            Some((id, _)) => id,
            None => {
                let id = self.next_id;
                self.next_id += 1;
                self.vehicles.push(Vehicle {
                    id,
                    classes: BTreeMap::new(),
                    cameras: BTreeSet::new(),
                    slots: Vec::new(),
                    tire_slots: HashMap::new(),
                    v: [0.0; 2],
                    v_weight: 0.0,
                    v_time: t,
                    last_ns: t,
                    anchor: None,
                });
                self.first_seen.insert(id, t);
                id
            }
        };
        self.bindings.insert(key.clone(), id);
        id
    }

    /// The vehicle each of `observed` goes to: its track's vehicle `id`,
    /// or another for a tire far from it and on the other
    /// ([`Merger::stray_target`]); a track all of whose tires go to one
    /// other vehicle is bound to it. `None` if `id` is gone.
    fn targets(
        &mut self,
        key: &(String, u64),
        id: u64,
        observed: &[ObservedTire],
    ) -> Option<Vec<u64>> {
        // A node can give a track another vehicle's tires for a few
        // frames (seen under it while its own are still cut by the
        // frame): a tire far from the track's vehicle and on another
        // one goes to that one, and a track all of whose tires do
        // follows them.
        let own = self.vehicles.iter().find(|x| x.id == id)?;
        let targets: Vec<u64> = observed
            .iter()
            .map(|(_, side, p)| self.stray_target(own, *side, p).unwrap_or(id))
            .collect();
        if let Some(&other) = targets.first() {
            if other != id && targets.iter().all(|&t| t == other) {
                self.bindings.insert(key.clone(), other);
            }
        }
        Some(targets)
    }

    /// The vehicle a tire of a track bound to `own` belongs to instead:
    /// one within `gate_m` of it while `own`'s nearest tire is more than
    /// [`REBIND_GATES`] `gate_m` away; `None` when it is `own`'s.
    pub(super) fn stray_target(&self, own: &Vehicle, side: Side, p: &TirePoint) -> Option<u64> {
        let gate = self.params.gate_m;
        let one = [(side, *p)];
        if own.distance(&one).is_some_and(|d| d <= REBIND_GATES * gate) {
            return None;
        }
        self.vehicles
            .iter()
            .filter(|x| x.id != own.id)
            .filter_map(|x| Some((x.id, x.distance(&one)?)))
            .filter(|(_, d)| *d <= gate)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(other, _)| other)
    }

    /// A camera track seen first from far away can start a vehicle of its
    /// own; once it is clearly the same vehicle as one seen from the other
    /// shoulder, the two become one (the older id stays).
    pub(super) fn merge_across(&mut self, id: u64, t: i64) {
        let Some(i) = self.vehicles.iter().position(|v| v.id == id) else {
            return;
        };
        let gate = self.params.gate_m;
        let Some(j) = (0..self.vehicles.len())
            .find(|&j| j != i && self.vehicles[j].same_as(&self.vehicles[i], t, gate))
        else {
            return;
        };
        let (keep, gone) = if self.vehicles[j].id < id {
            (j, i)
        } else {
            (i, j)
        };
        let other = self.vehicles.remove(gone);
        let keep = if gone < keep { keep - 1 } else { keep };
        let (kid, gid) = (self.vehicles[keep].id, other.id);
        for b in self.bindings.values_mut() {
            if *b == gid {
                *b = kid;
            }
        }
        if let Some(first) = self.first_seen.remove(&gid) {
            let f = self.first_seen.entry(kid).or_insert(first);
            *f = (*f).min(first);
        }
        self.vehicles[keep].absorb(other);
    }
}

impl Vehicle {
    /// Mean distance of `tires` to this vehicle's nearest predicted tires,
    /// each to the nearer of: a slot of the same side (plain distance), or
    /// one of the other side (a camera on the other shoulder sees the other
    /// side): the same axle's tire on the far side is at the same X, and
    /// 1.2–3.0 m (a track width) to the north of an S tire, to the south of
    /// an N tire (distance: |ΔX|).
    pub(super) fn distance(&self, tires: &[(Side, TirePoint)]) -> Option<f64> {
        let mut sum = 0.0;
        for (side, p) in tires {
            let d = self
                .slots
                .iter()
                .filter_map(|s| {
                    let (x, y) = self.slot_at(s, p.t)?;
                    if s.side == Some(*side) {
                        return Some((x - p.x).hypot(y - p.y));
                    }
                    // Far-side slot: north minus south must be a track width.
                    let dy = if *side == Side::S { y - p.y } else { p.y - y };
                    TRACK_WIDTH_M.contains(&dy).then(|| (x - p.x).abs())
                })
                .min_by(f64::total_cmp)?;
            sum += d;
        }
        Some(sum / tires.len().max(1) as f64)
    }

    /// Whether `other` is this same vehicle: the same velocity (within
    /// 1.5 m/s) and its tires, carried to time `t`, where this vehicle's
    /// are (mean distance within `gate_m`, [`Vehicle::distance`]: on this
    /// vehicle's slots of the same side, or at their X a track width
    /// across). Fragments of one vehicle arise where a camera loses its
    /// track and starts another, a track is first seen far off, or the
    /// two shoulders see the two sides.
    pub(super) fn same_as(&self, other: &Vehicle, t: i64, gate_m: f64) -> bool {
        let dv = (self.v[0] - other.v[0]).hypot(self.v[1] - other.v[1]);
        if dv > 1.5 || self.v_weight <= 0.0 || other.v_weight <= 0.0 {
            return false;
        }
        let tires: Vec<(Side, TirePoint)> = other
            .slots
            .iter()
            .filter_map(|s| {
                let q = s.last?;
                let (x, y) = other.slot_at(s, t)?;
                Some((s.side?, TirePoint { t, x, y, ..q }))
            })
            .collect();
        self.distance(&tires).is_some_and(|d| d <= gate_m)
    }

    /// Whether the body of this vehicle at time `t` covers (`x`, `y`): the
    /// box of its slots seen at least [`BODY_MIN_HITS`] times, where
    /// predicted at `t` ([`Vehicle::slot_at`]), grown by
    /// [`BODY_MARGIN_M`].
    pub(super) fn covers(&self, t: i64, x: f64, y: f64) -> bool {
        let mut b = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for s in self.slots.iter().filter(|s| s.hits >= BODY_MIN_HITS) {
            if let Some((sx, sy)) = self.slot_at(s, t) {
                b = [b[0].min(sx), b[1].max(sx), b[2].min(sy), b[3].max(sy)];
            }
        }
        (b[0] - BODY_MARGIN_M..=b[1] + BODY_MARGIN_M).contains(&x)
            && (b[2] - BODY_MARGIN_M..=b[3] + BODY_MARGIN_M).contains(&y)
    }

    /// Whether most of this vehicle's observations lie within the body of
    /// one of `others` that was seen more ([`Vehicle::covers`]); whichever
    /// way either moves (a fragment's own velocity can be anything).
    pub(super) fn inside_another(&self, others: &[&Vehicle]) -> bool {
        let mine: usize = self.slots.iter().map(|s| s.hits).sum();
        let points: Vec<&TirePoint> = self
            .slots
            .iter()
            .flat_map(|s| s.bins.values().flatten())
            .collect();
        !points.is_empty()
            && others.iter().any(|o| {
                let theirs: usize = o.slots.iter().map(|s| s.hits).sum();
                if theirs <= mine || o.v_weight <= 0.0 {
                    return false;
                }
                let inside = points.iter().filter(|p| o.covers(p.t, p.x, p.y)).count();
                2 * inside >= points.len()
            })
    }

    /// Takes `other`'s slots and observations.
    pub(super) fn absorb(&mut self, other: Vehicle) {
        for (c, n) in other.classes {
            *self.classes.entry(c).or_default() += n;
        }
        self.cameras.extend(other.cameras);
        let total = self.v_weight + other.v_weight;
        if total > 0.0 {
            for i in 0..2 {
                self.v[i] = (self.v[i] * self.v_weight + other.v[i] * other.v_weight) / total;
            }
        }
        self.v_weight = total;
        // The other's slots, placed from its anchor, are placed from this
        // one's (or this one takes the other's anchor).
        let t = self.last_ns.max(other.last_ns);
        let mut slots = other.slots;
        match (self.anchor, other.anchor) {
            (Some(a), Some(b)) => {
                let (ax, ay) = self.carry(a.t, a.x, a.y, t);
                let (bx, by) = self.carry(b.t, b.x, b.y, t);
                for s in &mut slots {
                    if let Some(o) = s.offset.as_mut() {
                        o[0] += bx - ax;
                        o[1] += by - ay;
                    }
                }
            }
            (None, Some(b)) => {
                let (bx, by) = self.carry(b.t, b.x, b.y, t);
                self.anchor = Some(Anchor { t, x: bx, y: by });
                let v = self.v;
                for s in &mut self.slots {
                    s.offset = s.last.map(|q| {
                        let dt = (t - q.t) as f64 * 1e-9;
                        [q.x + v[0] * dt - bx, q.y + v[1] * dt - by]
                    });
                    s.offset_n = usize::from(s.offset.is_some());
                }
            }
            _ => {}
        }
        let offset = self.slots.len();
        self.tire_slots.extend(
            other
                .tire_slots
                .into_iter()
                .map(|(k, (i, seen))| (k, (i + offset, seen))),
        );
        self.slots.extend(slots);
        self.last_ns = self.last_ns.max(other.last_ns);
    }
}
