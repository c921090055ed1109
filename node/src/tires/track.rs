//! Tires tracked within their vehicle, frame to frame, and numbered front
//! to rear.
//!
//! Each vehicle track keeps its tires' last contact pixels and its near
//! side's line ([`NearSide`]). A frame's tires match the tracks by nearest
//! contact pixel after the vehicle's own motion (within `gate` of the tire
//! box's width, closest pairs first); the rest start tracks; tracks unseen
//! for [`TIRE_MAX_AGE`] frames are dropped. A tire's axle number is its
//! rank, front first, along the direction of travel among the vehicle's
//! tire tracks: a vehicle entering the view rear first may renumber as its
//! front tires appear (the aggregator, which sees the whole vehicle across
//! cameras, assigns the final axle).

use std::collections::HashMap;

use super::side::NearSide;

/// A tire track unseen for more than this many frames is dropped (a
/// second at 30 fps).
pub const TIRE_MAX_AGE: u64 = 30;

/// One tire of this frame, as tracking needs it.
#[derive(Debug, Clone, Copy)]
pub struct TireSighting {
    /// Contact point, edge coordinates.
    pub edge: (f32, f32),
    /// The tire box's width, pixels.
    pub width: f32,
    /// The contact point on the deck, where mapped (m).
    pub world: Option<[f64; 2]>,
}

/// Where a vehicle moves this frame.
#[derive(Debug, Clone, Copy)]
pub struct VehicleMotion {
    /// Box centre, pixels.
    pub centre: (f32, f32),
    /// Direction of travel in the image.
    pub travel: (f32, f32),
    /// Direction of travel on the deck (unit), where mapped.
    pub world_travel: Option<[f64; 2]>,
}

#[derive(Debug, Clone)]
struct TireTrack {
    id: u32,
    /// Last contact pixel (edge coordinates) and box width.
    pixel: (f32, f32),
    width: f32,
    /// Position along the direction of travel (deck metres when mapped).
    along: f64,
    last_frame: u64,
}

#[derive(Debug, Clone, Default)]
struct VehicleTires {
    tracks: Vec<TireTrack>,
    next_id: u32,
    /// Box centre in the last frame seen, to carry tire pixels along.
    centre: (f32, f32),
    /// The line of the side facing the camera.
    near: NearSide,
}

/// The tire tracks of every vehicle track of one camera.
#[derive(Debug, Clone)]
pub struct TireTracks {
    /// A tire matches its track within this share of its box width.
    gate: f32,
    vehicles: HashMap<u64, VehicleTires>,
}

impl TireTracks {
    pub fn new(gate: f32) -> Self {
        Self {
            gate,
            vehicles: HashMap::new(),
        }
    }

    /// For each of a vehicle's tires, given as its lateral distance from
    /// the camera on the deck (`None`: not mapped), whether it is on the
    /// side facing the camera ([`NearSide::classify`]).
    pub fn near_side(&mut self, vehicle: u64, lateral: &[Option<f64>]) -> Vec<bool> {
        self.vehicles
            .entry(vehicle)
            .or_default()
            .near
            .classify(lateral)
    }

    /// Matches a vehicle's tires in frame `frame` to its tire tracks,
    /// starts tracks for the rest, and numbers the axles front to rear.
    /// Returns (tire id, axle) per tire.
    pub fn assign(
        &mut self,
        vehicle: u64,
        frame: u64,
        motion: VehicleMotion,
        tires: &[TireSighting],
    ) -> Vec<(u32, u32)> {
        let vt = self.vehicles.entry(vehicle).or_default();
        let centre = motion.centre;
        let shift = if vt.tracks.is_empty() {
            (0.0, 0.0)
        } else {
            (centre.0 - vt.centre.0, centre.1 - vt.centre.1)
        };
        vt.centre = centre;
        let mut taken = vec![false; vt.tracks.len()];
        let mut ids = Vec::with_capacity(tires.len());
        // Greedy nearest match, closest pairs first.
        let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
        for (i, ft) in tires.iter().enumerate() {
            let (p, w) = (ft.edge, ft.width);
            for (k, tt) in vt.tracks.iter().enumerate() {
                let (px, py) = (tt.pixel.0 + shift.0, tt.pixel.1 + shift.1);
                let d = ((p.0 - px).powi(2) + (p.1 - py).powi(2)).sqrt();
                if d <= self.gate * w.max(tt.width) {
                    pairs.push((d, i, k));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut assigned: Vec<Option<usize>> = vec![None; tires.len()];
        for (_, i, k) in pairs {
            if assigned[i].is_none() && !taken[k] {
                assigned[i] = Some(k);
                taken[k] = true;
            }
        }
        let (tx, ty) = motion.travel;
        let tl = (tx * tx + ty * ty).sqrt().max(1e-6);
        for (i, ft) in tires.iter().enumerate() {
            let (p, w) = (ft.edge, ft.width);
            // Along the travel direction: on the deck when mapped, in the
            // image otherwise.
            let along = match (ft.world, motion.world_travel) {
                (Some(wp), Some(d)) => wp[0] * d[0] + wp[1] * d[1],
                _ => f64::from(p.0 * tx / tl + p.1 * ty / tl),
            };
            let k = match assigned[i] {
                Some(k) => k,
                None => {
                    vt.tracks.push(TireTrack {
                        id: vt.next_id,
                        pixel: p,
                        width: w,
                        along,
                        last_frame: frame,
                    });
                    vt.next_id += 1;
                    vt.tracks.len() - 1
                }
            };
            let tt = &mut vt.tracks[k];
            tt.pixel = p;
            tt.width = w;
            tt.along = along;
            tt.last_frame = frame;
            ids.push(tt.id);
        }
        vt.tracks
            .retain(|tt| frame.saturating_sub(tt.last_frame) <= TIRE_MAX_AGE);
        // Axles: rank along the travel direction, front (largest) first.
        let mut order: Vec<(f64, u32)> = vt.tracks.iter().map(|tt| (tt.along, tt.id)).collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0));
        ids.iter()
            .map(|&id| {
                let axle = order.iter().position(|o| o.1 == id).unwrap_or(0) as u32;
                (id, axle)
            })
            .collect()
    }

    /// Keeps the tire tracks of the vehicle tracks `known` still knows (a
    /// lost vehicle track may be recovered: its tires keep their ids).
    pub fn retain(&mut self, known: impl Fn(u64) -> bool) {
        self.vehicles.retain(|&id, _| known(id));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sighting(u: f32, x: f64) -> TireSighting {
        TireSighting {
            edge: (u, 400.0),
            width: 40.0,
            world: Some([x, -2.0]),
        }
    }

    #[test]
    fn tires_keep_their_ids_as_the_vehicle_moves_and_axles_count_from_the_front() {
        let mut tracks = TireTracks::new(0.6);
        let motion = |cx: f32| VehicleMotion {
            centre: (cx, 380.0),
            travel: (1.0, 0.0),
            world_travel: Some([1.0, 0.0]),
        };
        // Rear tire at u 100 (x 10 m), front at u 300 (x 14 m).
        let first = tracks.assign(
            7,
            0,
            motion(200.0),
            &[sighting(100.0, 10.0), sighting(300.0, 14.0)],
        );
        assert_eq!(first, [(0, 1), (1, 0)]);
        // 20 px on, listed front first: the same ids, the same axles.
        let next = tracks.assign(
            7,
            1,
            motion(220.0),
            &[sighting(320.0, 14.4), sighting(120.0, 10.4)],
        );
        assert_eq!(next, [(1, 0), (0, 1)]);
        // A third tire ahead of both takes axle 0.
        let more = tracks.assign(
            7,
            2,
            motion(240.0),
            &[
                sighting(140.0, 10.8),
                sighting(340.0, 14.8),
                sighting(500.0, 18.0),
            ],
        );
        assert_eq!(more, [(0, 2), (1, 1), (2, 0)]);
    }

    #[test]
    fn tracks_unseen_for_a_second_are_dropped_and_vehicles_forgotten_lose_theirs() {
        let mut tracks = TireTracks::new(0.6);
        let motion = VehicleMotion {
            centre: (200.0, 380.0),
            travel: (1.0, 0.0),
            world_travel: None,
        };
        assert_eq!(
            tracks.assign(1, 0, motion, &[sighting(100.0, 10.0)]),
            [(0, 0)]
        );
        // Far from the old one: a new id; the old one ages out after 30 frames.
        assert_eq!(
            tracks.assign(1, 31, motion, &[sighting(600.0, 20.0)]),
            [(1, 0)]
        );
        assert_eq!(
            tracks.assign(1, 32, motion, &[sighting(100.0, 10.0)]),
            [(2, 1)]
        );
        tracks.retain(|id| id != 1);
        assert_eq!(
            tracks.assign(1, 33, motion, &[sighting(100.0, 10.0)]),
            [(0, 0)]
        );
    }
}
