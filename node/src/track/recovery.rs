//! Recovery (`recover_age`, default 90 frames, 0 turns it off): a
//! vehicle that comes back keeps its id.
//!
//! A confirmed track missed for more than `max_age` frames is not
//! forgotten at once but kept, still predicting, for `recover_age` more
//! frames. A track confirmed in this frame takes over the id (with its
//! hits, class votes and gallery) of a kept track, or of a live confirmed
//! one, that has gone unmatched since before the new one began, when the
//! new box's centre lies inside the old track's χ²(2) 95 % gate and its
//! gallery within `max_cosine_distance` of the old one's; the assignment
//! is optimal, nearest (Mahalanobis distance) first. Appearance is not
//! asked of a new box mostly covered by another vehicle's box, whose
//! colours it shows.
//!
//! Why: Deep SORT alone gives a new id to a vehicle hidden behind another
//! for longer than `max_age`, to one whose score hovers at the detector's
//! confidence threshold, and to one whose box changes shape faster than
//! the constant-velocity filter follows (cut by the frame's edge), which
//! leaves both the χ²(4) gate and the IoU match.

use super::deepsort::{Track, TrackState};
use super::kalman::{xyah, GATE_CHI2_2};
use super::matching::{min_cost_matching, INFEASIBLE};
use super::params::DeepSortParams;

/// Forgets the kept tracks unseen for more than `max_age + recover_age`
/// frames.
pub(super) fn forget_expired(lost: &mut Vec<Track>, p: &DeepSortParams) {
    let kept = p.max_age.saturating_add(p.recover_age);
    lost.retain(|t| t.time_since_update <= kept);
}

/// A track a new one may continue: live (index into the tracks) or kept
/// (index into the lost ones).
#[derive(Debug, Clone, Copy)]
enum Candidate {
    Live(usize),
    Lost(usize),
}

/// The tracks `confirmed_now` (indices into `tracks`, confirmed in this
/// update) take over the ids of tracks they may continue (see the module
/// docs); a live track taken over is marked deleted, a kept one removed
/// from `lost`.
pub(super) fn recover(
    tracks: &mut [Track],
    lost: &mut Vec<Track>,
    confirmed_now: &[usize],
    p: &DeepSortParams,
) {
    if confirmed_now.is_empty() || p.recover_age == 0 {
        return;
    }
    let cands = candidates(tracks, lost, confirmed_now);
    if cands.is_empty() {
        return;
    }
    let cost = takeover_cost(tracks, lost, confirmed_now, &cands, p);
    let cols: Vec<usize> = (0..cands.len()).collect();
    let (m, _, _) = min_cost_matching(&cost, confirmed_now, &cols, GATE_CHI2_2 as f32);
    let mut taken_lost: Vec<usize> = Vec::new();
    for (k, c) in m {
        let old = match cands[c] {
            Candidate::Live(i) => {
                tracks[i].state = TrackState::Deleted;
                tracks[i].clone()
            }
            Candidate::Lost(i) => {
                taken_lost.push(i);
                lost[i].clone()
            }
        };
        tracks[k].absorb(old, p.nn_budget);
    }
    taken_lost.sort_unstable();
    for l in taken_lost.into_iter().rev() {
        lost.remove(l);
    }
}

/// The live confirmed tracks unmatched this frame (other than the new
/// ones), then every kept one.
fn candidates(tracks: &[Track], lost: &[Track], confirmed_now: &[usize]) -> Vec<Candidate> {
    (0..tracks.len())
        .filter(|&k| {
            let t = &tracks[k];
            t.state == TrackState::Confirmed
                && t.time_since_update > 0
                && !confirmed_now.contains(&k)
        })
        .map(Candidate::Live)
        .chain((0..lost.len()).map(Candidate::Lost))
        .collect()
}

/// Whether track `k`'s box is mostly covered by another confirmed
/// vehicle seen since it began (its box, or its filter's when missed this
/// frame).
fn covered(tracks: &[Track], k: usize) -> bool {
    let t = &tracks[k];
    tracks.iter().enumerate().any(|(j, o)| {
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
}

/// The cost (row-major, `confirmed_now` × `cands`) of each new track
/// taking over each candidate: the squared Mahalanobis distance of the
/// new box's centre, [`INFEASIBLE`] outside the gates.
fn takeover_cost(
    tracks: &[Track],
    lost: &[Track],
    confirmed_now: &[usize],
    cands: &[Candidate],
    p: &DeepSortParams,
) -> Vec<f32> {
    let covered: Vec<bool> = confirmed_now.iter().map(|&k| covered(tracks, k)).collect();
    confirmed_now
        .iter()
        .zip(&covered)
        .flat_map(|(&k, &covered)| cands.iter().map(move |&c| (k, covered, c)))
        .map(|(k, covered, c)| {
            let t = &tracks[k];
            let old = match c {
                Candidate::Live(i) => &tracks[i],
                Candidate::Lost(i) => &lost[i],
            };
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
        .collect()
}

impl Track {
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

#[cfg(test)]
mod tests {
    use crate::image::BoxXyxy;
    use crate::track::deepsort::{DeepSort, DeepSortParams, TrackInput, TrackState};
    use crate::track::testing::{confirmed, det};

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
}
