//! A completed passage and its summary record.

use std::collections::BTreeMap;

use deckwatch_proto::fused::FusedRecord;
use deckwatch_proto::message::{PassageMessage, SpeedSample, PASSAGE_FORMAT, PASSAGE_VERSION};
use deckwatch_proto::Side;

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
pub(super) const CENTRE_LANE_HALF_WIDTH_M: f64 = 1.0;

/// Entry and exit lanes are taken over this span of the passage's start
/// and end (ns).
pub(super) const LANE_SPAN_NS: i64 = 500_000_000;

/// The speed profile's sampling (ns).
pub(super) const SPEED_STEP_NS: i64 = 500_000_000;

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
    pub(super) fn centre_y(&self, from: i64, to: i64) -> Option<f64> {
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

    /// Adds the contact points' systematic error `sigma_m` (1σ, m, each
    /// axis) in quadrature to every record's σ: the last step before the
    /// records are written ([`super::MergeParams::systematic_sigma_m`]).
    pub fn add_systematic_sigma(&mut self, sigma_m: f64) {
        let floor = sigma_m.powi(2);
        for r in &mut self.records {
            r.sigma_x = (r.sigma_x * r.sigma_x + floor).sqrt();
            r.sigma_y = (r.sigma_y * r.sigma_y + floor).sqrt();
        }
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
