//! Deep SORT (Wojke, Bewley & Paulus 2017) for vehicle boxes.
//!
//! Per frame: every track's Kalman filter predicts; confirmed tracks are
//! matched to detections by a *matching cascade* — tracks seen one frame
//! ago first, then two, … up to `max_age` — on the appearance cost (the
//! smallest cosine distance between the detection's feature and the
//! track's gallery of its last `nn_budget` features), with pairs outside
//! the Kalman filter's χ²(4) 95 % gate or beyond `max_cosine_distance`
//! forbidden; tentative tracks and confirmed ones missed for at most
//! `iou_max_age` frames then get an IoU match (cost `1 − IoU`, at most
//! `max_iou_distance`; the paper: missed only last frame). Assignments are
//! solved optimally (Kuhn–Munkres, from the `pathfinding` crate). A track
//! is confirmed after `n_init` hits in a row, a tentative track dies when
//! missed, a confirmed one after `max_age` frames unseen.
//!
//! The thesis sets `max_cosine_distance` to 2, which lets every pair
//! through (cosine distance of unit vectors is at most 2): appearance then
//! only orders candidates. The default here, 0.3, gates with the built-in
//! colour descriptor (same vehicle: ≲ 0.05 between frames; different
//! paint: ≳ 0.5).
//!
//! `iou_max_age` is 3 here, not the paper's 1: a truck entering the frame
//! beside a camera has a box cut by the frame's edge, which grows on one
//! side only, and the constant-velocity filter's gate does not hold it
//! (on `t07` camera 6 the detection was 14–20 beyond the χ²(4) gate of
//! 9.5 at IoU 0.45–0.5); missed two frames in a row there, the track was
//! lost and the truck started a second one.

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use super::appearance::cosine_distance;
use super::kalman::{corners, xyah, Gaussian, GATE_CHI2_4};
use crate::detect::yolo::{BoxXyxy, Detection};

/// Deep SORT's parameters (thesis and paper defaults, except
/// `max_cosine_distance`; see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeepSortParams {
    pub max_cosine_distance: f32,
    pub nn_budget: usize,
    pub max_iou_distance: f32,
    pub max_age: u32,
    pub n_init: u32,
    /// Confirmed tracks missed for at most this many frames take part in
    /// the IoU matching (see the module docs).
    pub iou_max_age: u32,
}

impl Default for DeepSortParams {
    fn default() -> Self {
        Self {
            max_cosine_distance: 0.3,
            nn_budget: 100,
            max_iou_distance: 0.7,
            max_age: 10,
            n_init: 3,
            iou_max_age: 3,
        }
    }
}

/// A detection handed to the tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackInput {
    pub bbox: BoxXyxy,
    pub score: f32,
    pub class: usize,
    /// Unit-length appearance feature (empty: appearance unknown).
    pub feature: Vec<f32>,
}

impl TrackInput {
    /// The tracker's inputs from a frame's detections and their features
    /// (one each, in order).
    pub fn from_detections(dets: &[Detection], features: Vec<Vec<f32>>) -> Vec<Self> {
        dets.iter()
            .zip(features)
            .map(|(d, feature)| Self {
                bbox: d.bbox,
                score: d.score,
                class: d.class,
                feature,
            })
            .collect()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackState {
    Tentative,
    Confirmed,
    Deleted,
}

/// A tracked vehicle.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: u64,
    pub state: TrackState,
    pub hits: u32,
    pub age: u32,
    pub time_since_update: u32,
    /// The detection matched in the last update, when there was one this frame.
    pub detection: Option<usize>,
    /// Last matched box and score.
    pub bbox: BoxXyxy,
    pub score: f32,
    filter: Gaussian,
    gallery: Vec<Vec<f32>>,
    class_votes: Vec<u32>,
}

impl Track {
    /// The class most of its detections had.
    pub fn class(&self) -> usize {
        self.class_votes
            .iter()
            .enumerate()
            .max_by_key(|(c, &n)| (n, std::cmp::Reverse(*c)))
            .map_or(0, |(c, _)| c)
    }

    /// The box centre's velocity, pixels per frame (Kalman filter).
    pub fn velocity(&self) -> (f32, f32) {
        (self.filter.mean[4] as f32, self.filter.mean[5] as f32)
    }

    /// The Kalman filter's current box.
    pub fn predicted_box(&self) -> BoxXyxy {
        let c = corners(&self.filter.mean);
        BoxXyxy {
            x1: c[0] as f32,
            y1: c[1] as f32,
            x2: c[2] as f32,
            y2: c[3] as f32,
        }
    }

    fn appearance_cost(&self, f: &[f32]) -> f32 {
        self.gallery
            .iter()
            .map(|g| cosine_distance(g, f))
            .fold(2.0, f32::min)
    }
}

/// The tracker's state across frames.
#[derive(Debug, Clone, Default)]
pub struct DeepSort {
    pub params: DeepSortParams,
    tracks: Vec<Track>,
    next_id: u64,
}

/// Cost standing for "forbidden".
const INFEASIBLE: f32 = 1e5;

/// Optimal assignment of `rows` to `cols` under `cost` (row-major), pairs
/// costing more than `max` dropped: (matches, unmatched rows, unmatched
/// columns).
fn min_cost_matching(
    cost: &[f32],
    rows: &[usize],
    cols: &[usize],
    max: f32,
) -> (Vec<(usize, usize)>, Vec<usize>, Vec<usize>) {
    if rows.is_empty() || cols.is_empty() {
        return (Vec::new(), rows.to_vec(), cols.to_vec());
    }
    let (nr, nc) = (rows.len(), cols.len());
    // Integer costs (µ-units) for Kuhn–Munkres; over-threshold pairs cost
    // just above it, so they are only taken when nothing better exists and
    // are then dropped. The solver needs rows ≤ columns: transpose if not.
    let scaled = |r: usize, c: usize| {
        let v = cost[r * nc + c].min(max + 1e-5);
        (f64::from(v) * 1e6).round() as i64
    };
    let transpose = nr > nc;
    let (a, b) = if transpose { (nc, nr) } else { (nr, nc) };
    let m = Matrix::from_fn(a, b, |(i, j)| {
        if transpose {
            scaled(j, i)
        } else {
            scaled(i, j)
        }
    });
    let (_, assign) = kuhn_munkres_min(&m);
    let mut matched_r = vec![false; nr];
    let mut matched_c = vec![false; nc];
    let mut matches = Vec::new();
    for (i, &j) in assign.iter().enumerate() {
        let (r, c) = if transpose { (j, i) } else { (i, j) };
        if cost[r * nc + c] <= max {
            matches.push((rows[r], cols[c]));
            matched_r[r] = true;
            matched_c[c] = true;
        }
    }
    let ur = (0..nr)
        .filter(|&r| !matched_r[r])
        .map(|r| rows[r])
        .collect();
    let uc = (0..nc)
        .filter(|&c| !matched_c[c])
        .map(|c| cols[c])
        .collect();
    (matches, ur, uc)
}

impl DeepSort {
    pub fn new(params: DeepSortParams) -> Self {
        Self {
            params,
            tracks: Vec::new(),
            next_id: 1,
        }
    }

    /// Every live track (tentative and confirmed).
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// One frame: predict, associate `detections`, update, start and end
    /// tracks. Afterwards each track's `detection` names the detection it
    /// was matched to in this frame, if any.
    pub fn update(&mut self, detections: &[TrackInput]) {
        for t in &mut self.tracks {
            t.filter.predict();
            t.age += 1;
            t.time_since_update += 1;
            t.detection = None;
        }
        let p = self.params;
        let all_dets: Vec<usize> = (0..detections.len()).collect();
        let confirmed: Vec<usize> = (0..self.tracks.len())
            .filter(|&k| self.tracks[k].state == TrackState::Confirmed)
            .collect();
        let unconfirmed: Vec<usize> = (0..self.tracks.len())
            .filter(|&k| self.tracks[k].state != TrackState::Confirmed)
            .collect();
        let measurements: Vec<_> = detections
            .iter()
            .map(|d| xyah(d.bbox.x1, d.bbox.y1, d.bbox.x2, d.bbox.y2))
            .collect();

        // Matching cascade on appearance, gated by the Kalman filter.
        let mut matches = Vec::new();
        let mut unmatched_dets = all_dets;
        let mut unmatched_tracks_a = Vec::new();
        for level in 1..=p.max_age {
            if unmatched_dets.is_empty() {
                break;
            }
            let rows: Vec<usize> = confirmed
                .iter()
                .copied()
                .filter(|&k| self.tracks[k].time_since_update == level)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let cost: Vec<f32> = rows
                .iter()
                .flat_map(|&k| {
                    let t = &self.tracks[k];
                    unmatched_dets.iter().map(move |&d| (t, d))
                })
                .map(|(t, d)| {
                    if t.filter.gating_distance(&measurements[d]) > GATE_CHI2_4 {
                        INFEASIBLE
                    } else {
                        t.appearance_cost(&detections[d].feature)
                    }
                })
                .collect();
            let (m, _, ud) =
                min_cost_matching(&cost, &rows, &unmatched_dets, p.max_cosine_distance);
            matches.extend(m);
            unmatched_dets = ud;
        }
        for &k in &confirmed {
            if !matches.iter().any(|&(t, _)| t == k) {
                unmatched_tracks_a.push(k);
            }
        }
        // IoU matching: unconfirmed tracks, and confirmed ones missed for
        // at most `iou_max_age` frames.
        let iou_rows: Vec<usize> = unconfirmed
            .iter()
            .copied()
            .chain(
                unmatched_tracks_a
                    .iter()
                    .copied()
                    .filter(|&k| self.tracks[k].time_since_update <= p.iou_max_age),
            )
            .collect();
        let cost: Vec<f32> = iou_rows
            .iter()
            .flat_map(|&k| {
                let b = self.tracks[k].predicted_box();
                let tsu = self.tracks[k].time_since_update;
                unmatched_dets.iter().map(move |&d| (b, tsu, d))
            })
            .map(|(b, tsu, d)| {
                if tsu > p.iou_max_age {
                    INFEASIBLE
                } else {
                    1.0 - b.iou(&detections[d].bbox)
                }
            })
            .collect();
        let (m, _, unmatched_dets) =
            min_cost_matching(&cost, &iou_rows, &unmatched_dets, p.max_iou_distance);
        matches.extend(m);

        let mut matched = vec![false; self.tracks.len()];
        for &(k, d) in &matches {
            matched[k] = true;
            let det = &detections[d];
            let t = &mut self.tracks[k];
            t.filter.update(&measurements[d]);
            t.hits += 1;
            t.time_since_update = 0;
            t.detection = Some(d);
            t.bbox = det.bbox;
            t.score = det.score;
            if t.class_votes.len() <= det.class {
                t.class_votes.resize(det.class + 1, 0);
            }
            t.class_votes[det.class] += 1;
            if !det.feature.is_empty() {
                t.gallery.push(det.feature.clone());
                if t.gallery.len() > p.nn_budget.max(1) {
                    t.gallery.remove(0);
                }
            }
            if t.state == TrackState::Tentative && t.hits >= p.n_init {
                t.state = TrackState::Confirmed;
            }
        }
        for (k, t) in self.tracks.iter_mut().enumerate() {
            if matched[k] {
                continue;
            }
            if t.state == TrackState::Tentative || t.time_since_update > p.max_age {
                t.state = TrackState::Deleted;
            }
        }
        for &d in &unmatched_dets {
            let det = &detections[d];
            let mut class_votes = vec![0; det.class + 1];
            class_votes[det.class] = 1;
            let state = if p.n_init <= 1 {
                TrackState::Confirmed
            } else {
                TrackState::Tentative
            };
            self.tracks.push(Track {
                id: self.next_id,
                state,
                hits: 1,
                age: 1,
                time_since_update: 0,
                detection: Some(d),
                bbox: det.bbox,
                score: det.score,
                filter: Gaussian::initiate(&measurements[d]),
                gallery: if det.feature.is_empty() {
                    Vec::new()
                } else {
                    vec![det.feature.clone()]
                },
                class_votes,
            });
            self.next_id += 1;
        }
        self.tracks.retain(|t| t.state != TrackState::Deleted);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f32, y: f32, colour: usize) -> TrackInput {
        let mut feature = vec![0f32; 4];
        feature[colour] = 1.0;
        TrackInput {
            bbox: BoxXyxy {
                x1: x,
                y1: y,
                x2: x + 120.0,
                y2: y + 60.0,
            },
            score: 0.9,
            class: colour % 3,
            feature,
        }
    }

    fn confirmed(ds: &DeepSort) -> Vec<(u64, usize)> {
        ds.tracks()
            .iter()
            .filter(|t| t.state == TrackState::Confirmed && t.time_since_update == 0)
            .map(|t| (t.id, t.detection.unwrap_or(usize::MAX)))
            .collect()
    }

    #[test]
    fn a_track_is_confirmed_after_n_init_hits_and_keeps_its_id() {
        let mut ds = DeepSort::new(DeepSortParams::default());
        for k in 0..20 {
            ds.update(&[det(100.0 + 12.0 * k as f32, 300.0, 0)]);
            let c = confirmed(&ds);
            if k < 2 {
                assert!(c.is_empty(), "frame {k}");
            } else {
                assert_eq!(c, vec![(1, 0)], "frame {k}");
            }
        }
    }

    #[test]
    fn two_vehicles_crossing_keep_their_ids() {
        // Two boxes of different colours pass each other (one left to
        // right, one right to left) on nearly the same row.
        let mut ds = DeepSort::new(DeepSortParams::default());
        let mut ids: Vec<Option<u64>> = vec![None, None];
        for k in 0..60 {
            let a = det(100.0 + 15.0 * k as f32, 300.0, 0);
            let b = det(1000.0 - 15.0 * k as f32, 306.0, 1);
            ds.update(&[a, b]);
            for t in ds.tracks() {
                if t.state != TrackState::Confirmed || t.time_since_update != 0 {
                    continue;
                }
                let d = t.detection.unwrap();
                match ids[d] {
                    None => ids[d] = Some(t.id),
                    Some(id) => assert_eq!(id, t.id, "frame {k}: detection {d} changed track"),
                }
            }
        }
        assert!(ids.iter().all(|i| i.is_some()));
        assert_ne!(ids[0], ids[1]);
    }

    #[test]
    fn a_truck_entering_at_the_frames_edge_keeps_its_track_through_two_misses() {
        // The box is cut by the left edge: x1 stays at 0 while the truck
        // comes in, so the box grows to the right and its centre moves half
        // as fast as the truck (t07 camera 6, frames 37–45).
        let entering = |k: usize| TrackInput {
            bbox: BoxXyxy {
                x1: 0.0,
                y1: 300.0 - 12.0 * k as f32,
                x2: 180.0 + 48.0 * k as f32,
                y2: 710.0,
            },
            score: 0.6,
            class: 0,
            feature: vec![1.0, 0.0, 0.0, 0.0],
        };
        for iou_max_age in [1, 3] {
            let mut ds = DeepSort::new(DeepSortParams {
                iou_max_age,
                ..DeepSortParams::default()
            });
            for k in 0..6 {
                ds.update(&[entering(k)]);
            }
            ds.update(&[]);
            ds.update(&[]);
            for k in 8..12 {
                ds.update(&[entering(k)]);
            }
            let ids: Vec<u64> = ds.tracks().iter().map(|t| t.id).collect();
            if iou_max_age == 1 {
                // The paper's rule: the gate fails, a second track starts.
                assert!(ids.len() > 1, "iou_max_age 1: tracks {ids:?}");
            } else {
                assert_eq!(confirmed(&ds), vec![(1, 0)], "tracks {ids:?}");
            }
        }
    }

    #[test]
    fn a_missed_track_survives_max_age_and_one_off_detections_never_confirm() {
        let mut ds = DeepSort::new(DeepSortParams::default());
        for k in 0..5 {
            ds.update(&[det(100.0 + 10.0 * k as f32, 300.0, 0)]);
        }
        // Gone for 8 frames (< max_age 10), back where it would be.
        for _ in 0..8 {
            ds.update(&[]);
        }
        ds.update(&[det(100.0 + 10.0 * 13.0, 300.0, 0)]);
        assert_eq!(confirmed(&ds), vec![(1, 0)]);
        // A phantom that flickers one frame at a time never confirms.
        for k in 0..10 {
            let mut dets = vec![det(100.0 + 10.0 * (14 + k) as f32, 300.0, 0)];
            if k % 2 == 0 {
                dets.push(det(700.0, 100.0 + 50.0 * k as f32, 2));
            }
            ds.update(&dets);
            assert!(confirmed(&ds).iter().all(|&(id, _)| id == 1), "frame {k}");
        }
        // Gone for longer than max_age: the track dies.
        for _ in 0..12 {
            ds.update(&[]);
        }
        assert!(ds.tracks().is_empty());
    }

    #[test]
    fn assignments_are_optimal_and_respect_the_threshold() {
        // 3 rows × 2 columns (transposed inside).
        let cost = [0.1, 0.9, 0.2, 0.15, 0.95, 0.96];
        let (m, ur, uc) = min_cost_matching(&cost, &[10, 11, 12], &[20, 21], 0.5);
        let mut m = m;
        m.sort();
        assert_eq!(m, vec![(10, 20), (11, 21)]);
        assert_eq!((ur, uc), (vec![12], vec![]));
        let (m, ur, uc) = min_cost_matching(&[0.8], &[1], &[2], 0.5);
        assert!(m.is_empty() && ur == vec![1] && uc == vec![2]);
    }
}
