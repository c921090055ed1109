//! From aligned camera messages to fused tire points per vehicle.
//!
//! Pure: messages come in event-time order (from [`crate::align`]), fused
//! records go out; nothing reads a clock or does I/O.
//!
//! - **Vehicles.** Each camera track (camera, track id) is bound, when it
//!   first shows tire points on the deck, to the global vehicle whose
//!   predicted tires are nearest (mean distance from each observed tire to
//!   the vehicle's nearest predicted tire of the same side, within
//!   `gate_m`), or starts a new vehicle. A binding is kept for the track's
//!   life, so two trucks passing each other cannot swap through the
//!   association: a camera track would have to swap first. Only a tire
//!   more than `REBIND_GATES` gates from its track's vehicle and within
//!   the gate of another goes to that one, and a track all of whose tires
//!   do is bound to it (a node's track of a truck can show another truck's
//!   tires, seen under its body, while its own are still cut by the
//!   frame). Two vehicles
//!   that turn out to be one — moving alike, their tires where each
//!   other's are — become one (a camera lost its track and started
//!   another, a track first seen far off, the two shoulders' views of one
//!   truck).
//! - **Tire slots.** Within a vehicle, each side's tires are slots. A
//!   node tracks each tire within its vehicle (the message's `tire` id),
//!   so a camera's tire, once in a slot, stays in it; a tire new to the
//!   vehicle joins the slot whose predicted position is nearest (within
//!   `slot_gate_m`, among slots no other tire of the same camera track
//!   holds), or starts one. (Nearest alone would not do while the
//!   velocity is still unknown: at 80 km/h a tandem's rear tire moves
//!   0.74 m a frame, to within 0.56 m of where the tire ahead of it was.) The vehicle is rigid: every
//!   slot moves with the vehicle's one velocity, estimated from all slots'
//!   consecutive observations (inverse-variance weighted, forgotten over
//!   about a second, so that lane changes and speed changes are followed),
//!   and, once that is known, sits at an offset from one anchor point
//!   that every tire seen corrects ([`Vehicle::slot_at`]): a slot unseen
//!   for seconds (one side hidden behind a truck passing) is predicted
//!   from the tires seen meanwhile, not from its own last sighting.
//! - **Fusion.** Output times are a grid of `period_ns` on GPS time. For
//!   each vehicle, grid time and slot, the observations within half a
//!   period are carried to the grid time along the vehicle's velocity and
//!   fused by their inverse covariances (plus the timing uncertainty times
//!   the speed, along X).
//! - **Axles.** Assigned when the passage is written, when the direction
//!   is known: the slots of both sides — placed along the vehicle by their
//!   differences in X while seen at the same time — are clustered along
//!   the direction of travel, front first.
//! - A vehicle not observed for `idle_ns` has left: its passage is
//!   complete and returned by [`Merger::poll`], each tire's series
//!   smoothed ([`crate::smooth`]), with its summary
//!   ([`Passage::summary`]: direction, lanes, speed profile, axles). One
//!   seen for less than `min_passage_ns`, or with no tire followed
//!   steadily, is a false detection and is dropped
//!   ([`Merger::take_dropped`] says which and why).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::message::{
    PassageMessage, SpeedSample, TiresMessage, PASSAGE_FORMAT, PASSAGE_VERSION,
};
use deckwatch_proto::Side;

use crate::smooth::{smooth_passage, SmoothParams};

/// Tires further apart than this along the vehicle are on different axles
/// (the closest axles of a tandem are about 1.3 m apart).
const AXLE_GAP_M: f64 = 0.7;

/// The default [`MergeParams::systematic_sigma_m`] (m).
pub const SYSTEMATIC_SIGMA_M: f64 = 0.03;

/// How far off its side's line of tires a slot may be (m).
const LATERAL_TOLERANCE_M: f64 = 0.4;

/// A side's line of tires at a grid bin is the median Y of its slots
/// within this many bins (1 s at 30 Hz): the line moves with a lane
/// change.
const LINE_WINDOW_BINS: i64 = 30;

/// Slots never seen in the same grid bin are placed relative to each other
/// from sightings at most this many bins apart.
const LINK_BINS: i64 = 30;

/// No vehicle on the deck is faster than this (m/s): how far a tire may
/// have moved while its vehicle's velocity is unknown.
const MAX_SPEED_M_S: f64 = 45.0;

/// A node's tire id keeps its slot while seen within this (ns).
const TIRE_MEMORY_NS: i64 = 500_000_000;

/// A sibling tire seen within this (ns) holds its slot against others.
const SIBLING_NS: i64 = 100_000_000;

/// Time constant of the velocity estimate's memory (s).
const VELOCITY_MEMORY_S: f64 = 1.0;

/// The lateral distance between a vehicle's N and S tires of one axle.
const TRACK_WIDTH_M: std::ops::RangeInclusive<f64> = 1.2..=3.0;

/// Settings of the merge.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeParams {
    /// A new camera track joins a vehicle within this mean tire distance.
    pub gate_m: f64,
    /// A tire joins a slot of its vehicle within this distance.
    pub slot_gate_m: f64,
    /// Output grid period (GPS ns).
    pub period_ns: i64,
    /// A vehicle unseen this long has left.
    pub idle_ns: i64,
    /// Slots seen fewer times than this are dropped from the passage
    /// (false tire detections).
    pub min_slot_hits: usize,
    /// A vehicle seen for less than this (ns, first to last observation)
    /// is dropped as a false detection ([`Merger::take_dropped`]): a truck
    /// at 80 km/h stays about a second in one camera's view.
    pub min_passage_ns: i64,
    /// Smoothing of completed passages; `None`: the fused points as they
    /// are.
    pub smooth: Option<SmoothParams>,
    /// The contact points' systematic error (1σ, m, each axis), added in
    /// quadrature to every written point's σ: the fused σ shrinks with
    /// every camera and frame averaged, the cameras' common bias does not
    /// (a mask's reach into the road, `node/README.md`), and a digital twin
    /// weighting by the σ needs them honest.
    pub systematic_sigma_m: f64,
}

impl Default for MergeParams {
    fn default() -> Self {
        Self {
            gate_m: 1.5,
            slot_gate_m: 0.8,
            period_ns: 33_333_333,
            idle_ns: 2_000_000_000,
            min_slot_hits: 3,
            min_passage_ns: 500_000_000,
            smooth: Some(SmoothParams::default()),
            systematic_sigma_m: SYSTEMATIC_SIGMA_M,
        }
    }
}

/// A tire as a node tracks it: (camera, camera track, tire id).
type TireKey = (String, u64, u32);

#[derive(Debug, Clone, Copy)]
struct TirePoint {
    t: i64,
    x: f64,
    y: f64,
    cov: [[f64; 2]; 2],
    /// Timing 1σ (s).
    sigma_t: f64,
    /// The node's tire that made it ([`tire_tag`]).
    tire: u64,
}

/// A node's tire (camera, camera track, tire id) as one number.
fn tire_tag(camera: &str, track: u64, tire: u32) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (camera, track, tire).hash(&mut h);
    h.finish()
}

/// The width of the kernel (m) of the density of pieces along the
/// vehicle whose peaks are the axles ([`axle_centres`]).
const AXLE_KERNEL_M: f64 = 0.15;

/// The density's sampling along the vehicle (m).
const AXLE_GRID_M: f64 = 0.02;

/// A piece joins an axle within this distance along the vehicle (m): half
/// a tandem's 1.3 m less a margin. Farther, it is between axles, a false
/// detection (a mask of two tires, of the truck passing), and is left out.
const AXLE_JOIN_M: f64 = 0.5;

#[derive(Debug, Clone, Default)]
struct Slot {
    side: Option<Side>,
    /// Last observation: for the velocity, and for prediction while the
    /// vehicle's velocity is unknown.
    last: Option<TirePoint>,
    /// Where the slot sits relative to its vehicle's anchor (m, X and Y),
    /// once the velocity is known ([`Vehicle::slot_at`]).
    offset: Option<[f64; 2]>,
    /// Updates of `offset` so far.
    offset_n: usize,
    /// The most precise observation (smallest covariance trace): where the
    /// slot sits on the vehicle, for numbering the axles.
    best: Option<TirePoint>,
    /// Observations by grid index.
    bins: BTreeMap<i64, Vec<TirePoint>>,
    hits: usize,
}

/// A slot whose own velocity differs from its vehicle's by more than this
/// (m/s) is not a tire of it (a rigid vehicle's tires move alike): a false
/// detection standing still, a tire of another vehicle.
const SLOT_SPEED_TOLERANCE: f64 = 1.5;

/// A slot's own velocity is measured over at least this many observations
/// spanning at least [`SLOT_SPEED_SPAN_NS`].
const SLOT_SPEED_MIN_POINTS: usize = 10;
const SLOT_SPEED_SPAN_NS: i64 = 300_000_000;

impl Slot {
    /// The slot's own velocity: least-squares slopes of its X and Y over
    /// time; `None` with too few observations or too short a span.
    fn velocity(&self) -> Option<[f64; 2]> {
        let pts: Vec<&TirePoint> = self.bins.values().flatten().collect();
        let (first, last) = (pts.first()?.t, pts.last()?.t);
        if pts.len() < SLOT_SPEED_MIN_POINTS || last - first < SLOT_SPEED_SPAN_NS {
            return None;
        }
        let n = pts.len() as f64;
        let ts: Vec<f64> = pts.iter().map(|p| (p.t - first) as f64 * 1e-9).collect();
        let mt = ts.iter().sum::<f64>() / n;
        let stt: f64 = ts.iter().map(|t| (t - mt) * (t - mt)).sum();
        let slope = |f: &dyn Fn(&TirePoint) -> f64| {
            let m = pts.iter().map(|p| f(p)).sum::<f64>() / n;
            pts.iter()
                .zip(&ts)
                .map(|(p, t)| (t - mt) * (f(p) - m))
                .sum::<f64>()
                / stt
        };
        (stt > 0.0).then(|| [slope(&|p| p.x), slope(&|p| p.y)])
    }

    /// The slot's observations cut by the node tire that made them, each a
    /// slot of its own (side, bins, best and hits).
    fn pieces(&self) -> Vec<Slot> {
        let mut by: BTreeMap<u64, Slot> = BTreeMap::new();
        for (&b, pts) in &self.bins {
            for p in pts {
                let s = by.entry(p.tire).or_insert_with(|| Slot {
                    side: self.side,
                    ..Slot::default()
                });
                s.add(b, *p);
            }
        }
        by.into_values().collect()
    }

    /// Takes observation `p` into grid bin `bin`.
    fn add(&mut self, bin: i64, p: TirePoint) {
        let trace = |q: &TirePoint| q.cov[0][0] + q.cov[1][1];
        if self.best.is_none_or(|b| trace(&p) < trace(&b)) {
            self.best = Some(p);
        }
        self.hits += 1;
        self.bins.entry(bin).or_default().push(p);
    }

    /// The median Y of the slot's observations in each of its bins.
    fn bin_y(&self) -> impl Iterator<Item = (i64, f64)> + '_ {
        self.bins
            .iter()
            .filter_map(|(&b, pts)| median(pts.iter().map(|p| p.y).collect()).map(|y| (b, y)))
    }

    /// The slot's distance across from its side's `line` (bin → Y): the
    /// median over its bins; `None` where the line is unknown.
    fn off_line(&self, line: &BTreeMap<i64, f64>) -> Option<f64> {
        median(
            self.bin_y()
                .filter_map(|(b, y)| line.get(&b).map(|l| y - l))
                .collect(),
        )
    }
}

/// The median of `xs`; `None` when empty.
fn median(mut xs: Vec<f64>) -> Option<f64> {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied()
}

/// A side's line of tires at each bin where its slots are seen: the
/// median Y of the side's slots within ±[`LINE_WINDOW_BINS`].
fn side_line(slots: &[&Slot], side: Side) -> BTreeMap<i64, f64> {
    let mut ys: Vec<(i64, f64)> = slots
        .iter()
        .filter(|s| s.side == Some(side))
        .flat_map(|s| s.bin_y())
        .collect();
    ys.sort_by_key(|p| p.0);
    let bins: BTreeSet<i64> = ys.iter().map(|p| p.0).collect();
    bins.into_iter()
        .filter_map(|b| {
            let lo = ys.partition_point(|p| p.0 < b - LINE_WINDOW_BINS);
            let hi = ys.partition_point(|p| p.0 <= b + LINE_WINDOW_BINS);
            median(ys[lo..hi].iter().map(|p| p.1).collect()).map(|y| (b, y))
        })
        .collect()
}

/// A point moving with a vehicle: (time ns, X, Y).
#[derive(Debug, Clone, Copy)]
struct Anchor {
    t: i64,
    x: f64,
    y: f64,
}

/// The share of a slot's innovation the anchor takes, once the slot's
/// offset is known: the vehicle's common motion error (its velocity's)
/// is corrected by every tire seen; the slot's own error by the rest.
const ANCHOR_GAIN: f64 = 0.3;

/// A slot's offset from the anchor is the mean of its last this many
/// innovations (at several cameras and 30 fps, well under a second: the
/// offsets follow the small turn of a lane change).
const OFFSET_MEMORY: usize = 30;

#[derive(Debug, Clone)]
struct Vehicle {
    id: u64,
    classes: BTreeMap<String, usize>,
    cameras: BTreeSet<String>,
    slots: Vec<Slot>,
    /// (camera, camera track, node tire id) → (slot, when last seen).
    tire_slots: HashMap<TireKey, (usize, i64)>,
    /// Velocity estimate (m/s) with its weight sum, forgotten with a time
    /// constant of [`VELOCITY_MEMORY_S`] (vehicles change lanes and speed).
    v: [f64; 2],
    v_weight: f64,
    v_time: i64,
    last_ns: i64,
    /// The rigid body: a point moving with the vehicle, from which each
    /// slot sits at its `offset` (set once the velocity is known).
    anchor: Option<Anchor>,
}

impl Vehicle {
    fn predict(&self, p: &TirePoint, t: i64) -> (f64, f64) {
        self.carry(p.t, p.x, p.y, t)
    }

    /// The point (`x`, `y`) at time `from` carried along the velocity to `t`.
    fn carry(&self, from: i64, x: f64, y: f64, t: i64) -> (f64, f64) {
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
    fn slot_at(&self, s: &Slot, t: i64) -> Option<(f64, f64)> {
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
    fn track_body(&mut self, i: usize, p: &TirePoint) {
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

    /// Mean distance of `tires` to this vehicle's nearest predicted tires,
    /// each to the nearer of: a slot of the same side (plain distance), or
    /// one of the other side (a camera on the other shoulder sees the other
    /// side): the same axle's tire on the far side is at the same X, and
    /// 1.2–3.0 m (a track width) to the north of an S tire, to the south of
    /// an N tire (distance: |ΔX|).
    fn distance(&self, tires: &[(Side, TirePoint)]) -> Option<f64> {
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

    fn observe(&mut self, key: TireKey, side: Side, p: TirePoint, params: &MergeParams) {
        let previous = self
            .tire_slots
            .get(&key)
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
        let i = match known.or(best.map(|b| b.0)) {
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
        // Rigid motion: every slot's displacement updates the one velocity.
        // (From the slot's last sighting, whichever camera's: the same
        // tire seen by two cameras at once weighs little, dt² / var.)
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
        self.track_body(i, &p);
        let bin = (p.t + params.period_ns / 2).div_euclid(params.period_ns);
        let s = &mut self.slots[i];
        s.add(bin, p);
        s.last = Some(p);
        self.last_ns = self.last_ns.max(p.t);
    }

    /// Whether `other` is this same vehicle: the same velocity (within
    /// 1.5 m/s) and its tires, carried to time `t`, where this vehicle's
    /// are (mean distance within `gate_m`, [`Vehicle::distance`]: on this
    /// vehicle's slots of the same side, or at their X a track width
    /// across). Fragments of one vehicle arise where a camera loses its
    /// track and starts another, a track is first seen far off, or the
    /// two shoulders see the two sides.
    fn same_as(&self, other: &Vehicle, t: i64, gate_m: f64) -> bool {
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
    fn covers(&self, t: i64, x: f64, y: f64) -> bool {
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
    fn inside_another(&self, others: &[&Vehicle]) -> bool {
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
    fn absorb(&mut self, other: Vehicle) {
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

    /// The velocity over the whole passage: per axis, the median of the
    /// slots' own velocities ([`Slot::velocity`]) weighted by their hits;
    /// the running estimate if no slot has one. (The running estimate
    /// forgets within a second, and a vehicle's last sightings are often
    /// far off: at the end of `t09`'s westbound truck it read 2.5 m/s
    /// for 4.4.)
    fn passage_velocity(&self) -> [f64; 2] {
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

    fn class(&self) -> String {
        self.classes
            .iter()
            .max_by_key(|(_, n)| **n)
            .map_or_else(|| "vehicle".into(), |(c, _)| c.clone())
    }

    /// The fused records of the whole passage. Slots seen rarely (fewer
    /// than `min_slot_hits`, or than a fifth of the best slot's hits) are
    /// dropped as false detections; the rest are cut into pieces, one per
    /// node tire: a slot can hold different tires at different times (a
    /// side hidden for seconds comes back to slots others took meanwhile;
    /// the nodes' tire ids are not the merge's), a node's tire is one
    /// tire. Pieces off their side's line of tires or moving unlike the
    /// vehicle ([`SLOT_SPEED_TOLERANCE`]) are dropped. The rest, placed
    /// along the vehicle ([`Vehicle::along`]), are clustered into axles
    /// along the direction of travel ([`axle_centres`]), both sides
    /// together, so that an axle's N and S tires get the same number and a
    /// tire split over two slots is one again; every piece joins the axle
    /// nearest it, within [`AXLE_JOIN_M`].
    fn records(&self, params: &MergeParams) -> Vec<FusedRecord> {
        let dir = if self.v[0] >= 0.0 { 1.0 } else { -1.0 };
        let class = self.class();
        let best = self.slots.iter().map(|s| s.hits).max().unwrap_or(0);
        let floor = params.min_slot_hits.max(best / 5);
        let frequent: Vec<&Slot> = self.slots.iter().filter(|s| s.hits >= floor).collect();
        // A side's outer tires lie on one line along the vehicle: a piece
        // off that line (the median of the side's slots) by more than
        // LATERAL_TOLERANCE_M is something else (an inner tire, a shadow).
        // A piece's Y is its observations' median: the most precise single
        // one can be far off (a near-range mask).
        // The line moves with the vehicle (a lane change moves it metres):
        // at each bin it is the median of the side's slots within
        // LINE_WINDOW_BINS, and a piece's distance from it the median over
        // its bins.
        let (line_n, line_s) = (side_line(&frequent, Side::N), side_line(&frequent, Side::S));
        let pieces: Vec<Slot> = frequent
            .iter()
            .flat_map(|s| s.pieces())
            .filter(|s| {
                let line = if s.side == Some(Side::N) {
                    &line_n
                } else {
                    &line_s
                };
                s.off_line(line)
                    .is_some_and(|d| d.abs() <= LATERAL_TOLERANCE_M)
            })
            .filter(|s| {
                s.velocity().is_none_or(|v| {
                    (v[0] - self.v[0]).hypot(v[1] - self.v[1]) <= SLOT_SPEED_TOLERANCE
                })
            })
            .collect();
        let refs: Vec<&Slot> = pieces.iter().collect();
        let along = self.along(&refs, dir, params.period_ns);
        let mut placed: Vec<(f64, &Slot)> = pieces
            .iter()
            .zip(along)
            .filter_map(|(s, a)| Some((a?, s)))
            .collect();
        placed.sort_by(|a, b| b.0.total_cmp(&a.0));
        let centres = axle_centres(&placed);
        // (axle, side) → the bins of every piece there.
        let mut axles: BTreeMap<(u32, Side), BTreeMap<i64, Vec<TirePoint>>> = BTreeMap::new();
        for (along, piece) in placed {
            let nearest = centres
                .iter()
                .enumerate()
                .map(|(k, c)| (k, (c - along).abs()))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let (Some((axle, d)), Some(side)) = (nearest, piece.side) else {
                continue;
            };
            if d > AXLE_JOIN_M {
                continue;
            }
            let bins = axles.entry((axle as u32, side)).or_default();
            for (&b, pts) in &piece.bins {
                bins.entry(b).or_default().extend(pts.iter().copied());
            }
        }
        let mut out = Vec::new();
        for ((axle, side), bins) in &axles {
            for (&bin, pts) in bins {
                let t = bin * params.period_ns;
                if let Some((x, y, sx, sy)) = self.fuse(pts, t) {
                    out.push(FusedRecord {
                        time_ns: t,
                        vehicle: self.id,
                        class: class.clone(),
                        axle: *axle,
                        side: *side,
                        x,
                        y,
                        sigma_x: sx,
                        sigma_y: sy,
                    });
                }
            }
        }
        out.sort_by_key(|r| (r.time_ns, r.axle, r.side));
        out
    }

    /// Where each slot sits along the vehicle (m, in the direction of
    /// travel `dir`, ±1), from the slots' simultaneous observations: for
    /// each pair of slots seen in the same grid bins, the median of their
    /// X difference there, weighted by the number of such bins; the
    /// positions are the weighted least-squares solution of all pairs'
    /// differences (one per group of slots linked by such pairs, fixed at
    /// one slot). Two slots never seen in the same bin are linked, with a
    /// small weight, by their sightings nearest in time, if at most
    /// [`LINK_BINS`] apart, the earlier carried along the velocity. A group, or a slot alone, is placed by its slots' most
    /// precise observations carried along the vehicle's mean velocity to a
    /// common time — the way every slot would be placed without the pairs,
    /// whose error grows with the time between the observations (a 0.1 m/s
    /// error in the mean speed is 1.5 m over 15 s of a slow truck). `None`
    /// for a slot with no observation.
    fn along(&self, slots: &[&Slot], dir: f64, period_ns: i64) -> Vec<Option<f64>> {
        let n = slots.len();
        // Each slot's mean X per bin, carried to the bin's time.
        let xs: Vec<BTreeMap<i64, f64>> = slots
            .iter()
            .map(|s| {
                s.bins
                    .iter()
                    .map(|(&b, pts)| {
                        let t = b * period_ns;
                        let sum: f64 = pts.iter().map(|p| self.predict(p, t).0).sum();
                        (b, sum / pts.len().max(1) as f64)
                    })
                    .collect()
            })
            .collect();
        // (i, j, median of a_i - a_j, weight).
        let mut pairs = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let mut d: Vec<f64> = xs[i]
                    .iter()
                    .filter_map(|(b, xi)| Some((xi - xs[j].get(b)?) * dir))
                    .collect();
                if !d.is_empty() {
                    d.sort_by(f64::total_cmp);
                    pairs.push((i, j, d[d.len() / 2], d.len() as f64));
                    continue;
                }
                // Never seen together (a tire whose slot changed, a track
                // lost and started again): their sightings nearest in time,
                // if within LINK_BINS, carried along the velocity.
                let near = xs[i]
                    .iter()
                    .filter_map(|(&bi, &xi)| {
                        let after = xs[j].range(bi..).next();
                        let before = xs[j].range(..bi).next_back();
                        [after, before]
                            .into_iter()
                            .flatten()
                            .map(|(&bj, &xj)| ((bj - bi).abs(), bi, xi, bj, xj))
                            .min_by_key(|c| c.0)
                    })
                    .min_by_key(|c| c.0);
                if let Some((gap, bi, xi, bj, xj)) = near.filter(|c| c.0 <= LINK_BINS) {
                    let dt = (bj - bi) as f64 * period_ns as f64 * 1e-9;
                    let d = (xi + self.v[0] * dt - xj) * dir;
                    pairs.push((i, j, d, 1.0 / (1 + gap) as f64));
                }
            }
        }
        let fallback: Vec<Option<f64>> = slots
            .iter()
            .map(|s| Some(self.predict(s.best.as_ref()?, self.last_ns).0 * dir))
            .collect();
        let mut linked = vec![Vec::new(); n];
        for &(i, j, _, _) in &pairs {
            linked[i].push(j);
            linked[j].push(i);
        }
        let mut out = vec![None; n];
        let mut grouped = vec![false; n];
        for start in 0..n {
            if grouped[start] {
                continue;
            }
            // The slots linked to `start`.
            let mut members = vec![start];
            grouped[start] = true;
            let mut k = 0;
            while k < members.len() {
                for &other in &linked[members[k]] {
                    if !grouped[other] {
                        grouped[other] = true;
                        members.push(other);
                    }
                }
                k += 1;
            }
            let local = solve_offsets(&members, &pairs);
            let shifts: Vec<f64> = members
                .iter()
                .zip(&local)
                .filter_map(|(&m, a)| Some(fallback[m]? - a))
                .collect();
            if shifts.is_empty() {
                continue;
            }
            let shift = shifts.iter().sum::<f64>() / shifts.len() as f64;
            for (&m, a) in members.iter().zip(&local) {
                out[m] = Some(a + shift);
            }
        }
        out
    }

    /// Inverse-covariance fusion of `pts` carried to time `t`.
    fn fuse(&self, pts: &[TirePoint], t: i64) -> Option<(f64, f64, f64, f64)> {
        let mut info = [[0.0f64; 2]; 2];
        let mut vec = [0.0f64; 2];
        for p in pts {
            let (x, y) = self.predict(p, t);
            let dt = (t - p.t) as f64 * 1e-9;
            let speed2 = self.v[0] * self.v[0] + self.v[1] * self.v[1];
            // Timing error moves the point along the motion.
            let tv = speed2 * p.sigma_t * p.sigma_t;
            let ux = if speed2 > 0.0 {
                self.v[0] * self.v[0] / speed2
            } else {
                1.0
            };
            let uy = 1.0 - ux;
            let c = [
                [p.cov[0][0] + tv * ux + 1e-8 * dt.abs(), p.cov[0][1]],
                [p.cov[1][0], p.cov[1][1] + tv * uy + 1e-8 * dt.abs()],
            ];
            let det = c[0][0] * c[1][1] - c[0][1] * c[1][0];
            if !(det.is_finite() && det > 0.0) {
                continue;
            }
            let inv = [
                [c[1][1] / det, -c[0][1] / det],
                [-c[1][0] / det, c[0][0] / det],
            ];
            for i in 0..2 {
                for j in 0..2 {
                    info[i][j] += inv[i][j];
                }
            }
            vec[0] += inv[0][0] * x + inv[0][1] * y;
            vec[1] += inv[1][0] * x + inv[1][1] * y;
        }
        let det = info[0][0] * info[1][1] - info[0][1] * info[1][0];
        if !(det.is_finite() && det > 0.0) {
            return None;
        }
        let cov = [
            [info[1][1] / det, -info[0][1] / det],
            [-info[1][0] / det, info[0][0] / det],
        ];
        let x = cov[0][0] * vec[0] + cov[0][1] * vec[1];
        let y = cov[1][0] * vec[0] + cov[1][1] * vec[1];
        Some((x, y, cov[0][0].sqrt(), cov[1][1].sqrt()))
    }
}

/// The axles' places along the vehicle, front first, from the `placed`
/// pieces (along, piece): the peaks of the pieces' density along the
/// vehicle (a Gaussian kernel of [`AXLE_KERNEL_M`] per piece, weighted by
/// its observations), the lower of two peaks within [`AXLE_GAP_M`] left
/// out, and a peak whose pieces (those within [`AXLE_JOIN_M`]) hold under
/// a fifth of the best peak's observations taken for false detections;
/// each place the weighted mean of its pieces. A density, not the gaps
/// between pieces: a few pieces between a tandem's axles (masks of both
/// tires, seen far off) would chain the two into one.
fn axle_centres(placed: &[(f64, &Slot)]) -> Vec<f64> {
    let (Some(hi), Some(lo)) = (placed.first().map(|p| p.0), placed.last().map(|p| p.0)) else {
        return Vec::new();
    };
    let density = |a: f64| -> f64 {
        placed
            .iter()
            .map(|(x, s)| s.hits as f64 * (-0.5 * ((a - x) / AXLE_KERNEL_M).powi(2)).exp())
            .sum()
    };
    let steps = ((hi - lo) / AXLE_GRID_M).ceil() as usize + 2;
    let grid: Vec<(f64, f64)> = (0..=steps)
        .map(|k| {
            let a = lo - AXLE_GRID_M + k as f64 * AXLE_GRID_M;
            (a, density(a))
        })
        .collect();
    let mut peaks: Vec<(f64, f64)> = grid
        .windows(3)
        .filter(|w| w[1].1 > w[0].1 && w[1].1 >= w[2].1)
        .map(|w| w[1])
        .collect();
    // Highest first; a peak within AXLE_GAP_M of a higher one is part of it.
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut kept: Vec<f64> = Vec::new();
    for (a, _) in peaks {
        if kept.iter().all(|k| (k - a).abs() > AXLE_GAP_M) {
            kept.push(a);
        }
    }
    // Each peak's pieces: Σ hits · along, Σ hits.
    let mut mass = vec![(0.0, 0.0); kept.len()];
    for (x, s) in placed {
        let nearest = kept
            .iter()
            .enumerate()
            .map(|(k, c)| (k, (c - x).abs()))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, _)) = nearest.filter(|n| n.1 <= AXLE_JOIN_M) {
            mass[k].0 += s.hits as f64 * x;
            mass[k].1 += s.hits as f64;
        }
    }
    let most = mass.iter().map(|m| m.1).fold(0.0, f64::max);
    let mut centres: Vec<f64> = mass
        .into_iter()
        .filter(|m| m.1 > 0.0 && m.1 >= most / 5.0)
        .map(|m| m.0 / m.1)
        .collect();
    centres.sort_by(|a, b| b.total_cmp(a));
    centres
}

/// The weighted least-squares positions of `members` (slot indices) from
/// pairwise differences `(i, j, a_i - a_j, weight)`, the first member at 0:
/// the normal equations (the weighted graph Laplacian, the first row
/// replaced by the gauge), solved by LU. The members are linked, so the
/// system is regular; zeros if it is not.
fn solve_offsets(members: &[usize], pairs: &[(usize, usize, f64, f64)]) -> Vec<f64> {
    let m = members.len();
    let index: HashMap<usize, usize> = members.iter().enumerate().map(|(k, &i)| (i, k)).collect();
    let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
    let mut b = nalgebra::DVector::<f64>::zeros(m);
    for &(i, j, d, w) in pairs {
        let (Some(&p), Some(&q)) = (index.get(&i), index.get(&j)) else {
            continue;
        };
        a[(p, p)] += w;
        a[(q, q)] += w;
        a[(p, q)] -= w;
        a[(q, p)] -= w;
        b[p] += w * d;
        b[q] -= w * d;
    }
    a.row_mut(0).fill(0.0);
    a[(0, 0)] = 1.0;
    b[0] = 0.0;
    a.lu()
        .solve(&b)
        .map_or_else(|| vec![0.0; m], |x| x.iter().copied().collect())
}

/// A completed passage.
#[derive(Debug, Clone, PartialEq)]
pub struct Passage {
    pub vehicle: u64,
    pub class: String,
    /// Mean velocity (m/s, X and Y).
    pub velocity: [f64; 2],
    pub first_ns: i64,
    pub last_ns: i64,
    /// The fused (and, by default, smoothed) tire points, in time order.
    pub records: Vec<FusedRecord>,
    /// The vehicle's velocity per output time (smoothed: mean over its
    /// tires; otherwise empty).
    pub velocities: Vec<(i64, [f64; 2])>,
    /// Cameras whose observations went into it.
    pub cameras: Vec<String>,
}

/// A vehicle astride the centre line within this (m) is in lane `C`.
const CENTRE_LANE_HALF_WIDTH_M: f64 = 1.0;

/// Entry and exit lanes are taken over this span of the passage's start
/// and end (ns).
const LANE_SPAN_NS: i64 = 500_000_000;

/// The speed profile's sampling (ns).
const SPEED_STEP_NS: i64 = 500_000_000;

impl Passage {
    /// Axles written (highest axle index + 1).
    pub fn axles(&self) -> u32 {
        self.records.iter().map(|r| r.axle + 1).max().unwrap_or(0)
    }

    /// Mean distance from each axle to the next (m): over the times both
    /// have a point on the same side (`None`: never).
    pub fn axle_spacing(&self) -> Vec<Option<f64>> {
        let mut at: BTreeMap<(i64, Side), BTreeMap<u32, (f64, f64)>> = BTreeMap::new();
        for r in &self.records {
            at.entry((r.time_ns, r.side))
                .or_default()
                .insert(r.axle, (r.x, r.y));
        }
        (1..self.axles())
            .map(|a| {
                let (mut sum, mut n) = (0.0, 0usize);
                for axles in at.values() {
                    if let (Some(p), Some(q)) = (axles.get(&(a - 1)), axles.get(&a)) {
                        sum += (p.0 - q.0).hypot(p.1 - q.1);
                        n += 1;
                    }
                }
                (n > 0).then(|| sum / n as f64)
            })
            .collect()
    }

    /// The vehicle's mean Y over `[from, to]`: axle centres where both of
    /// an axle's tires are there, otherwise the mean of the tires seen.
    fn centre_y(&self, from: i64, to: i64) -> Option<f64> {
        let mut by: BTreeMap<(i64, u32), [Option<f64>; 2]> = BTreeMap::new();
        for r in self
            .records
            .iter()
            .filter(|r| (from..=to).contains(&r.time_ns))
        {
            by.entry((r.time_ns, r.axle)).or_default()[usize::from(r.side == Side::S)] = Some(r.y);
        }
        let centres: Vec<f64> = by
            .values()
            .filter_map(|s| Some((s[0]? + s[1]?) / 2.0))
            .collect();
        let ys: Vec<f64> = if centres.is_empty() {
            by.values().flatten().flatten().copied().collect()
        } else {
            centres
        };
        (!ys.is_empty()).then(|| ys.iter().sum::<f64>() / ys.len() as f64)
    }

    /// The passage record published on `fused/vehicles`.
    pub fn summary(&self, bridge: &str) -> PassageMessage {
        let entry = self.records.first().map_or(self.first_ns, |r| r.time_ns);
        let exit = self.records.last().map_or(self.last_ns, |r| r.time_ns);
        let lane = |y: f64| {
            if y.abs() <= CENTRE_LANE_HALF_WIDTH_M {
                "C"
            } else if y > 0.0 {
                "N"
            } else {
                "S"
            }
        };
        let y_entry = self.centre_y(entry, entry + LANE_SPAN_NS);
        let y_exit = self.centre_y(exit - LANE_SPAN_NS, exit);
        let speeds: Vec<(i64, f64)> = if self.velocities.is_empty() {
            vec![(entry, self.velocity[0].hypot(self.velocity[1]))]
        } else {
            self.velocities
                .iter()
                .map(|(t, v)| (*t, v[0].hypot(v[1])))
                .collect()
        };
        let mut profile = Vec::new();
        let mut next = i64::MIN;
        for &(t, s) in &speeds {
            if t >= next {
                profile.push(SpeedSample {
                    time_ns: t,
                    speed_m_s: s,
                });
                next = t + SPEED_STEP_NS;
            }
        }
        PassageMessage {
            format: PASSAGE_FORMAT.into(),
            version: PASSAGE_VERSION.to_string(),
            bridge: bridge.into(),
            vehicle: self.vehicle,
            class: self.class.clone(),
            direction: if self.velocity[0] >= 0.0 { "E" } else { "W" }.into(),
            lane_entry: y_entry.map(|y| lane(y).into()),
            lane_exit: y_exit.map(|y| lane(y).into()),
            y_entry_m: y_entry,
            y_exit_m: y_exit,
            entry_ns: entry,
            exit_ns: exit,
            speed_m_s: speeds.iter().map(|s| s.1).sum::<f64>() / speeds.len().max(1) as f64,
            speed_profile: profile,
            axles: self.axles(),
            axle_spacing_m: self.axle_spacing(),
            cameras: self.cameras.clone(),
            points: self.records.len() as u64,
        }
    }
}

/// A vehicle dropped as a false detection ([`Merger::take_dropped`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Dropped {
    pub vehicle: u64,
    /// Why: [`TOO_BRIEF`] or [`NOT_STEADY`].
    pub reason: &'static str,
    pub first_ns: i64,
    pub last_ns: i64,
    /// Tire observations it had.
    pub observations: usize,
    pub cameras: Vec<String>,
}

/// [`Dropped::reason`]: seen for less than [`MergeParams::min_passage_ns`].
pub const TOO_BRIEF: &str = "seen too briefly to be a vehicle";

/// [`Dropped::reason`]: no tire of it was followed for
/// [`SLOT_SPEED_MIN_POINTS`] observations over [`SLOT_SPEED_SPAN_NS`] (its
/// points jump about: on `t02`, a track of cam07 whose tires moved 1.4 m
/// from one frame to the next gave a "vehicle" of 43 m/s, every later
/// point a slot of its own and 56 axles).
pub const NOT_STEADY: &str = "no tire followed steadily";

/// [`Dropped::reason`]: most of its points lay within the body of another,
/// larger vehicle ([`Vehicle::inside_another`]):
/// vehicles do not overlap, so it was a fragment of that one its tires
/// did not match (on `t09`'s middle pairs, a track of 0.5 s while the
/// trucks passed).
pub const INSIDE: &str = "inside another vehicle";

/// A vehicle's body, for [`Vehicle::covers`]: its slots seen at least
/// this often, grown by [`BODY_MARGIN_M`] along and across.
const BODY_MIN_HITS: usize = 10;
const BODY_MARGIN_M: f64 = 0.5;

/// A tire this many `gate_m` from its camera track's vehicle, and within
/// `gate_m` of another, goes to the other; a track all of whose tires do
/// is bound to it ([`Merger::push`]).
const REBIND_GATES: f64 = 2.0;

/// The merge. See the module docs.
#[derive(Debug)]
pub struct Merger {
    params: MergeParams,
    vehicles: Vec<Vehicle>,
    bindings: HashMap<(String, u64), u64>,
    next_id: u64,
    first_seen: HashMap<u64, i64>,
    dropped: Vec<Dropped>,
}

impl Merger {
    pub fn new(params: MergeParams) -> Self {
        Self {
            params,
            vehicles: Vec::new(),
            bindings: HashMap::new(),
            next_id: 1,
            first_seen: HashMap::new(),
            dropped: Vec::new(),
        }
    }

    /// Vehicles on the deck now.
    pub fn active(&self) -> usize {
        self.vehicles.len()
    }

    /// Takes one message (in event-time order).
    pub fn push(&mut self, msg: &TiresMessage) {
        let sigma_t = msg.gps_sigma_ns as f64 * 1e-9;
        for v in &msg.vehicles {
            let observed: Vec<(u32, Side, TirePoint)> = v
                .tires
                .iter()
                .filter_map(|t| {
                    let w = t.world?;
                    Some((
                        t.tire,
                        t.side,
                        TirePoint {
                            t: msg.gps_ns,
                            x: w.x,
                            y: w.y,
                            cov: w.cov,
                            sigma_t,
                            tire: tire_tag(&msg.camera, v.track, t.tire),
                        },
                    ))
                })
                .collect();
            if observed.is_empty() {
                continue;
            }
            let tires: Vec<(Side, TirePoint)> = observed.iter().map(|o| (o.1, o.2)).collect();
            let key = (msg.camera.clone(), v.track);
            let id = match self.bindings.get(&key) {
                Some(&id) if self.vehicles.iter().any(|x| x.id == id) => id,
                _ => {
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
                                v_time: msg.gps_ns,
                                last_ns: msg.gps_ns,
                                anchor: None,
                            });
                            self.first_seen.insert(id, msg.gps_ns);
                            id
                        }
                    };
                    self.bindings.insert(key.clone(), id);
                    id
                }
            };
            // A node can give a track another vehicle's tires for a few
            // frames (seen under it while its own are still cut by the
            // frame): a tire far from the track's vehicle and on another
            // one goes to that one, and a track all of whose tires do
            // follows them.
            let Some(own) = self.vehicles.iter().find(|x| x.id == id) else {
                continue;
            };
            let targets: Vec<u64> = observed
                .iter()
                .map(|(_, side, p)| self.stray_target(own, *side, p).unwrap_or(id))
                .collect();
            if let Some(&other) = targets.first() {
                if other != id && targets.iter().all(|&t| t == other) {
                    self.bindings.insert(key, other);
                }
            }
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

    /// The vehicle a tire of a track bound to `own` belongs to instead:
    /// one within `gate_m` of it while `own`'s nearest tire is more than
    /// [`REBIND_GATES`] `gate_m` away; `None` when it is `own`'s.
    fn stray_target(&self, own: &Vehicle, side: Side, p: &TirePoint) -> Option<u64> {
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
    fn merge_across(&mut self, id: u64, t: i64) {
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

    /// Passages of vehicles unseen since `now_ns - idle_ns` (event time).
    pub fn poll(&mut self, now_ns: i64) -> Vec<Passage> {
        let idle = self.params.idle_ns;
        let (done, keep): (Vec<Vehicle>, Vec<Vehicle>) = std::mem::take(&mut self.vehicles)
            .into_iter()
            .partition(|v| now_ns - v.last_ns > idle);
        self.vehicles = keep;
        self.complete(done)
    }

    /// Every remaining passage (at the end of the input).
    pub fn finish(&mut self) -> Vec<Passage> {
        let all = std::mem::take(&mut self.vehicles);
        self.complete(all)
    }

    /// The passages of the vehicles `done`, each checked against every
    /// other vehicle, on the deck still or done with it.
    fn complete(&mut self, done: Vec<Vehicle>) -> Vec<Passage> {
        let inside: Vec<bool> = (0..done.len())
            .map(|i| {
                let others: Vec<&Vehicle> = self
                    .vehicles
                    .iter()
                    .chain(done.iter().enumerate().filter(|o| o.0 != i).map(|o| o.1))
                    .collect();
                done[i].inside_another(&others)
            })
            .collect();
        done.into_iter()
            .zip(inside)
            .filter_map(|(v, inside)| self.passage(v, inside))
            .collect()
    }

    /// The vehicles dropped since the last call, as false detections.
    pub fn take_dropped(&mut self) -> Vec<Dropped> {
        std::mem::take(&mut self.dropped)
    }

    /// The completed passage of `v`; `None` (and `v` in the dropped
    /// list) if it was seen too briefly to be a vehicle, none of its tires
    /// was followed steadily, or it lay `inside` another
    /// ([`Vehicle::inside_another`]).
    fn passage(&mut self, mut v: Vehicle, inside: bool) -> Option<Passage> {
        self.bindings.retain(|_, id| *id != v.id);
        let first_ns = self.first_seen.remove(&v.id).unwrap_or(v.last_ns);
        let reason = if v.last_ns - first_ns < self.params.min_passage_ns {
            Some(TOO_BRIEF)
        } else if v.slots.iter().all(|s| s.velocity().is_none()) {
            Some(NOT_STEADY)
        } else if inside {
            Some(INSIDE)
        } else {
            None
        };
        if let Some(reason) = reason {
            self.dropped.push(Dropped {
                vehicle: v.id,
                reason,
                first_ns,
                last_ns: v.last_ns,
                observations: v.slots.iter().map(|s| s.hits).sum(),
                cameras: v.cameras.into_iter().collect(),
            });
            return None;
        }
        v.v = v.passage_velocity();
        let fused = v.records(&self.params);
        let (mut records, velocities) = match &self.params.smooth {
            Some(sp) => {
                let s = smooth_passage(&fused, v.v, self.params.period_ns, sp);
                (s.records, s.velocity)
            }
            None => (fused, Vec::new()),
        };
        let floor = self.params.systematic_sigma_m.powi(2);
        for r in &mut records {
            r.sigma_x = (r.sigma_x * r.sigma_x + floor).sqrt();
            r.sigma_y = (r.sigma_y * r.sigma_y + floor).sqrt();
        }
        Some(Passage {
            vehicle: v.id,
            class: v.class(),
            velocity: v.v,
            first_ns,
            last_ns: v.last_ns,
            records,
            velocities,
            cameras: v.cameras.into_iter().collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use deckwatch_proto::message::{
        MappingInfo, MappingState, TireObservation, VehicleObservation, WorldPoint,
    };

    const MS: i64 = 1_000_000;
    const FRAME: i64 = 33_333_333;

    /// A tri-axle truck's tires at time t: front at x0 + v t, axles 0, 3.6,
    /// 4.9 m behind it, lane centre `y`.
    fn tires(x0: f64, v: f64, y: f64, t: i64) -> Vec<(u32, Side, f64, f64)> {
        let dir = v.signum();
        let front = x0 + v * t as f64 * 1e-9;
        let mut out = Vec::new();
        for (a, off) in [(0u32, 0.0), (1, 3.6), (2, 4.9)] {
            for (side, dy) in [(Side::N, 1.2), (Side::S, -1.2)] {
                out.push((a, side, front - dir * off, y + dy));
            }
        }
        out
    }

    /// A camera's message: it sees the tires on its side within its X range,
    /// with a deterministic error pattern of ±`noise` m.
    #[allow(clippy::too_many_arguments)]
    fn message(
        camera: &str,
        side: Side,
        range: (f64, f64),
        t: i64,
        trucks: &[(u64, f64, f64, f64)],
        noise: f64,
    ) -> TiresMessage {
        let mut m = TiresMessage::new(
            "b",
            camera,
            0,
            MappingInfo {
                state: MappingState::Good,
                landmarks: 8,
                rms_px: Some(0.1),
                held_frames: 0,
            },
        );
        m.gps_ns = t;
        m.gps_sigma_ns = 1_000;
        for &(track, x0, v, y) in trucks {
            let mut obs = Vec::new();
            for (i, (a, s, x, yy)) in tires(x0, v, y, t).into_iter().enumerate() {
                if s != side || !(range.0..=range.1).contains(&x) {
                    continue;
                }
                let e = noise
                    * if (i as i64 + t / FRAME) % 2 == 0 {
                        1.0
                    } else {
                        -1.0
                    };
                obs.push(TireObservation {
                    tire: i as u32,
                    axle: a,
                    side: s,
                    confidence: 0.9,
                    pixel: [0.0, 0.0],
                    world: Some(WorldPoint {
                        x: x + e,
                        y: yy - e,
                        cov: [[0.0004, 0.0], [0.0, 0.0004]],
                    }),
                });
            }
            if !obs.is_empty() {
                m.vehicles.push(VehicleObservation {
                    track,
                    class: "dump_truck".into(),
                    confidence: 0.9,
                    bbox: [0.0; 4],
                    tires: obs,
                });
            }
        }
        m
    }

    #[test]
    fn two_cameras_one_truck_one_vehicle_fused_on_the_grid() {
        let mut mg = Merger::new(MergeParams::default());
        // Camera a (N) at frame times, camera b (S) 11 ms later; 22 m/s.
        for k in 0..60 {
            let t = k * FRAME;
            mg.push(&message(
                "a",
                Side::N,
                (0.0, 60.0),
                t,
                &[(1, 10.0, 22.0, -1.8)],
                0.02,
            ));
            mg.push(&message(
                "b",
                Side::S,
                (0.0, 60.0),
                t + 11 * MS,
                &[(7, 10.0, 22.0, -1.8)],
                0.02,
            ));
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 1, "one vehicle");
        let p = &passages[0];
        assert!((p.velocity[0] - 22.0).abs() < 0.1, "{:?}", p.velocity);
        let mut worst: f64 = 0.0;
        for r in &p.records {
            let truth = tires(10.0, 22.0, -1.8, r.time_ns);
            let (_, _, x, y) = truth
                .iter()
                .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
                .copied()
                .expect("the slot's axle exists");
            worst = worst.max((x - r.x).hypot(y - r.y));
            assert_eq!(r.time_ns % FRAME, 0, "on the grid");
        }
        // Each record fuses one observation with ±2 cm of error, carried
        // at most half a frame: within 4 cm.
        assert!(worst < 0.04, "worst {worst} m");
        assert_eq!(
            p.records.iter().filter(|r| r.time_ns == 30 * FRAME).count(),
            6
        );
        let m = p.summary("b");
        assert_eq!((m.direction.as_str(), m.axles), ("E", 3));
        assert_eq!(
            (m.lane_entry.as_deref(), m.lane_exit.as_deref()),
            (Some("S"), Some("S"))
        );
        assert!(m.y_entry_m.is_some_and(|y| (y + 1.8).abs() < 0.05), "{m:?}");
        let spacing: Vec<f64> = m.axle_spacing_m.iter().flatten().copied().collect();
        assert!((spacing[0] - 3.6).abs() < 0.03, "{spacing:?}");
        assert!((spacing[1] - 1.3).abs() < 0.03, "{spacing:?}");
        // Encoded, it is JSON without NaN (null where unknown).
        let back = PassageMessage::decode("k", &m.encode()).expect("decodes");
        assert_eq!(back, m);
        assert!((m.speed_m_s - 22.0).abs() < 0.2, "{}", m.speed_m_s);
        assert_eq!(m.speed_profile.len(), 4, "every half second of 2 s");
        assert_eq!(m.cameras, ["a", "b"]);
        assert_eq!(m.points as usize, p.records.len());
    }

    /// One truck at 22 m/s seen by camera `a` for 60 frames but `lost`.
    fn one_camera_passage(params: MergeParams, lost: std::ops::Range<i64>) -> Passage {
        let mut mg = Merger::new(params);
        for k in (0..60).filter(|k| !lost.contains(k)) {
            mg.push(&message(
                "a",
                Side::N,
                (0.0, 80.0),
                k * FRAME,
                &[(1, 10.0, 22.0, -1.8)],
                0.02,
            ));
        }
        mg.finish().remove(0)
    }

    #[test]
    fn every_written_sigma_carries_the_systematic_floor() {
        let run = |systematic_sigma_m: f64| {
            let params = MergeParams {
                systematic_sigma_m,
                ..MergeParams::default()
            };
            one_camera_passage(params, 0..0).records
        };
        let (bare, floored) = (run(0.0), run(0.05));
        assert_eq!(bare.len(), floored.len());
        for (a, b) in bare.iter().zip(&floored) {
            assert_eq!((a.time_ns, a.x, a.y), (b.time_ns, b.x, b.y));
            for (s0, s1) in [(a.sigma_x, b.sigma_x), (a.sigma_y, b.sigma_y)] {
                assert!((s1 * s1 - s0 * s0 - 0.0025).abs() < 1e-12, "{s0} → {s1}");
            }
        }
    }

    #[test]
    fn smoothing_fills_a_camera_gap_and_can_be_turned_off() {
        // Frames 30..33 lost.
        let run = |smooth: Option<SmoothParams>| {
            let params = MergeParams {
                smooth,
                ..MergeParams::default()
            };
            one_camera_passage(params, 30..33)
        };
        let raw = run(None);
        let smooth = run(Some(SmoothParams::default()));
        let at = |p: &Passage, k: i64| p.records.iter().filter(|r| r.time_ns == k * FRAME).count();
        assert_eq!(at(&raw, 31), 0);
        assert_eq!(at(&smooth, 31), 3, "the gap bridged for each N tire");
        assert!(raw.velocities.is_empty() && !smooth.velocities.is_empty());
        let err = |p: &Passage| {
            p.records
                .iter()
                .map(|r| {
                    let truth = tires(10.0, 22.0, -1.8, r.time_ns);
                    let (_, _, x, y) = truth
                        .iter()
                        .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
                        .copied()
                        .expect("axle");
                    (x - r.x).hypot(y - r.y).powi(2)
                })
                .sum::<f64>()
                / p.records.len() as f64
        };
        assert!(
            err(&smooth) < err(&raw) / 4.0,
            "{} vs {}",
            err(&smooth),
            err(&raw)
        );
    }

    /// The trucks of the passing tests: (x0, v, y) of [`tires`].
    const EAST: (f64, f64, f64) = (5.0, 16.0, -1.8);
    const WEST: (f64, f64, f64) = (55.0, -16.0, 1.8);

    /// Frame `k` of [`EAST`] and [`WEST`] passing: camera "n" sees both
    /// (tracks 1, 2), camera "s" the trucks `s_tracks` (track, truck).
    fn push_passing(mg: &mut Merger, k: i64, s_tracks: &[(u64, (f64, f64, f64))]) {
        let t = k * FRAME;
        let trucks = [(1, EAST.0, EAST.1, EAST.2), (2, WEST.0, WEST.1, WEST.2)];
        mg.push(&message("n", Side::N, (0.0, 60.0), t, &trucks, 0.01));
        let s: Vec<_> = s_tracks
            .iter()
            .map(|&(track, (x0, v, y))| (track, x0, v, y))
            .collect();
        mg.push(&message("s", Side::S, (0.0, 60.0), t + 7 * MS, &s, 0.01));
    }

    #[test]
    fn trucks_passing_in_opposite_directions_stay_two_vehicles() {
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..90 {
            push_passing(&mut mg, k, &[(4, EAST), (5, WEST)]);
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 2);
        for p in &passages {
            let truck = if p.velocity[0] > 0.0 { EAST } else { WEST };
            assert_on_truth(p, truck);
        }
    }

    /// `p` is the passage of truck (x0, v, y) of [`tires`]: its speed
    /// within 0.2 m/s, every record within 3 cm.
    fn assert_on_truth(p: &Passage, (x0, v, y): (f64, f64, f64)) {
        assert!((p.velocity[0] - v).abs() < 0.2, "{:?}", p.velocity);
        for r in &p.records {
            let truth = tires(x0, v, y, r.time_ns);
            let (_, _, x, yy) = truth
                .iter()
                .find(|(a, s, _, _)| *a == r.axle && *s == r.side)
                .copied()
                .expect("axle");
            assert!((x - r.x).hypot(yy - r.y) < 0.03, "{r:?} vs {x},{yy}");
        }
    }

    #[test]
    fn a_track_that_first_shows_another_trucks_tires_follows_its_own() {
        // Trucks passing as above; the S side of the eastbound one is seen
        // only by a camera whose track 9 shows the westbound truck's S
        // tires for six frames (seen under the eastbound truck, whose own
        // are still cut by the frame), then the eastbound's own.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..90 {
            push_passing(&mut mg, k, &[(5, WEST)]);
            if k >= 40 {
                let (x0, v, y) = if k < 46 { WEST } else { EAST };
                mg.push(&message(
                    "s2",
                    Side::S,
                    (0.0, 60.0),
                    k * FRAME + 13 * MS,
                    &[(9, x0, v, y)],
                    0.01,
                ));
            }
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 2);
        for p in &passages {
            let truck = if p.velocity[0] > 0.0 { EAST } else { WEST };
            assert_on_truth(p, truck);
            let s_tires: BTreeSet<u32> = p
                .records
                .iter()
                .filter(|r| r.side == Side::S)
                .map(|r| r.axle)
                .collect();
            assert_eq!(
                s_tires.len(),
                3,
                "velocity {:?}: S axles {s_tires:?}",
                p.velocity
            );
        }
    }

    #[test]
    fn a_track_first_seen_far_off_joins_its_vehicle_across_the_deck() {
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..60 {
            let t = k * FRAME;
            mg.push(&message(
                "a",
                Side::N,
                (0.0, 60.0),
                t,
                &[(1, 10.0, 22.0, -1.8)],
                0.02,
            ));
            // Camera b's first 10 frames are 2.5 m off along X (far range).
            let mut m = message(
                "b",
                Side::S,
                (0.0, 60.0),
                t + 11 * MS,
                &[(7, 10.0, 22.0, -1.8)],
                0.02,
            );
            if k < 10 {
                for v in &mut m.vehicles {
                    for tire in &mut v.tires {
                        if let Some(w) = tire.world.as_mut() {
                            w.x += 2.5;
                        }
                    }
                }
            }
            mg.push(&m);
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 1, "one vehicle");
        let sides: std::collections::BTreeSet<Side> =
            passages[0].records.iter().map(|r| r.side).collect();
        assert_eq!(sides.len(), 2);
    }

    #[test]
    fn one_camera_alone_finds_the_direction_and_the_tandem_at_80_km_h() {
        // Before the velocity is known, nearest-slot matching would put the
        // tandem's rear tire (0.74 m a frame) into the slot of the tire
        // ahead of it (1.3 m ahead): the node's tire ids keep them apart.
        // The node lists the rear tire first.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..40 {
            let mut m = message(
                "s",
                Side::S,
                (0.0, 80.0),
                k * FRAME,
                &[(3, 10.0, 22.2, -1.8)],
                0.01,
            );
            m.vehicles[0].tires.reverse();
            mg.push(&m);
        }
        let p = mg.finish().remove(0);
        let m = p.summary("b");
        assert!((p.velocity[0] - 22.2).abs() < 0.3, "{:?}", p.velocity);
        assert_eq!((m.direction.as_str(), m.axles), ("E", 3), "{m:?}");
        assert!(
            m.axle_spacing_m[1].is_some_and(|d| (d - 1.3).abs() < 0.05),
            "{m:?}"
        );
    }

    #[test]
    fn a_camera_that_loses_its_track_and_starts_another_keeps_one_vehicle() {
        // The new track's first 10 frames are 3 m off along X, too far to
        // bind it to the vehicle: it starts one of its own, which becomes
        // the first again once its tires are where the first vehicle's are.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..120 {
            let track = if k < 60 { 1 } else { 2 };
            if (60..63).contains(&k) {
                continue;
            }
            let mut m = message(
                "n",
                Side::N,
                (0.0, 80.0),
                k * FRAME,
                &[(track, 10.0, 4.4, -1.8)],
                0.01,
            );
            if (63..73).contains(&k) {
                for tire in m.vehicles.iter_mut().flat_map(|v| v.tires.iter_mut()) {
                    if let Some(w) = tire.world.as_mut() {
                        w.x += 3.0;
                    }
                }
            }
            mg.push(&m);
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 1, "one vehicle");
        let m = passages[0].summary("b");
        assert_eq!(m.axles, 3, "{m:?}");
    }

    #[test]
    fn trucks_close_behind_each_other_stay_two_vehicles() {
        // Two trucks in one lane at one speed, the second's front tires
        // 1.5 m behind the first's rear ones: alike in motion, but their
        // tires are not where each other's are.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..60 {
            let trucks = [(1, 18.0, 10.0, -1.8), (2, 11.6, 10.0, -1.8)];
            mg.push(&message(
                "n",
                Side::N,
                (0.0, 80.0),
                k * FRAME,
                &trucks,
                0.01,
            ));
        }
        assert_eq!(mg.finish().len(), 2);
    }

    #[test]
    fn a_truck_changing_lanes_in_view_is_one_vehicle_with_every_tire() {
        // Three cameras a side, each over 22 m, a truck at 10 m/s moving
        // 3.6 m across between x 25 and 45 (2–4 s).
        let mut mg = Merger::new(MergeParams {
            smooth: None,
            ..MergeParams::default()
        });
        let y_at = |t: f64| {
            if t < 2.0 {
                1.8
            } else if t < 4.0 {
                1.8 * (std::f64::consts::PI * (t - 2.0) / 2.0).cos()
            } else {
                -1.8
            }
        };
        let ranges = [(0.0, 22.0), (22.0, 44.0), (44.0, 66.0)];
        for k in 0..170 {
            let t = k as f64 / 30.0;
            for (c, range) in ranges.iter().enumerate() {
                for side in [Side::N, Side::S] {
                    let cam = format!("{side:?}{c}");
                    mg.push(&message(
                        &cam,
                        side,
                        *range,
                        k * FRAME,
                        &[(c as u64 + 1, 5.0, 10.0, y_at(t))],
                        0.01,
                    ));
                }
            }
        }
        let passages = mg.finish();
        assert_eq!(passages.len(), 1);
        let p = &passages[0];
        assert_eq!(p.summary("b").axles, 3);
        for axle in 0..3 {
            for side in [Side::N, Side::S] {
                let times: Vec<i64> = p
                    .records
                    .iter()
                    .filter(|r| r.axle == axle && r.side == side)
                    .map(|r| r.time_ns)
                    .collect();
                let (first, last) = (times.first().copied(), times.last().copied());
                assert!(
                    first.is_some_and(|t| t < 600 * MS) && last.is_some_and(|t| t > 5_000 * MS),
                    "axle {axle} {side:?}: {first:?}–{last:?}"
                );
            }
        }
    }

    #[test]
    fn a_sides_line_of_tires_follows_a_lane_change() {
        // One slot seen for 2 s in the N lane, three for 7 s after the
        // truck has moved 3.6 m across (on t13 the S lane's cameras made
        // most of the slots). A single line for the passage, the median
        // slot's Y, lies in the S lane, 3.6 m off the first slot, which
        // was dropped; the line at each time is where that slot is.
        let slot = |bins: std::ops::Range<i64>, y: f64| {
            let mut s = Slot {
                side: Some(Side::N),
                ..Slot::default()
            };
            for b in bins {
                s.bins.entry(b).or_default().push(TirePoint {
                    t: b * FRAME,
                    x: 0.3 * b as f64,
                    y,
                    cov: [[0.01, 0.0], [0.0, 0.01]],
                    sigma_t: 0.0,
                    tire: 0,
                });
            }
            s
        };
        let slots = [
            slot(0..60, 3.0),
            slot(100..310, -0.6),
            slot(100..310, -0.62),
            slot(100..310, -0.58),
        ];
        let refs: Vec<&Slot> = slots.iter().collect();
        let line = side_line(&refs, Side::N);
        for s in &slots {
            let d = s.off_line(&line).unwrap();
            assert!(d.abs() < 0.05, "{d}");
        }
        assert!(side_line(&refs, Side::S).is_empty());
    }

    #[test]
    fn axles_are_spaced_by_simultaneous_sightings_when_the_speed_changes() {
        // A truck braking from 8 to 2 m/s through one camera's 14 m of
        // deck: its front and rear tires are first seen 0.8 s apart, so
        // carrying each tire's best sighting along the final speed would
        // squeeze the axles together; their differences while both are in
        // view do not.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..210 {
            let t = k as f64 / 30.0;
            let front = if t <= 3.0 {
                14.0 + 8.0 * t - t * t
            } else {
                29.0 + 2.0 * (t - 3.0)
            };
            let x0 = front - t;
            mg.push(&message(
                "n",
                Side::N,
                (18.0, 32.0),
                k * FRAME,
                &[(1, x0, 1.0, -1.8)],
                0.01,
            ));
        }
        let p = mg.finish().remove(0);
        let m = p.summary("b");
        assert_eq!(m.axles, 3, "{m:?}");
        for (got, want) in m.axle_spacing_m.iter().zip([3.6, 1.3]) {
            assert!(got.is_some_and(|d| (d - want).abs() < 0.1), "{m:?}");
        }
    }

    #[test]
    fn a_truck_faster_than_the_slot_gate_per_frame_gets_its_velocity() {
        // At 100 km/h a tire moves 0.93 m a frame, beyond the slot gate
        // (0.8 m) of where it was while the velocity is still unknown: the
        // node's tire id holds it in its slot, so the velocity is found,
        // rather than a new slot at every sighting.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..40 {
            mg.push(&message(
                "n",
                Side::N,
                (0.0, 80.0),
                k * FRAME,
                &[(1, 10.0, 27.8, -1.8)],
                0.01,
            ));
        }
        let p = mg.finish().remove(0);
        let m = p.summary("b");
        assert!((p.velocity[0] - 27.8).abs() < 0.3, "{:?}", p.velocity);
        assert_eq!(m.axles, 3, "{m:?}");
    }

    #[test]
    fn a_passage_record_says_null_for_what_it_cannot_tell() {
        let rec = |t: i64, axle: u32| FusedRecord {
            time_ns: t,
            vehicle: 9,
            class: "car".into(),
            axle,
            side: Side::N,
            x: 10.0 - axle as f64 * 2.5,
            y: 1.0,
            sigma_x: 0.05,
            sigma_y: 0.05,
        };
        // Axles 0 and 1 never seen at the same time.
        let p = Passage {
            vehicle: 9,
            class: "car".into(),
            velocity: [10.0, 0.0],
            first_ns: 0,
            last_ns: FRAME,
            records: vec![rec(0, 0), rec(FRAME, 1)],
            velocities: Vec::new(),
            cameras: vec!["a".into()],
        };
        let m = p.summary("b");
        assert_eq!(m.axle_spacing_m, [None]);
        let back = PassageMessage::decode("k", &m.encode()).expect("no NaN in the JSON");
        assert_eq!(back, m);
    }

    #[test]
    fn a_vehicle_idle_for_long_is_a_completed_passage() {
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..20 {
            mg.push(&message(
                "a",
                Side::N,
                (0.0, 60.0),
                k * FRAME,
                &[(1, 10.0, 22.0, -1.8)],
                0.0,
            ));
        }
        assert!(mg.poll(20 * FRAME).is_empty());
        let done = mg.poll(20 * FRAME + 3_000 * MS);
        assert_eq!(done.len(), 1);
        assert_eq!(mg.active(), 0);
        assert_eq!(done[0].class, "dump_truck");
        assert!(mg.take_dropped().is_empty());
    }

    #[test]
    fn a_slot_holding_two_tires_in_turn_is_cut_into_the_nodes_tires() {
        // A truck's N side at 10 m/s for 4 s, in slots as a passing truck
        // leaves them: one holds the front tire (node tire 1) for 2 s, then
        // the middle one (2); another the middle (3), then the rear (4);
        // the rear throughout (5); the front for the last 2 s (6). And a
        // mask of both tandem tires, between them, for 1 s (7).
        let at = |axle: f64, b: i64| {
            let t = tires(0.0, 10.0, 1.8, b * FRAME);
            let x = |a: u32| {
                t.iter()
                    .find(|p| p.0 == a && p.1 == Side::N)
                    .map_or(0.0, |p| p.2)
            };
            let (lo, frac) = (axle.floor() as u32, axle.fract());
            let x = x(lo) + frac * (x(lo + 1) - x(lo));
            (x, 3.0)
        };
        let slot = |parts: &[(f64, std::ops::Range<i64>, u64)]| {
            let mut s = Slot {
                side: Some(Side::N),
                ..Slot::default()
            };
            for (axle, bins, tire) in parts {
                for b in bins.clone() {
                    let (x, y) = at(*axle, b);
                    let e = if b % 2 == 0 { 0.01 } else { -0.01 };
                    let p = TirePoint {
                        t: b * FRAME,
                        x: x + e,
                        y: y - e,
                        cov: [[0.0004, 0.0], [0.0, 0.0004]],
                        sigma_t: 0.0,
                        tire: *tire,
                    };
                    s.add(b, p);
                }
            }
            s
        };
        let vehicle = Vehicle {
            id: 1,
            classes: BTreeMap::new(),
            cameras: BTreeSet::new(),
            slots: vec![
                slot(&[(0.0, 0..60, 1), (1.0, 60..120, 2)]),
                slot(&[(1.0, 0..60, 3), (2.0, 60..120, 4)]),
                slot(&[(2.0, 0..120, 5)]),
                slot(&[(0.0, 60..120, 6)]),
                slot(&[(1.5, 30..60, 7)]),
            ],
            tire_slots: HashMap::new(),
            v: [10.0, 0.0],
            v_weight: 1.0,
            v_time: 0,
            last_ns: 119 * FRAME,
            anchor: None,
        };
        let params = MergeParams {
            smooth: None,
            ..MergeParams::default()
        };
        let records = vehicle.records(&params);
        let axles: BTreeSet<u32> = records.iter().map(|r| r.axle).collect();
        assert_eq!(axles, BTreeSet::from([0, 1, 2]));
        for r in &records {
            let (x, y) = at(f64::from(r.axle), r.time_ns / FRAME);
            let e = (r.x - x).hypot(r.y - y);
            assert!(
                e < 0.03,
                "axle {} at bin {}: {e:.3} m off",
                r.axle,
                r.time_ns / FRAME
            );
        }
        // Every bin has its three tires.
        for b in 0..120 {
            assert_eq!(
                records.iter().filter(|r| r.time_ns == b * FRAME).count(),
                3,
                "bin {b}"
            );
        }
    }

    #[test]
    fn a_vehicle_seen_too_briefly_is_dropped_not_written() {
        let mut mg = Merger::new(MergeParams::default());
        // A truck for 2 s, and a false detection elsewhere for 6 frames
        // (0.17 s, as a track of `t09`'s cam06 while the trucks passed).
        for k in 0..60 {
            let mut m = message(
                "a",
                Side::N,
                (0.0, 100.0),
                k * FRAME,
                &[(1, 10.0, 22.0, -1.8)],
                0.0,
            );
            if (20..26).contains(&k) {
                let ghost = message(
                    "a",
                    Side::N,
                    (0.0, 100.0),
                    k * FRAME,
                    &[(2, 80.0, 1.0, 3.0)],
                    0.0,
                );
                m.vehicles.extend(ghost.vehicles);
            }
            mg.push(&m);
        }
        let done = mg.finish();
        assert_eq!(done.len(), 1, "the truck only");
        assert!((done[0].velocity[0] - 22.0).abs() < 0.1);
        let dropped = mg.take_dropped();
        assert_eq!(dropped.len(), 1, "{dropped:?}");
        assert_eq!(dropped[0].last_ns - dropped[0].first_ns, 5 * FRAME);
        assert_eq!(dropped[0].observations, 6 * 3);
        assert_eq!(dropped[0].cameras, ["a"]);
        assert_eq!(dropped[0].reason, TOO_BRIEF);
        assert!(mg.take_dropped().is_empty(), "taken once");
    }

    #[test]
    fn a_fragment_inside_a_truck_is_no_vehicle() {
        // Camera b's track for 1 s of one "tire" under the middle of the
        // truck (2 m behind its front axle, 1.4 m in from its N tires,
        // where none of the truck's tires is): a vehicle of its own by
        // the gates, but within the truck's body.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..90i64 {
            let t = k * FRAME;
            let truck = [(1, 10.0, 10.0, -1.8)];
            mg.push(&message("a", Side::N, (0.0, 200.0), t, &truck, 0.01));
            mg.push(&message(
                "c",
                Side::S,
                (0.0, 200.0),
                t + 5 * MS,
                &truck,
                0.01,
            ));
            if (30..60).contains(&k) {
                let mut m = message("b", Side::N, (0.0, 200.0), t, &[(5, 8.0, 10.0, -3.2)], 0.01);
                m.vehicles[0].tires.truncate(1);
                mg.push(&m);
            }
        }
        let done = mg.finish();
        assert_eq!(done.len(), 1, "the truck only");
        assert_eq!(done[0].summary("b").axles, 3);
        let dropped = mg.take_dropped();
        assert_eq!(dropped.len(), 1, "{dropped:?}");
        assert_eq!(
            (dropped[0].reason, dropped[0].cameras.as_slice()),
            (INSIDE, ["b".to_string()].as_slice())
        );
    }

    #[test]
    fn a_track_whose_tires_jump_about_is_no_vehicle() {
        // Beside a truck, a track for 2 s whose three "tires" land 1–2 m
        // apart from frame to frame: a velocity of tens of m/s from its
        // first two frames, then every point a slot of its own.
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..60i64 {
            let mut m = message(
                "a",
                Side::N,
                (0.0, 200.0),
                k * FRAME,
                &[(1, 10.0, 22.0, -1.8)],
                0.0,
            );
            let jump = [0.0, 1.4, -0.6, 2.1, 0.8][k as usize % 5];
            let ghost = message(
                "a",
                Side::S,
                (0.0, 200.0),
                k * FRAME,
                &[(2, 150.0 + jump, 1e-9, 2.0)],
                0.0,
            );
            m.vehicles.extend(ghost.vehicles);
            mg.push(&m);
        }
        let done = mg.finish();
        assert_eq!(done.len(), 1, "the truck only");
        let dropped = mg.take_dropped();
        assert_eq!(dropped.len(), 1, "{dropped:?}");
        assert_eq!(dropped[0].reason, NOT_STEADY);
    }

    #[test]
    fn a_side_unseen_for_seconds_returns_to_its_slots_while_the_truck_slows() {
        // Braking from 6 to 3 m/s over 6 s. Camera a sees the N tires
        // throughout; camera b the S tires for the first second and after
        // 5 s. Carried along the velocity of the moment, the S tires' last
        // sightings would be 6 m behind them on their return; the body,
        // placed by the N tires meanwhile, has them within centimetres.
        let front = |t: i64| {
            let s = t as f64 * 1e-9;
            10.0 + 6.0 * s - 0.25 * s * s
        };
        let mut mg = Merger::new(MergeParams::default());
        for k in 0..200 {
            let t = k * FRAME;
            let truck = [(1, front(t), 1e-9, -1.8)];
            mg.push(&message("a", Side::N, (0.0, 200.0), t, &truck, 0.01));
            if !(30..170).contains(&k) {
                let truck = [(7, front(t + 7 * MS), 1e-9, -1.8)];
                mg.push(&message(
                    "b",
                    Side::S,
                    (0.0, 200.0),
                    t + 7 * MS,
                    &truck,
                    0.01,
                ));
            }
        }
        assert_eq!(mg.vehicles.len(), 1);
        let slots = &mg.vehicles[0].slots;
        assert_eq!(slots.len(), 6, "one slot per tire");
        let done = mg.finish();
        let m = done[0].summary("b");
        assert_eq!(m.axles, 3, "{m:?}");
    }
}
