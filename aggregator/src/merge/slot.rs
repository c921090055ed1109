//! Tire slots: a vehicle's places for tires, and the observations in
//! them.

use std::collections::{BTreeMap, BTreeSet};

use deckwatch_proto::Side;

/// A tire as a node tracks it: (camera, camera track, tire id).
pub(super) type TireKey = (String, u64, u32);

#[derive(Debug, Clone, Copy)]
pub(super) struct TirePoint {
    pub(super) t: i64,
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) cov: [[f64; 2]; 2],
    /// Timing 1σ (s).
    pub(super) sigma_t: f64,
    /// The node's tire that made it ([`tire_tag`]).
    pub(super) tire: u64,
}

/// A node's tire (camera, camera track, tire id) as one number.
pub(super) fn tire_tag(camera: &str, track: u64, tire: u32) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (camera, track, tire).hash(&mut h);
    h.finish()
}

#[derive(Debug, Clone, Default)]
pub(super) struct Slot {
    pub(super) side: Option<Side>,
    /// Last observation: for the velocity, and for prediction while the
    /// vehicle's velocity is unknown.
    pub(super) last: Option<TirePoint>,
    /// Where the slot sits relative to its vehicle's anchor (m, X and Y),
    /// once the velocity is known ([`Vehicle::slot_at`]).
    pub(super) offset: Option<[f64; 2]>,
    /// Updates of `offset` so far.
    pub(super) offset_n: usize,
    /// The most precise observation (smallest covariance trace): where the
    /// slot sits on the vehicle, for numbering the axles.
    pub(super) best: Option<TirePoint>,
    /// Observations by grid index.
    pub(super) bins: BTreeMap<i64, Vec<TirePoint>>,
    pub(super) hits: usize,
}

/// A slot whose own velocity differs from its vehicle's by more than this
/// (m/s) is not a tire of it (a rigid vehicle's tires move alike): a false
/// detection standing still, a tire of another vehicle.
pub(super) const SLOT_SPEED_TOLERANCE: f64 = 1.5;

/// A slot's own velocity is measured over at least this many observations
/// spanning at least [`SLOT_SPEED_SPAN_NS`].
pub(super) const SLOT_SPEED_MIN_POINTS: usize = 10;

/// The shortest span (ns) over which a slot's own velocity is measured:
/// a few frames' noise is not a velocity.
pub(super) const SLOT_SPEED_SPAN_NS: i64 = 300_000_000;

impl Slot {
    /// The slot's own velocity: least-squares slopes of its X and Y over
    /// time; `None` with too few observations or too short a span.
    pub(super) fn velocity(&self) -> Option<[f64; 2]> {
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
    pub(super) fn pieces(&self) -> Vec<Slot> {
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
    pub(super) fn add(&mut self, bin: i64, p: TirePoint) {
        let trace = |q: &TirePoint| q.cov[0][0] + q.cov[1][1];
        if self.best.is_none_or(|b| trace(&p) < trace(&b)) {
            self.best = Some(p);
        }
        self.hits += 1;
        self.bins.entry(bin).or_default().push(p);
    }

    /// The median Y of the slot's observations in each of its bins.
    pub(super) fn bin_y(&self) -> impl Iterator<Item = (i64, f64)> + '_ {
        self.bins
            .iter()
            .filter_map(|(&b, pts)| median(pts.iter().map(|p| p.y).collect()).map(|y| (b, y)))
    }

    /// The slot's distance across from its side's `line` (bin → Y): the
    /// median over its bins; `None` where the line is unknown.
    pub(super) fn off_line(&self, line: &BTreeMap<i64, f64>) -> Option<f64> {
        median(
            self.bin_y()
                .filter_map(|(b, y)| line.get(&b).map(|l| y - l))
                .collect(),
        )
    }
}

/// The median of `xs`; `None` when empty.
pub(super) fn median(mut xs: Vec<f64>) -> Option<f64> {
    xs.sort_by(f64::total_cmp);
    xs.get(xs.len() / 2).copied()
}

/// A side's line of tires at a grid bin is the median Y of its slots
/// within this many bins (1 s at 30 Hz): the line moves with a lane
/// change.
pub(super) const LINE_WINDOW_BINS: i64 = 30;

/// A side's line of tires at each bin where its slots are seen: the
/// median Y of the side's slots within ±[`LINE_WINDOW_BINS`].
pub(super) fn side_line(slots: &[&Slot], side: Side) -> BTreeMap<i64, f64> {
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
