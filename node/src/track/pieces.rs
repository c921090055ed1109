//! Piece tracks (`piece_iou`, default 0.7, 0 turns it off), settled
//! before the IoU match.
//!
//! A detection that is, to IoU `piece_iou`, the hull of a confirmed
//! track's predicted box and a tentative track's, with each of the two
//! boxes more than half inside it, and that is the detection the
//! confirmed track fits best, is the confirmed track's vehicle boxed
//! whole, and the tentative track one of its pieces: the detection goes
//! to the confirmed track, the tentative track gets none (and ends).
//! Pairs are taken best fit first, each track and detection once.
//!
//! Why: a vehicle boxed in pieces for a few frames starts a tentative
//! track on a piece; boxed whole again, its box may overlap that piece
//! more than the confirmed track's predicted box, and the IoU match alone
//! would confirm the piece's track on it. This is the mirror of
//! [`super::reconcile::unions`], which takes the hull of two *confirmed*
//! tracks' boxes for two vehicles.

use super::deepsort::{Track, TrackInput};
use crate::image::BoxXyxy;

/// The detections (of `dets`) that are wholes of one of the `confirmed`
/// tracks and one of the `tentative` ones (indices into `tracks`):
/// (confirmed track, detection) pairs, best first, and the tentative
/// tracks so found to be pieces. None when `piece_iou` is 0.
pub(super) fn wholes(
    tracks: &[Track],
    confirmed: &[usize],
    tentative: &[usize],
    dets: &[usize],
    detections: &[TrackInput],
    piece_iou: f32,
) -> (Vec<(usize, usize)>, Vec<usize>) {
    if piece_iou <= 0.0 {
        return (Vec::new(), Vec::new());
    }
    let tentative: Vec<(usize, BoxXyxy)> = tentative
        .iter()
        .map(|&u| (u, tracks[u].predicted_box()))
        .collect();
    let mut found: Vec<(f32, usize, usize, usize)> = Vec::new();
    for &c in confirmed {
        let bc = tracks[c].predicted_box();
        // Only the box the confirmed track fits best: where its vehicle
        // also has a box of its own, a hull is two vehicles.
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
            if fit >= piece_iou && inside(&bc) && inside(&bu) {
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

#[cfg(test)]
mod tests {
    use crate::track::deepsort::{DeepSort, DeepSortParams};
    use crate::track::testing::{confirmed, scored};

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
}
