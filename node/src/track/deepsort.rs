//! Deep SORT (Wojke, Bewley & Paulus 2017) for vehicle boxes: the track
//! life cycle and the association.
//!
//! One frame, [`DeepSort::update`]:
//!
//! 1. every track's Kalman filter predicts;
//! 2. the detections are reconciled with the tracks ([`super::reconcile`]:
//!    boxes around two vehicles, pieces of one, duplicates are dropped);
//! 3. the *matching cascade*: confirmed tracks seen one frame ago first,
//!    then two, … up to `max_age`, each level assigned optimally on the
//!    appearance cost (smallest cosine distance to the track's gallery of
//!    its last `nn_budget` features), pairs outside the filter's χ²(4)
//!    95 % gate or beyond `max_cosine_distance` forbidden
//!    ([`super::matching`]);
//! 4. the IoU match (cost `1 − IoU`, at most `max_iou_distance`) of the
//!    tentative tracks and the confirmed ones missed for at most
//!    `iou_max_age` frames, after a box that joins a confirmed track's
//!    and a tentative one's has gone to the confirmed one
//!    ([`super::pieces`]);
//! 5. matched tracks update; a tentative track is confirmed after
//!    `n_init` hits and ends when missed; a confirmed one is lost after
//!    `max_age` frames unseen (and kept for recovery);
//! 6. unmatched detections start tentative tracks, and the tracks
//!    confirmed in this frame may take over a lost track's id
//!    ([`super::recovery`]).
//!
//! With `iou_max_age` 1 and the additions off (see [`super::params`])
//! this is the paper's tracker.

use super::appearance::cosine_distance;
use super::kalman::{corners, xyah, Gaussian, Measurement};
use super::matching::{self, min_cost_matching, Assignment};
use super::{pieces, reconcile, recovery};
use crate::detect::yolo::Detection;
use crate::image::BoxXyxy;

pub use super::params::DeepSortParams;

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

    /// The box as the Kalman filter measures it, `(x, y, a, h)`.
    pub(super) fn measurement(&self) -> Measurement {
        let b = &self.bbox;
        xyah(b.x1, b.y1, b.x2, b.y2)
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
    pub(super) filter: Gaussian,
    /// The newest features of its detections, oldest first.
    pub(super) gallery: Vec<Vec<f32>>,
    /// How many of its detections had each class.
    pub(super) class_votes: Vec<u32>,
}

impl Track {
    /// A track started on detection `d` (`det`, measured as `z`).
    fn start(id: u64, state: TrackState, d: usize, det: &TrackInput, z: &Measurement) -> Self {
        let mut class_votes = vec![0; det.class + 1];
        class_votes[det.class] = 1;
        Self {
            id,
            state,
            hits: 1,
            age: 1,
            time_since_update: 0,
            detection: Some(d),
            bbox: det.bbox,
            score: det.score,
            filter: Gaussian::initiate(z),
            gallery: if det.feature.is_empty() {
                Vec::new()
            } else {
                vec![det.feature.clone()]
            },
            class_votes,
        }
    }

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

    /// The smallest cosine distance between feature `f` and the gallery
    /// (2 when either is empty).
    pub(super) fn appearance_cost(&self, f: &[f32]) -> f32 {
        self.gallery
            .iter()
            .map(|g| cosine_distance(g, f))
            .fold(2.0, f32::min)
    }

    /// Keeps the newest `budget` features (at least one).
    pub(super) fn trim_gallery(&mut self, budget: usize) {
        let excess = self.gallery.len().saturating_sub(budget.max(1));
        self.gallery.drain(..excess);
    }

    /// Takes in detection `d` (`det`, measured as `z`) as this frame's.
    fn hit(&mut self, d: usize, det: &TrackInput, z: &Measurement, budget: usize) {
        self.filter.update(z);
        self.hits += 1;
        self.time_since_update = 0;
        self.detection = Some(d);
        self.bbox = det.bbox;
        self.score = det.score;
        if self.class_votes.len() <= det.class {
            self.class_votes.resize(det.class + 1, 0);
        }
        self.class_votes[det.class] += 1;
        if !det.feature.is_empty() {
            self.gallery.push(det.feature.clone());
            self.trim_gallery(budget);
        }
    }
}

/// The tracker's state across frames.
#[derive(Debug, Clone, Default)]
pub struct DeepSort {
    pub params: DeepSortParams,
    tracks: Vec<Track>,
    /// Confirmed tracks past `max_age`, kept for recovery.
    lost: Vec<Track>,
    next_id: u64,
}

impl DeepSort {
    pub fn new(params: DeepSortParams) -> Self {
        Self {
            params,
            tracks: Vec::new(),
            lost: Vec::new(),
            next_id: 1,
        }
    }

    /// Every live track (tentative and confirmed).
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// Whether track `id` is live or kept for recovery (its id may still
    /// be reported).
    pub fn knows(&self, id: u64) -> bool {
        self.tracks.iter().chain(&self.lost).any(|t| t.id == id)
    }

    /// The ids of every track it knows, lost ones included.
    pub fn known_ids(&self) -> Vec<u64> {
        self.tracks.iter().chain(&self.lost).map(|t| t.id).collect()
    }

    /// One frame: predict, associate `detections`, update, start and end
    /// tracks. Afterwards each track's `detection` names the detection it
    /// was matched to in this frame, if any.
    pub fn update(&mut self, detections: &[TrackInput]) {
        self.predict();
        recovery::forget_expired(&mut self.lost, &self.params);
        let kept = self.reconciled(detections);
        let measurements: Vec<Measurement> =
            detections.iter().map(TrackInput::measurement).collect();
        let (mut matches, unmatched_confirmed, unmatched) =
            self.matching_cascade(detections, &measurements, kept);
        let (iou_matches, unmatched) = self.iou_match(detections, &unmatched_confirmed, unmatched);
        matches.extend(iou_matches);
        let mut confirmed_now = self.update_matched(&matches, detections, &measurements);
        self.end_unmatched(&matches);
        confirmed_now.extend(self.start_tracks(&unmatched, detections, &measurements));
        recovery::recover(
            &mut self.tracks,
            &mut self.lost,
            &confirmed_now,
            &self.params,
        );
        self.tracks.retain(|t| t.state != TrackState::Deleted);
    }

    /// Step 1: every track, live or kept, one frame on.
    fn predict(&mut self) {
        for t in self.tracks.iter_mut().chain(&mut self.lost) {
            t.filter.predict();
            t.age += 1;
            t.time_since_update += 1;
            t.detection = None;
        }
    }

    /// Step 2: the detections (indices) that take part in association.
    fn reconciled(&self, detections: &[TrackInput]) -> Vec<usize> {
        let tracked: Vec<BoxXyxy> = self
            .tracks
            .iter()
            .filter(|t| t.state == TrackState::Confirmed)
            .map(Track::predicted_box)
            .collect();
        let lost: Vec<BoxXyxy> = self.lost.iter().map(Track::predicted_box).collect();
        reconcile::kept_detections(detections, &tracked, &lost, &self.params)
    }

    /// Step 3: the matching cascade of the confirmed tracks against
    /// detections `dets`: (matches, unmatched confirmed tracks, unmatched
    /// detections).
    fn matching_cascade(
        &self,
        detections: &[TrackInput],
        measurements: &[Measurement],
        mut dets: Vec<usize>,
    ) -> Assignment {
        let p = &self.params;
        let confirmed: Vec<usize> = (0..self.tracks.len())
            .filter(|&k| self.tracks[k].state == TrackState::Confirmed)
            .collect();
        let mut matches = Vec::new();
        for level in 1..=p.max_age {
            if dets.is_empty() {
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
            let cost = matching::gated_appearance_cost(
                &self.tracks,
                &rows,
                detections,
                measurements,
                &dets,
            );
            let (m, _, unmatched) = min_cost_matching(&cost, &rows, &dets, p.max_cosine_distance);
            matches.extend(m);
            dets = unmatched;
        }
        let unmatched_tracks = confirmed
            .into_iter()
            .filter(|&k| !matches.iter().any(|&(t, _)| t == k))
            .collect();
        (matches, unmatched_tracks, dets)
    }

    /// Step 4: the IoU match of the tentative tracks and of the
    /// `unmatched_confirmed` missed for at most `iou_max_age` frames
    /// against detections `dets`, piece tracks first: (matches, unmatched
    /// detections).
    fn iou_match(
        &self,
        detections: &[TrackInput],
        unmatched_confirmed: &[usize],
        mut dets: Vec<usize>,
    ) -> (Vec<(usize, usize)>, Vec<usize>) {
        let p = &self.params;
        let recent: Vec<usize> = unmatched_confirmed
            .iter()
            .copied()
            .filter(|&k| self.tracks[k].time_since_update <= p.iou_max_age)
            .collect();
        let tentative: Vec<usize> = (0..self.tracks.len())
            .filter(|&k| self.tracks[k].state != TrackState::Confirmed)
            .collect();
        let (whole, pieces) = pieces::wholes(
            &self.tracks,
            &recent,
            &tentative,
            &dets,
            detections,
            p.piece_iou,
        );
        dets.retain(|d| !whole.iter().any(|&(_, wd)| wd == *d));
        let rows: Vec<usize> = tentative
            .into_iter()
            .filter(|k| !pieces.contains(k))
            .chain(
                recent
                    .into_iter()
                    .filter(|&k| !whole.iter().any(|&(wk, _)| wk == k)),
            )
            .collect();
        let cost = matching::iou_cost(&self.tracks, &rows, detections, &dets);
        let (m, _, unmatched) = min_cost_matching(&cost, &rows, &dets, p.max_iou_distance);
        (whole.into_iter().chain(m).collect(), unmatched)
    }

    /// Step 5: the matched tracks take their detections in; the tracks
    /// this confirms.
    fn update_matched(
        &mut self,
        matches: &[(usize, usize)],
        detections: &[TrackInput],
        measurements: &[Measurement],
    ) -> Vec<usize> {
        let p = self.params;
        let mut confirmed_now = Vec::new();
        for &(k, d) in matches {
            let t = &mut self.tracks[k];
            t.hit(d, &detections[d], &measurements[d], p.nn_budget);
            if t.state == TrackState::Tentative && t.hits >= p.n_init {
                t.state = TrackState::Confirmed;
                confirmed_now.push(k);
            }
        }
        confirmed_now
    }

    /// Step 5: unmatched tentative tracks end; unmatched confirmed ones
    /// past `max_age` are lost (kept when recovery is on).
    fn end_unmatched(&mut self, matches: &[(usize, usize)]) {
        let p = self.params;
        let mut matched = vec![false; self.tracks.len()];
        for &(k, _) in matches {
            matched[k] = true;
        }
        for (t, _) in self.tracks.iter_mut().zip(matched).filter(|(_, m)| !m) {
            if t.state == TrackState::Confirmed && t.time_since_update > p.max_age {
                if p.recover_age > 0 {
                    self.lost.push(t.clone());
                }
                t.state = TrackState::Deleted;
            } else if t.state == TrackState::Tentative {
                t.state = TrackState::Deleted;
            }
        }
    }

    /// Step 6: a track for each of detections `dets`; those confirmed at
    /// once (`n_init` 1).
    fn start_tracks(
        &mut self,
        dets: &[usize],
        detections: &[TrackInput],
        measurements: &[Measurement],
    ) -> Vec<usize> {
        let mut confirmed_now = Vec::new();
        for &d in dets {
            let state = if self.params.n_init <= 1 {
                confirmed_now.push(self.tracks.len());
                TrackState::Confirmed
            } else {
                TrackState::Tentative
            };
            let t = Track::start(self.next_id, state, d, &detections[d], &measurements[d]);
            self.tracks.push(t);
            self.next_id += 1;
        }
        confirmed_now
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::testing::{confirmed, det};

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
        // (iou_max_age, recover_age): the paper's tracker, with recovery,
        // with the IoU matching of confirmed tracks missed up to 3 frames.
        for (iou_max_age, recover_age) in [(1, 0), (1, 90), (3, 0)] {
            let mut ds = DeepSort::new(DeepSortParams {
                iou_max_age,
                recover_age,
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
            if (iou_max_age, recover_age) == (1, 0) {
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
}
