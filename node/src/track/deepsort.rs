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
//! `max_iou_distance`; the paper: confirmed ones missed only last frame).
//! Assignments are solved optimally (Kuhn–Munkres, from the `pathfinding`
//! crate). A track is confirmed after `n_init` hits in a row, a tentative
//! track dies when missed, a confirmed one after `max_age` frames unseen.
//!
//! The thesis sets `max_cosine_distance` to 2, which lets every pair
//! through (cosine distance of unit vectors is at most 2): appearance then
//! only orders candidates. The default here, 0.3, gates with the built-in
//! colour descriptor (same vehicle: ≲ 0.05 between frames; different
//! paint: ≳ 0.5).
//!
//! `iou_max_age` is 10 here (`max_age`), not the paper's 1: a box cut by
//! the frame's edge grows or shrinks on one side only, and the
//! constant-velocity filter's gate does not hold it. On `t07` camera 6 a
//! truck entering beside the camera was 14–20 beyond the χ²(4) gate of
//! 9.5 at IoU 0.45–0.5 and, missed twice, started a second track; on
//! `t11` camera 7 the far truck at the top of the frame, missed 4 frames,
//! did the same.
//!
//! Additions to the paper, for two trucks of one paint passing each other
//! on `t08`–`t11` and for far trucks cut by the top of the frame, which
//! the detector boxes in pieces (measured in `node/README.md`):
//!
//! - *Recovery.* A confirmed track missed for more than `max_age` frames
//!   is not forgotten at once but kept, still predicting, for
//!   `recover_age` more frames. A newly confirmed track takes over the id
//!   of a kept track, or of a confirmed one that has gone unmatched since
//!   before the new one began, when its centre lies inside that track's
//!   χ²(2) 95 % gate and its appearance within `max_cosine_distance`
//!   (optimal assignment, nearest first); appearance is not asked of a
//!   box mostly covered by another vehicle's, whose colours it shows. A
//!   truck hidden behind the other for 80 frames, one at the far end of
//!   the view whose score hovers at the confidence threshold, or one
//!   entering fast at the frame's edge (its box cut, the filter's
//!   velocity wrong) then keeps its id; Deep SORT alone starts a new one
//!   each time. `recover_age` 0 is the paper's tracker.
//! - *Boxes reconciled with the tracks*, before association; dropped
//!   detections neither match a track nor start one. A box that is the
//!   hull of two others together may be two vehicles or one boxed whole
//!   and in two halves; the tracks tell which.
//!   - *Unions* (`union_iou`): a box that is, to IoU `union_iou`, the hull
//!     of two other boxes that are not one (IoU of the two at most ½) and
//!     that fit two different confirmed tracks better than it does (IoU
//!     with their predicted boxes, within the IoU match's
//!     `max_iou_distance`) is two vehicles boxed as one (on `t08` camera
//!     10 the detector boxes both trucks together besides each alone).
//!   - *Parts* (`drop_parts`): a box that fits one confirmed track and no
//!     other live or kept one, that a no smaller box fits best, and that
//!     together with that box fits it no worse than alone, is a piece of
//!     that vehicle (`t12` camera 4: the far truck boxed in two halves,
//!     or whole and in halves, each half starting a second track on it).
//!   - *Duplicates* (`duplicate_iou`): then, of two boxes overlapping by
//!     more than `duplicate_iou`, the smaller is dropped, of two the same
//!     size the lower-scored (the far truck cut by the top of the frame
//!     is boxed twice, at IoU 0.64–0.70, under NMS's 0.7, on `t09` and
//!     `t10` camera 7). The larger, not the better-scored: such a pair is
//!     the truck whole and one of its pieces, and the piece may score a
//!     little higher (`t10` camera 7, frame 202: 0.54 against 0.52); kept,
//!     it started a second track on the truck, whose own track coasted on
//!     another piece's box 84 px off, beyond its recovery gate. This
//!     comes last: NMS at `duplicate_iou` would keep a union box and drop
//!     a truck's own.
//!
//!   0 (`false`) turns each off.
//! - *Piece tracks* (`piece_iou`): in the IoU matching, a box that is,
//!   to IoU `piece_iou`, the hull of a confirmed track's predicted box and
//!   a tentative track's, each mostly inside it, is the confirmed track's
//!   vehicle boxed whole, and the tentative track one of its pieces: the
//!   box goes to the confirmed track, the tentative one gets none (and
//!   ends). A far truck cut by the top of the frame and boxed in halves
//!   lost its id without it: its track followed one half, the other half
//!   started a tentative track, and the whole box, back, overlapped that
//!   half more and confirmed it (`t12` camera 4, frame 443). The mirror
//!   of the union rule, which takes the hull of two confirmed tracks'
//!   boxes for two vehicles; matching confirmed tracks before tentative
//!   ones outright made three switches (`node/README.md`).

use pathfinding::kuhn_munkres::kuhn_munkres_min;
use pathfinding::matrix::Matrix;

use super::appearance::cosine_distance;
use super::kalman::{corners, xyah, Gaussian, GATE_CHI2_2, GATE_CHI2_4};
use crate::detect::yolo::{greedy_nms, BoxXyxy, Detection};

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
    /// Frames a track lost after `max_age` is kept for a new track to
    /// take its id over (0: none; see the module docs).
    pub recover_age: u32,
    /// A box this close (IoU) to the hull of a confirmed track's box and
    /// a tentative one's goes to the confirmed track (0: never; see the
    /// module docs).
    pub piece_iou: f32,
    /// A detection this close (IoU) to the hull of two others that fit
    /// two tracks is dropped (0: none; see the module docs).
    pub union_iou: f32,
    /// A detection overlapping a larger one (or one the same size and
    /// better scored) by more than this (IoU) is dropped (0: none; see
    /// the module docs).
    pub duplicate_iou: f32,
    /// Drop detections that are parts of a tracked vehicle boxed better
    /// by another (see the module docs).
    pub drop_parts: bool,
}

impl Default for DeepSortParams {
    fn default() -> Self {
        Self {
            max_cosine_distance: 0.3,
            nn_budget: 100,
            max_iou_distance: 0.7,
            max_age: 10,
            n_init: 3,
            iou_max_age: 10,
            recover_age: 90,
            piece_iou: 0.7,
            union_iou: 0.85,
            duplicate_iou: 0.6,
            drop_parts: true,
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

    /// Keeps the newest `budget` features (at least one).
    fn trim_gallery(&mut self, budget: usize) {
        let excess = self.gallery.len().saturating_sub(budget.max(1));
        self.gallery.drain(..excess);
    }

    /// Takes over `old`'s identity: its id, hits, class votes and gallery
    /// (older features first).
    fn absorb(&mut self, old: Track, budget: usize) {
        self.id = old.id;
        self.hits += old.hits;
        let mut gallery = old.gallery;
        gallery.append(&mut self.gallery);
        self.gallery = gallery;
        self.trim_gallery(budget);
        if self.class_votes.len() < old.class_votes.len() {
            self.class_votes.resize(old.class_votes.len(), 0);
        }
        for (v, o) in self.class_votes.iter_mut().zip(&old.class_votes) {
            *v += o;
        }
    }

    /// The smallest appearance distance between two tracks' galleries (0
    /// when either has none: appearance unknown).
    fn gallery_cost(&self, other: &Track) -> f32 {
        if self.gallery.is_empty() || other.gallery.is_empty() {
            return 0.0;
        }
        other
            .gallery
            .iter()
            .map(|f| self.appearance_cost(f))
            .fold(2.0, f32::min)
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

    /// One frame: predict, associate `detections`, update, start and end
    /// tracks. Afterwards each track's `detection` names the detection it
    /// was matched to in this frame, if any.
    pub fn update(&mut self, detections: &[TrackInput]) {
        for t in self.tracks.iter_mut().chain(&mut self.lost) {
            t.filter.predict();
            t.age += 1;
            t.time_since_update += 1;
            t.detection = None;
        }
        let p = self.params;
        let kept = p.max_age.saturating_add(p.recover_age);
        self.lost.retain(|t| t.time_since_update <= kept);
        let tracked: Vec<BoxXyxy> = self
            .tracks
            .iter()
            .filter(|t| t.state == TrackState::Confirmed)
            .map(Track::predicted_box)
            .collect();
        let lost: Vec<BoxXyxy> = self.lost.iter().map(Track::predicted_box).collect();
        let all_dets = kept_detections(detections, &tracked, &lost, &p);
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
        // IoU matching: tentative tracks, and confirmed ones missed for at
        // most `iou_max_age` frames. First (`piece_iou`), a box that is the
        // hull of a confirmed track's and a tentative one's goes to the
        // confirmed track, and the tentative one, a piece of its vehicle,
        // to none.
        let iou_confirmed: Vec<usize> = unmatched_tracks_a
            .iter()
            .copied()
            .filter(|&k| self.tracks[k].time_since_update <= p.iou_max_age)
            .collect();
        let (whole, pieces) = if p.piece_iou > 0.0 {
            self.wholes(&iou_confirmed, &unconfirmed, &unmatched_dets, detections)
        } else {
            (Vec::new(), Vec::new())
        };
        unmatched_dets.retain(|d| !whole.iter().any(|&(_, wd)| wd == *d));
        let iou_rows: Vec<usize> = unconfirmed
            .iter()
            .copied()
            .filter(|k| !pieces.contains(k))
            .chain(
                iou_confirmed
                    .into_iter()
                    .filter(|&k| !whole.iter().any(|&(wk, _)| wk == k)),
            )
            .collect();
        matches.extend(whole);
        let cost: Vec<f32> = iou_rows
            .iter()
            .flat_map(|&k| {
                let b = self.tracks[k].predicted_box();
                unmatched_dets.iter().map(move |&d| (b, d))
            })
            .map(|(b, d)| 1.0 - b.iou(&detections[d].bbox))
            .collect();
        let (m, _, unmatched_dets) =
            min_cost_matching(&cost, &iou_rows, &unmatched_dets, p.max_iou_distance);
        matches.extend(m);

        let mut matched = vec![false; self.tracks.len()];
        let mut confirmed_now = Vec::new();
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
                t.trim_gallery(p.nn_budget);
            }
            if t.state == TrackState::Tentative && t.hits >= p.n_init {
                t.state = TrackState::Confirmed;
                confirmed_now.push(k);
            }
        }
        for (k, t) in self.tracks.iter_mut().enumerate() {
            if matched[k] {
                continue;
            }
            if t.state == TrackState::Confirmed && t.time_since_update > p.max_age {
                if p.recover_age > 0 {
                    self.lost.push(t.clone());
                }
                t.state = TrackState::Deleted;
            } else if t.state == TrackState::Tentative {
                t.state = TrackState::Deleted;
            }
        }
        for &d in &unmatched_dets {
            let det = &detections[d];
            let mut class_votes = vec![0; det.class + 1];
            class_votes[det.class] = 1;
            let state = if p.n_init <= 1 {
                confirmed_now.push(self.tracks.len());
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
        self.recover(&confirmed_now);
        self.tracks.retain(|t| t.state != TrackState::Deleted);
    }

    /// The boxes (of `dets`) that are, to IoU `piece_iou`, the hull of
    /// the predicted boxes of one of the `confirmed` tracks and one of the
    /// `tentative` ones, each box of the two mostly inside it, and the
    /// box of them that the confirmed track fits best: (confirmed track,
    /// box) pairs, best first, each track and box once; and the tentative
    /// tracks so found to be pieces.
    fn wholes(
        &self,
        confirmed: &[usize],
        tentative: &[usize],
        dets: &[usize],
        detections: &[TrackInput],
    ) -> (Vec<(usize, usize)>, Vec<usize>) {
        let tentative: Vec<(usize, BoxXyxy)> = tentative
            .iter()
            .map(|&u| (u, self.tracks[u].predicted_box()))
            .collect();
        let mut found: Vec<(f32, usize, usize, usize)> = Vec::new();
        for &c in confirmed {
            let bc = self.tracks[c].predicted_box();
            // Only the box the confirmed track fits best: where its
            // vehicle also has a box of its own, a hull is two vehicles.
            let Some(d) = dets.iter().copied().max_by(|&a, &b| {
                bc.iou(&detections[a].bbox)
                    .total_cmp(&bc.iou(&detections[b].bbox))
            }) else {
                continue;
            };
            let db = &detections[d].bbox;
            let inside = |b: &BoxXyxy| db.intersection(b) > 0.5 * b.area();
            for &(u, bu) in &tentative {
                let fit = db.iou(&bc.hull(&bu));
                if fit >= self.params.piece_iou && inside(&bc) && inside(&bu) {
                    found.push((fit, c, u, d));
                }
            }
        }
        found.sort_by(|a, b| b.0.total_cmp(&a.0));
        let (mut whole, mut pieces) = (Vec::new(), Vec::new());
        for (_, c, u, d) in found {
            let used = whole.iter().any(|&(wc, wd)| wc == c || wd == d) || pieces.contains(&u);
            if !used {
                whole.push((c, d));
                pieces.push(u);
            }
        }
        (whole, pieces)
    }

    /// Tracks confirmed in this update (indices into `tracks`) take over
    /// the ids of tracks they may continue: kept lost ones, and confirmed
    /// ones unmatched since before the new one began (see the module docs).
    fn recover(&mut self, confirmed_now: &[usize]) {
        if confirmed_now.is_empty() || self.params.recover_age == 0 {
            return;
        }
        let p = self.params;
        // Candidates: (live?, index).
        let cands: Vec<(bool, usize)> = (0..self.tracks.len())
            .filter(|&k| {
                let t = &self.tracks[k];
                t.state == TrackState::Confirmed
                    && t.time_since_update > 0
                    && !confirmed_now.contains(&k)
            })
            .map(|k| (true, k))
            .chain((0..self.lost.len()).map(|l| (false, l)))
            .collect();
        if cands.is_empty() {
            return;
        }
        // Whether each new track's box is mostly covered by another
        // vehicle seen since it began (its box, or its filter's when
        // missed this frame).
        let covered: Vec<bool> = confirmed_now
            .iter()
            .map(|&k| {
                let t = &self.tracks[k];
                self.tracks.iter().enumerate().any(|(j, o)| {
                    let b = if o.time_since_update == 0 {
                        o.bbox
                    } else {
                        o.predicted_box()
                    };
                    j != k
                        && o.state == TrackState::Confirmed
                        && o.time_since_update < t.age
                        && b.intersection(&t.bbox) > 0.5 * t.bbox.area()
                })
            })
            .collect();
        let cost: Vec<f32> = confirmed_now
            .iter()
            .zip(&covered)
            .flat_map(|(&k, &covered)| cands.iter().map(move |&c| (k, covered, c)))
            .map(|(k, covered, (live, i))| {
                let t = &self.tracks[k];
                let old = if live { &self.tracks[i] } else { &self.lost[i] };
                // The old track must have been unseen since before the new
                // one began: otherwise they are two vehicles.
                if old.time_since_update < t.age {
                    return INFEASIBLE;
                }
                let d = old
                    .filter
                    .centre_distance(&xyah(t.bbox.x1, t.bbox.y1, t.bbox.x2, t.bbox.y2));
                // A box mostly covered by another vehicle's shows that
                // vehicle's colours: appearance says nothing then.
                if d > GATE_CHI2_2 || (!covered && t.gallery_cost(old) > p.max_cosine_distance) {
                    INFEASIBLE
                } else {
                    d as f32
                }
            })
            .collect();
        let cols: Vec<usize> = (0..cands.len()).collect();
        let (m, _, _) = min_cost_matching(&cost, confirmed_now, &cols, GATE_CHI2_2 as f32);
        let mut taken_lost: Vec<usize> = Vec::new();
        for (k, c) in m {
            let (live, i) = cands[c];
            let old = if live {
                self.tracks[i].state = TrackState::Deleted;
                self.tracks[i].clone()
            } else {
                taken_lost.push(i);
                self.lost[i].clone()
            };
            self.tracks[k].absorb(old, p.nn_budget);
        }
        taken_lost.sort_unstable();
        for l in taken_lost.into_iter().rev() {
            self.lost.remove(l);
        }
    }
}

/// The detections the tracker takes (indices): not the hull of two
/// others that fit two of the `tracked` (predicted boxes of confirmed
/// tracks; `union_iou`), not a part of a tracked vehicle that another
/// detection boxes better (`drop_parts`; `lost`: kept tracks' predicted
/// boxes), and not overlapping a larger one (or one the same size and
/// better scored) by more than `duplicate_iou` (see the module docs).
fn kept_detections(
    dets: &[TrackInput],
    tracked: &[BoxXyxy],
    lost: &[BoxXyxy],
    p: &DeepSortParams,
) -> Vec<usize> {
    let min_fit = 1.0 - p.max_iou_distance;
    let mut kept: Vec<usize> = (0..dets.len())
        .filter(|&d| !is_union(dets, d, tracked, p.union_iou, min_fit))
        .collect();
    if p.drop_parts {
        let parts = parts_of_tracked(dets, &kept, tracked, lost, min_fit);
        kept.retain(|d| !parts.contains(d));
    }
    if p.duplicate_iou > 0.0 {
        // The larger box first: it boxes more of the vehicle.
        kept.sort_by(|&a, &b| {
            dets[b]
                .bbox
                .area()
                .total_cmp(&dets[a].bbox.area())
                .then(dets[b].score.total_cmp(&dets[a].score))
                .then(a.cmp(&b))
        });
        let boxes: Vec<BoxXyxy> = kept.iter().map(|&d| dets[d].bbox).collect();
        let chosen = greedy_nms(&boxes, p.duplicate_iou, usize::MAX);
        kept = chosen.into_iter().map(|i| kept[i]).collect();
        kept.sort_unstable();
    }
    kept
}

/// Of the detections `cands`, those that are parts of a tracked vehicle
/// boxed better by another: each fits (IoU at least `min_fit`) one of
/// the `tracked` boxes and no other tracked or `lost` box; another
/// detection, no smaller, fits that one best; and the hull of the two
/// fits it no worse than the part alone. A far truck cut by the top of
/// the frame is boxed whole and in halves, or in two halves (`t12`
/// camera 4); each half would start a second track on it. A box that
/// also fits a kept track may be that vehicle coming back (`t09` camera
/// 8: the far truck's box inside the near one's as it reappears).
fn parts_of_tracked(
    dets: &[TrackInput],
    cands: &[usize],
    tracked: &[BoxXyxy],
    lost: &[BoxXyxy],
    min_fit: f32,
) -> Vec<usize> {
    let best: Vec<Option<usize>> = tracked
        .iter()
        .map(|t| {
            cands
                .iter()
                .copied()
                .map(|d| (d, dets[d].bbox.iou(t)))
                .filter(|&(_, f)| f >= min_fit)
                .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                .map(|(d, _)| d)
        })
        .collect();
    cands
        .iter()
        .copied()
        .filter(|&x| {
            let bx = &dets[x].bbox;
            let fit: Vec<usize> = tracked
                .iter()
                .chain(lost)
                .enumerate()
                .filter(|(_, t)| bx.iou(t) >= min_fit)
                .map(|(k, _)| k)
                .collect();
            let [k] = fit[..] else {
                return false;
            };
            match best.get(k).copied().flatten() {
                Some(y) if y != x => {
                    let (by, t) = (&dets[y].bbox, &tracked[k]);
                    bx.area() <= by.area() && bx.hull(by).iou(t) >= bx.iou(t)
                }
                _ => false,
            }
        })
        .collect()
}

/// Whether detection `d` is two tracked vehicles boxed as one: the hull,
/// to IoU `min_iou`, of two other detections that are not one box, each
/// fitting a different one of the `tracked` boxes (IoU at least
/// `min_fit`) better than `d` fits it. The last condition tells two
/// vehicles from one boxed whole and in two halves besides (a far truck
/// cut by the top of the frame, `t12` camera 4), whose whole box is its
/// track's best fit.
fn is_union(
    dets: &[TrackInput],
    d: usize,
    tracked: &[BoxXyxy],
    min_iou: f32,
    min_fit: f32,
) -> bool {
    if min_iou <= 0.0 {
        return false;
    }
    let b = &dets[d].bbox;
    // The tracks each other detection fits better than `d`.
    let fits = |o: &BoxXyxy| -> Vec<usize> {
        (0..tracked.len())
            .filter(|&k| {
                let f = o.iou(&tracked[k]);
                f >= min_fit && f > b.iou(&tracked[k])
            })
            .collect()
    };
    let others: Vec<(&BoxXyxy, Vec<usize>)> = dets
        .iter()
        .enumerate()
        .filter(|&(j, o)| j != d && o.bbox.iou(b) < min_iou)
        .map(|(_, o)| (&o.bbox, fits(&o.bbox)))
        .filter(|(_, f)| !f.is_empty())
        .collect();
    others.iter().enumerate().any(|(i, (x, fx))| {
        others[i + 1..].iter().any(|(y, fy)| {
            x.iou(y) <= 0.5
                && x.hull(y).iou(b) >= min_iou
                && fx.iter().any(|kx| fy.iter().any(|ky| kx != ky))
        })
    })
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

    /// A detection with box `(x1, y1, x2, y2)` and `score`, colour 0.
    fn scored(x1: f32, y1: f32, x2: f32, y2: f32, score: f32) -> TrackInput {
        TrackInput {
            bbox: BoxXyxy { x1, y1, x2, y2 },
            score,
            ..det(0.0, 0.0, 0)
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

    #[test]
    fn a_track_lost_longer_than_max_age_is_recovered_with_its_id() {
        // A truck hidden for 40 frames (> max_age 10) comes back near where
        // it was heading; a second one of another colour elsewhere gets a
        // new id.
        let mut ds = DeepSort::new(DeepSortParams::default());
        for k in 0..10 {
            ds.update(&[det(100.0 + 2.0 * k as f32, 300.0, 0)]);
        }
        assert_eq!(confirmed(&ds), vec![(1, 0)]);
        for _ in 0..40 {
            ds.update(&[]);
        }
        assert!(ds.tracks().is_empty() && ds.knows(1));
        for k in 50..56 {
            ds.update(&[
                det(100.0 + 2.0 * k as f32, 300.0, 0),
                det(900.0, 500.0 - 3.0 * k as f32, 1),
            ]);
        }
        let mut c = confirmed(&ds);
        c.sort();
        assert_eq!(c[0], (1, 0), "{c:?}");
        assert!(c[1].0 > 2 && c[1].1 == 1, "{c:?}");
        // The paper's tracker: a new id.
        let mut ds = DeepSort::new(DeepSortParams {
            recover_age: 0,
            ..DeepSortParams::default()
        });
        for k in (0..10).chain(50..56) {
            if k == 50 {
                for _ in 0..40 {
                    ds.update(&[]);
                }
            }
            ds.update(&[det(100.0 + 2.0 * k as f32, 300.0, 0)]);
        }
        assert!(confirmed(&ds)[0].0 > 1 && !ds.knows(1));
    }

    #[test]
    fn a_lost_track_is_not_recovered_far_from_its_path_nor_in_another_colour() {
        for (x, colour) in [(700.0, 0), (120.0, 1)] {
            let mut ds = DeepSort::new(DeepSortParams::default());
            for k in 0..10 {
                ds.update(&[det(100.0 + 2.0 * k as f32, 300.0, 0)]);
            }
            for _ in 0..15 {
                ds.update(&[]);
            }
            for k in 0..4 {
                ds.update(&[det(x + 2.0 * k as f32, 300.0, colour)]);
            }
            assert!(confirmed(&ds)[0].0 > 1, "x {x}, colour {colour}");
        }
        // Kept no longer than recover_age.
        let mut ds = DeepSort::new(DeepSortParams::default());
        for k in 0..10 {
            ds.update(&[det(100.0, 300.0, 0)]);
            assert!(k < 2 || ds.knows(1));
        }
        for _ in 0..=(10 + 90) {
            ds.update(&[]);
        }
        assert!(!ds.knows(1));
    }

    #[test]
    fn a_box_around_two_tracked_vehicles_is_dropped_but_a_vehicle_over_another_is_kept() {
        let b = |x1: f32, y1: f32, x2: f32, y2: f32, colour: usize| TrackInput {
            bbox: BoxXyxy { x1, y1, x2, y2 },
            ..det(0.0, 0.0, colour)
        };
        // t08 camera 10, frame 827: the far truck, the near truck, both.
        let dets = [
            b(45.0, 68.0, 595.0, 319.0, 0),
            b(10.0, 68.0, 586.0, 736.0, 0),
            b(5.0, 286.0, 573.0, 723.0, 0),
        ];
        let tracked = [dets[0].bbox, dets[2].bbox].map(|t| BoxXyxy {
            x1: t.x1 + 8.0,
            x2: t.x2 + 8.0,
            ..t
        });
        let (p, fit) = (DeepSortParams::default().union_iou, 0.3);
        assert!(is_union(&dets, 1, &tracked, p, fit));
        assert!(!is_union(&dets, 0, &tracked, p, fit) && !is_union(&dets, 2, &tracked, p, fit));
        assert!(!is_union(&dets, 1, &tracked, 0.0, fit));
        // Untracked, or only one of them tracked, the two are not known
        // to be two vehicles.
        assert!(!is_union(&dets, 1, &[], p, fit));
        assert!(!is_union(&dets, 1, &tracked[..1], p, fit));
        // Two boxes that overlap by more than half are not two vehicles.
        let dets = [
            b(0.0, 0.0, 100.0, 100.0, 0),
            b(0.0, 0.0, 100.0, 90.0, 0),
            b(0.0, 10.0, 100.0, 100.0, 0),
        ];
        let tracked = [dets[1].bbox, dets[2].bbox];
        assert!(!is_union(&dets, 0, &tracked, p, fit));
        // Through the tracker: the two trucks tracked, then the union box
        // besides them neither starts a track nor takes one's place.
        let mut ds = DeepSort::new(DeepSortParams::default());
        let frame = |k: f32, union: bool| {
            let mut f = vec![
                b(45.0 + k, 68.0, 595.0 + k, 319.0, 0),
                b(5.0 - k, 286.0, 573.0 - k, 723.0, 2),
            ];
            if union {
                f.push(b(10.0, 68.0, 586.0, 736.0, 1));
            }
            f
        };
        for k in 0..4 {
            ds.update(&frame(k as f32, false));
        }
        for k in 4..10 {
            ds.update(&frame(k as f32, true));
            let mut c = confirmed(&ds);
            c.sort();
            assert_eq!(c, vec![(1, 0), (2, 1)], "frame {k}");
        }
        assert_eq!(ds.tracks().len(), 2);
    }

    #[test]
    fn a_far_truck_boxed_whole_and_in_two_halves_keeps_its_whole_box() {
        // t12 camera 4, frame 443: the truck at the top of the frame boxed
        // whole and in two halves whose hull is the whole (IoU 0.87); its
        // track's predicted box fits the left half, nothing the right.
        let b = scored;
        let dets = [
            b(261.0, -3.0, 414.0, 70.0, 0.76),
            b(307.0, -1.0, 421.0, 67.0, 0.57),
            b(257.0, 0.0, 379.0, 63.0, 0.53),
        ];
        let tracked = [b(232.0, 0.0, 353.0, 59.0, 0.0).bbox];
        let p = DeepSortParams::default();
        assert!(!is_union(&dets, 0, &tracked, p.union_iou, 0.3));
        // The halves then go as duplicates of the whole.
        assert_eq!(kept_detections(&dets, &tracked, &[], &p), vec![0]);
    }

    #[test]
    fn a_half_of_a_tracked_truck_is_dropped_unless_it_is_a_tracks_best_fit() {
        // t12 camera 4, frame 411: the far truck boxed in two halves; its
        // track's predicted box fits the right one best, the left at IoU
        // 0.33, and the two together better still.
        let b = scored;
        let dets = [
            b(259.0, 2.0, 366.0, 55.0, 0.54),
            b(220.0, 0.0, 291.0, 41.0, 0.53),
        ];
        let tracked = [b(235.0, 0.0, 353.0, 53.0, 0.0).bbox];
        let p = DeepSortParams::default();
        assert_eq!(kept_detections(&dets, &tracked, &[], &p), vec![0]);
        let off = DeepSortParams {
            drop_parts: false,
            ..p
        };
        assert_eq!(kept_detections(&dets, &tracked, &[], &off), vec![0, 1]);
        // A box that a kept (lost) track fits too may be that vehicle's.
        let lost = [dets[1].bbox];
        assert_eq!(kept_detections(&dets, &tracked, &lost, &p), vec![0, 1]);
        // Nor is a box beside the track, fitting it at IoU 0.29.
        let beside = [dets[0].clone(), b(300.0, 0.0, 420.0, 53.0, 0.53)];
        assert_eq!(kept_detections(&beside, &tracked, &[], &p), vec![0, 1]);
    }

    #[test]
    fn a_track_whose_box_changes_shape_past_both_gates_is_taken_over_by_its_new_one() {
        // t11 camera 1: a truck entering fast at the frame's right edge;
        // its box, cut by the edge, changes shape faster than the filter
        // follows, fails the χ²(4) gate and the IoU (0.27), and a second
        // track starts on the truck while the first coasts. Here: the
        // same centre, a box 80 × 700 instead of 300 × 350.
        let b = |x1: f32, y1: f32, x2: f32, y2: f32| TrackInput {
            bbox: BoxXyxy { x1, y1, x2, y2 },
            score: 0.7,
            class: 0,
            feature: vec![1.0, 0.0, 0.0, 0.0],
        };
        for recover_age in [0, 90] {
            let mut ds = DeepSort::new(DeepSortParams {
                recover_age,
                ..DeepSortParams::default()
            });
            for _ in 0..4 {
                ds.update(&[b(980.0, 150.0, 1280.0, 500.0)]);
            }
            assert_eq!(confirmed(&ds), vec![(1, 0)]);
            let mut ids = Vec::new();
            for _ in 0..5 {
                ds.update(&[b(1090.0, -25.0, 1170.0, 675.0)]);
                ids.extend(confirmed(&ds).into_iter().map(|c| c.0));
            }
            assert!(!ids.is_empty(), "recover_age {recover_age}");
            assert_eq!(
                ids.iter().all(|&id| id == 1),
                recover_age > 0,
                "recover_age {recover_age}: {ids:?}"
            );
            // The coasting track is gone, not doubled.
            assert_eq!(ds.tracks().len(), 1 + usize::from(recover_age == 0));
        }
    }

    #[test]
    fn a_truck_boxed_in_halves_then_whole_keeps_its_confirmed_track() {
        // t12 camera 4, frames 436–443: a far truck cut by the top of the
        // frame; its track follows the left half, the right half alone
        // starts a tentative track, then the truck is boxed whole, and
        // that box overlaps the right half more (IoU 0.55 against 0.40).
        let b = scored;
        let left = b(256.0, 0.0, 339.0, 59.0, 0.6);
        let right = b(318.0, -1.0, 420.0, 65.0, 0.6);
        let whole = b(261.0, -3.0, 414.0, 70.0, 0.8);
        for first in [true, false] {
            let mut ds = DeepSort::new(DeepSortParams {
                piece_iou: if first { 0.7 } else { 0.0 },
                ..DeepSortParams::default()
            });
            for _ in 0..8 {
                ds.update(std::slice::from_ref(&left));
            }
            ds.update(&[left.clone(), right.clone()]);
            ds.update(std::slice::from_ref(&right));
            ds.update(std::slice::from_ref(&whole));
            let now = confirmed(&ds);
            if first {
                assert_eq!(now, vec![(1, 0)], "tracks {:?}", ds.tracks());
            } else {
                // One assignment: the tentative track takes the whole box
                // and is confirmed on it.
                assert_eq!(now, vec![(2, 0)], "tracks {:?}", ds.tracks());
            }
        }
    }

    #[test]
    fn a_truck_boxed_whole_and_in_a_better_scored_piece_keeps_its_track() {
        // t10 camera 7, frames 192–202: a far truck cut by the top of the
        // frame, its track coasting on a box over its right part; a
        // tentative track begins on its left part; then it is boxed over
        // the left part (0.54) and whole (0.52), the two at IoU 0.70. As
        // duplicates by score the whole box went, the tentative track was
        // confirmed on the piece, 84 px from the coasting track's centre,
        // outside its recovery gate, and the truck changed id.
        let b = scored;
        let right = b(795.0, 1.0, 906.0, 66.0, 0.51);
        let mut ds = DeepSort::new(DeepSortParams::default());
        for _ in 0..8 {
            ds.update(std::slice::from_ref(&right));
        }
        for _ in 0..7 {
            ds.update(&[]);
        }
        ds.update(&[b(697.0, 5.0, 809.0, 82.0, 0.53)]);
        ds.update(&[b(699.0, 4.0, 811.0, 82.0, 0.56)]);
        let left = b(701.0, 1.0, 832.0, 83.0, 0.54);
        let whole = b(702.0, -2.0, 884.0, 81.0, 0.52);
        ds.update(&[left, whole]);
        assert_eq!(confirmed(&ds), vec![(1, 1)], "tracks {:?}", ds.tracks());
    }

    #[test]
    fn a_hull_of_two_vehicles_each_boxed_too_is_no_whole_of_one() {
        // t11 camera 10, frames 100–103: the far truck tracked, the near
        // one entering (tentative), and besides each one's own box the
        // hull of both. The far truck's track takes its own box, not the
        // hull (its box's aspect changed, so the appearance cascade's gate
        // left it to the IoU match), and the near truck's track is no
        // piece of it.
        let b = scored;
        let far = b(88.0, 69.0, 619.0, 360.0, 0.6);
        let near = b(-21.0, 348.0, 506.0, 726.0, 0.6);
        let mut ds = DeepSort::new(DeepSortParams::default());
        for _ in 0..8 {
            ds.update(std::slice::from_ref(&far));
        }
        ds.update(&[far.clone(), near.clone()]);
        let own = b(39.0, 70.0, 595.0, 320.0, 0.77);
        let hull = b(9.0, 68.0, 583.0, 735.0, 0.74);
        let near_own = b(4.0, 290.0, 569.0, 723.0, 0.6);
        ds.update(&[own, hull, near_own]);
        let far_track = ds.tracks().iter().find(|t| t.id == 1).unwrap();
        assert_eq!(far_track.detection, Some(0), "tracks {:?}", ds.tracks());
        // The near truck's track goes on (on the hull: its own box, under
        // it at IoU 0.64 and smaller, is dropped as its duplicate).
        let near_track = ds.tracks().iter().find(|t| t.id == 2).unwrap();
        assert!(near_track.detection.is_some(), "tracks {:?}", ds.tracks());
    }

    #[test]
    fn of_two_overlapping_boxes_the_larger_else_the_higher_scored_is_kept() {
        // t09 camera 7, frame 415: the far truck boxed twice (IoU 0.64).
        let b = scored;
        let dets = [
            b(745.0, 40.0, 1002.0, 250.0, 0.91),
            b(668.0, -3.0, 885.0, 114.0, 0.55),
            b(665.0, 7.0, 832.0, 123.0, 0.50),
        ];
        let p = DeepSortParams::default();
        assert_eq!(kept_detections(&dets, &[], &[], &p), vec![0, 1]);
        // t10 camera 7, frame 202: the far truck boxed over its left part
        // and, a little lower scored, whole (IoU 0.70): the whole stays.
        let piece_and_whole = [
            b(701.0, 1.0, 832.0, 83.0, 0.54),
            b(702.0, -2.0, 884.0, 81.0, 0.52),
        ];
        assert_eq!(kept_detections(&piece_and_whole, &[], &[], &p), vec![1]);
        // Of two boxes the same size, the higher scored.
        let shifted = [
            b(700.0, 0.0, 800.0, 80.0, 0.6),
            b(710.0, 0.0, 810.0, 80.0, 0.7),
        ];
        assert_eq!(kept_detections(&shifted, &[], &[], &p), vec![1]);
        let off = DeepSortParams {
            duplicate_iou: 0.0,
            ..p
        };
        assert_eq!(kept_detections(&dets, &[], &[], &off), vec![0, 1, 2]);
    }

    #[test]
    fn a_truck_coming_out_from_behind_another_is_recovered_though_its_colours_differ() {
        // t09 camera 8: the far truck's box, back from behind the near
        // truck, is mostly covered by the near truck's box and its colour
        // histogram is the near truck's (another colour here).
        let b = |x1: f32, y1: f32, x2: f32, y2: f32, colour: usize| TrackInput {
            bbox: BoxXyxy { x1, y1, x2, y2 },
            ..det(0.0, 0.0, colour)
        };
        let near = |k: usize| b(100.0 + 2.0 * k as f32, 100.0, 900.0, 700.0, 1);
        let mut ds = DeepSort::new(DeepSortParams::default());
        for k in 0..10 {
            ds.update(&[near(k), b(1000.0, 150.0, 1200.0, 400.0, 0)]);
        }
        let far_id = ds.tracks().iter().find(|t| t.bbox.x1 == 1000.0).unwrap().id;
        for k in 10..40 {
            ds.update(&[near(k)]);
        }
        let mut ids = Vec::new();
        for k in 40..45 {
            ds.update(&[near(k), b(700.0, 150.0, 900.0, 400.0, 2)]);
            ids.extend(
                ds.tracks()
                    .iter()
                    .filter(|t| t.state == TrackState::Confirmed && t.bbox.x1 == 700.0)
                    .map(|t| t.id),
            );
        }
        assert!(
            !ids.is_empty() && ids.iter().all(|&id| id == far_id),
            "{ids:?}"
        );
        // Out in the open in that colour, it is another vehicle.
        let mut ds = DeepSort::new(DeepSortParams::default());
        for _ in 0..10 {
            ds.update(&[b(1000.0, 150.0, 1200.0, 400.0, 0)]);
        }
        for _ in 10..40 {
            ds.update(&[]);
        }
        for _ in 40..45 {
            ds.update(&[b(1000.0, 150.0, 1200.0, 400.0, 2)]);
        }
        assert!(confirmed(&ds)[0].0 > 1);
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
