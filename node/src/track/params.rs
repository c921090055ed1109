//! The tracker's settings, the `[track]` section of the node's config.
//!
//! The first five are Deep SORT's, under the paper's names; the rest are
//! this tracker's additions, each turned off by 0 (or `false`), which
//! gives the paper's tracker. Distances are cosine distances of unit
//! features (0 to 2) or `1 − IoU`; ages are frames.
//!
//! | key | default | what |
//! |---|---|---|
//! | `max_cosine_distance` | 0.3 | appearance gate of the cascade and of recovery |
//! | `nn_budget` | 100 | features kept per track |
//! | `max_iou_distance` | 0.7 | largest `1 − IoU` the IoU match accepts |
//! | `max_age` | 10 | frames a confirmed track coasts unmatched |
//! | `n_init` | 3 | hits in a row that confirm a track |
//! | `iou_max_age` | 10 | confirmed tracks missed up to this long still match by IoU |
//! | `recover_age` | 90 | frames a track past `max_age` is kept for [`super::recovery`] |
//! | `piece_iou` | 0.7 | [`super::pieces`]: a hull of a confirmed and a tentative track's boxes |
//! | `union_iou` | 0.85 | [`super::reconcile::unions`]: a box around two tracked vehicles |
//! | `duplicate_iou` | 0.6 | [`super::reconcile::duplicates`]: the smaller of two overlapping boxes |
//! | `drop_parts` | true | [`super::reconcile::parts`]: a piece of a vehicle boxed better by another |

use serde::{Deserialize, Serialize};

/// Deep SORT's parameters (see the module docs for the table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DeepSortParams {
    /// Largest cosine distance (0 to 2) between a detection's feature and
    /// a track's gallery that still matches. The thesis's 2 lets every
    /// pair through (appearance then only orders candidates); 0.3 keeps
    /// one vehicle's frames together and two paints apart with the
    /// built-in colour descriptor.
    pub max_cosine_distance: f32,
    /// Features kept per track, newest first (at least 1).
    pub nn_budget: usize,
    /// Largest `1 − IoU` (0 to 1) the IoU match accepts.
    pub max_iou_distance: f32,
    /// Frames a confirmed track is kept unmatched before it is lost.
    pub max_age: u32,
    /// Hits in a row that confirm a tentative track (at least 1).
    pub n_init: u32,
    /// Confirmed tracks missed for at most this many frames (1 to
    /// `max_age`) take part in the IoU match; the paper's 1 loses a box
    /// cut by the frame's edge, which grows on one side only and leaves
    /// the constant-velocity filter's gate.
    pub iou_max_age: u32,
    /// Frames a track lost after `max_age` is kept for a new track to
    /// take its id over (0: never).
    pub recover_age: u32,
    /// A box this close (IoU, 0 to 1) to the hull of a confirmed track's
    /// box and a tentative one's goes to the confirmed track (0: never).
    pub piece_iou: f32,
    /// A detection this close (IoU, 0 to 1) to the hull of two others
    /// that fit two tracks is dropped (0: never).
    pub union_iou: f32,
    /// Of two detections overlapping by more than this (IoU, 0 to 1), the
    /// smaller, of two the same size the lower-scored, is dropped (0:
    /// never).
    pub duplicate_iou: f32,
    /// Drop detections that are pieces of a tracked vehicle another
    /// detection boxes better.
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

/// A setting out of its range: the key (as in `[track]`) and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct InvalidParam {
    pub key: &'static str,
    pub message: String,
}

impl DeepSortParams {
    /// Checks every setting's range; the error names the first bad key.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        let bad = |key, message| Err(InvalidParam { key, message });
        let unit = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        let d = self.max_cosine_distance;
        if !(d.is_finite() && (0.0..=2.0).contains(&d)) {
            return bad(
                "max_cosine_distance",
                format!("{d} is not a cosine distance in [0, 2]"),
            );
        }
        for (key, v) in [
            ("max_iou_distance", self.max_iou_distance),
            ("piece_iou", self.piece_iou),
            ("union_iou", self.union_iou),
            ("duplicate_iou", self.duplicate_iou),
        ] {
            if !unit(v) {
                return bad(key, format!("{v} is not in [0, 1]"));
            }
        }
        if self.n_init == 0 {
            return bad("n_init", "must be at least 1".into());
        }
        if self.iou_max_age == 0 || self.iou_max_age > self.max_age {
            return bad(
                "iou_max_age",
                format!(
                    "{} is not in 1..=max_age ({})",
                    self.iou_max_age, self.max_age
                ),
            );
        }
        if self.nn_budget == 0 {
            return bad("nn_budget", "must be at least 1".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_each_range_names_its_key() {
        assert_eq!(DeepSortParams::default().validate(), Ok(()));
        let d = DeepSortParams::default();
        let key = |p: DeepSortParams| p.validate().map_err(|e| e.key);
        assert_eq!(
            key(DeepSortParams {
                max_cosine_distance: f32::NAN,
                ..d
            }),
            Err("max_cosine_distance")
        );
        assert_eq!(
            key(DeepSortParams {
                iou_max_age: 11,
                ..d
            }),
            Err("iou_max_age")
        );
        assert_eq!(
            key(DeepSortParams {
                piece_iou: -0.1,
                ..d
            }),
            Err("piece_iou")
        );
        assert_eq!(key(DeepSortParams { n_init: 0, ..d }), Err("n_init"));
    }
}
