//! Unions (`union_iou`, default 0.85, 0 turns it off): a detection that
//! is two tracked vehicles boxed as one is dropped.
//!
//! A detection is a union when it is, to IoU `union_iou`, the hull of two
//! other detections that are not one box (IoU of the two at most ½), each
//! fitting a different confirmed track better than the union fits it.
//! That last condition tells two vehicles from one boxed whole and in two
//! halves besides, whose whole box is its own track's best fit.
//!
//! Why: the detector sometimes boxes two vehicles together besides each
//! alone; the union box would take one of their tracks or start a third.

use crate::image::BoxXyxy;
use crate::track::deepsort::TrackInput;

/// Whether detection `d` of `dets` is a union (see the module docs) of
/// two of the `tracked` boxes, to IoU `min_iou` (`union_iou`); a box fits
/// a track at IoU `min_fit` or more.
pub(super) fn is_union(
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
    use crate::track::deepsort::{DeepSort, DeepSortParams};
    use crate::track::reconcile::kept_detections;
    use crate::track::testing::{confirmed, det, scored};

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
}
