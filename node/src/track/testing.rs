//! Test helpers shared by the tracker's modules.

use super::deepsort::{DeepSort, TrackInput, TrackState};
use crate::image::BoxXyxy;

/// A 120 × 60 box at `(x, y)` of colour `colour` (one of 4, one-hot
/// feature), class `colour % 3`, score 0.9.
pub(super) fn det(x: f32, y: f32, colour: usize) -> TrackInput {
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
pub(super) fn scored(x1: f32, y1: f32, x2: f32, y2: f32, score: f32) -> TrackInput {
    TrackInput {
        bbox: BoxXyxy { x1, y1, x2, y2 },
        score,
        ..det(0.0, 0.0, 0)
    }
}

/// (id, detection) of the confirmed tracks matched this frame.
pub(super) fn confirmed(ds: &DeepSort) -> Vec<(u64, usize)> {
    ds.tracks()
        .iter()
        .filter(|t| t.state == TrackState::Confirmed && t.time_since_update == 0)
        .map(|t| (t.id, t.detection.unwrap_or(usize::MAX)))
        .collect()
}
