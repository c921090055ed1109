//! Parts (`drop_parts`, default on): a detection that is a piece of a
//! tracked vehicle another detection boxes better is dropped.
//!
//! A detection is a part when it fits exactly one box of the confirmed
//! and the kept (lost) tracks, a confirmed one's; another detection, no
//! smaller, is that track's best fit; and the hull of the two fits the
//! track no worse than the part alone. A box that also fits a kept track
//! stays: it may be that vehicle coming back.
//!
//! Why: a vehicle cut by the frame's edge is boxed whole and in halves,
//! or in two halves, and each half would start a second track on it.

use crate::image::BoxXyxy;
use crate::track::deepsort::TrackInput;

/// Of the detections `cands` (indices into `dets`), the parts (see the
/// module docs) of the `tracked` boxes, given the `lost` ones; a box fits
/// a track at IoU `min_fit` or more.
pub(super) fn parts_of_tracked(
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

#[cfg(test)]
mod tests {
    use crate::track::deepsort::DeepSortParams;
    use crate::track::reconcile::kept_detections;
    use crate::track::testing::scored;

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
}
