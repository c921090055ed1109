//! Detections reconciled with the tracks, before association.
//!
//! A box that is the hull of two others may be two vehicles boxed as one,
//! or one vehicle boxed whole and in pieces besides; the confirmed
//! tracks' predicted boxes tell which. Dropped detections neither match a
//! track nor start one. In order:
//!
//! 1. [`unions`] (`union_iou`): a box around two tracked vehicles;
//! 2. [`parts`] (`drop_parts`): a piece of a tracked vehicle another box
//!    fits better;
//! 3. [`duplicates`] (`duplicate_iou`): the smaller of two boxes that
//!    overlap. Last: NMS at `duplicate_iou` would keep a union box and
//!    drop a vehicle's own.
//!
//! A box "fits" a track when their IoU is at least `1 − max_iou_distance`,
//! what the IoU match would accept.

pub mod duplicates;
pub mod parts;
pub mod unions;

use super::deepsort::TrackInput;
use super::params::DeepSortParams;
use crate::image::BoxXyxy;

/// The detections the tracker takes (indices, ascending), given the
/// `tracked` boxes (confirmed tracks' predicted boxes) and the `lost`
/// ones (kept tracks' predicted boxes).
pub(super) fn kept_detections(
    dets: &[TrackInput],
    tracked: &[BoxXyxy],
    lost: &[BoxXyxy],
    p: &DeepSortParams,
) -> Vec<usize> {
    let min_fit = 1.0 - p.max_iou_distance;
    let mut kept: Vec<usize> = (0..dets.len())
        .filter(|&d| !unions::is_union(dets, d, tracked, p.union_iou, min_fit))
        .collect();
    if p.drop_parts {
        let parts = parts::parts_of_tracked(dets, &kept, tracked, lost, min_fit);
        kept.retain(|d| !parts.contains(d));
    }
    duplicates::without_duplicates(dets, kept, p.duplicate_iou)
}
