//! Duplicates (`duplicate_iou`, default 0.6, 0 turns it off): of two
//! detections overlapping by more than `duplicate_iou` (IoU), the smaller
//! is dropped, of two the same size the lower-scored (greedy NMS taking
//! the larger box first).
//!
//! Why: the detector's own NMS (IoU 0.7) keeps a vehicle cut by the
//! frame's edge boxed twice, whole and a piece of it; kept, the piece
//! starts a second track on the vehicle. The larger, not the better
//! scored: the piece may score a little higher than the whole.

use crate::image::{greedy_nms, BoxXyxy};
use crate::track::deepsort::TrackInput;

/// `kept` (indices into `dets`) less the duplicates, ascending.
pub(super) fn without_duplicates(
    dets: &[TrackInput],
    mut kept: Vec<usize>,
    duplicate_iou: f32,
) -> Vec<usize> {
    if duplicate_iou <= 0.0 {
        return kept;
    }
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
    let chosen = greedy_nms(&boxes, duplicate_iou, usize::MAX);
    let mut kept: Vec<usize> = chosen.into_iter().map(|i| kept[i]).collect();
    kept.sort_unstable();
    kept
}

#[cfg(test)]
mod tests {
    use crate::track::deepsort::{DeepSort, DeepSortParams};
    use crate::track::reconcile::kept_detections;
    use crate::track::testing::{confirmed, scored};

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
}
