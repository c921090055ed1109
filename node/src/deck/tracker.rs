//! Drift-free landmark tracking.
//!
//! Every landmark keeps the appearance it had in the first frame (a
//! [`PointTemplate`] at its configured pixel). In each new frame it is
//! tracked from that template — not from the previous frame — so errors do
//! not accumulate over an hour of sway; the previous frame only supplies the
//! starting guess. A track is trusted when
//!
//! - Lucas–Kanade converged inside the image on a textured window,
//! - the windows match (mean absolute difference ≤ `max_error` grey levels:
//!   a truck over the landmark changes it completely),
//! - tracking back from the new position into the first frame returns to
//!   the template's pixel within `max_fb_error` (forward–backward check), and
//! - when a prediction is given (from the other landmarks' homography), the
//!   new position is within `max_prediction_gap` of it.
//!
//! Otherwise the landmark is flagged [`LandmarkState::Occluded`] (in view
//! but not trusted) or [`LandmarkState::OutOfView`], and it is re-acquired
//! from the prediction as soon as the checks pass again.

use deckwatch_proto::Landmark;

use super::lk::{track, LkParams, PointTemplate};
use super::pyramid::Gray;

/// Thresholds of the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerParams {
    pub lk: LkParams,
    /// Forward–backward error bound, pixels.
    pub max_fb_error: f32,
    /// Window mismatch bound, mean absolute grey levels.
    pub max_error: f32,
    /// Distance allowed from the predicted position, pixels.
    pub max_prediction_gap: f32,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            lk: LkParams::default(),
            max_fb_error: 0.25,
            max_error: 14.0,
            max_prediction_gap: 3.0,
        }
    }
}

/// What became of a landmark in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandmarkState {
    /// Tracked and passed every check: used for the homography.
    Tracked,
    /// In view but failed a check (covered, shadowed, smeared).
    Occluded,
    /// Out of the image, or its window is textureless.
    OutOfView,
}

/// One landmark's observation in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub index: usize,
    pub id: String,
    pub world: [f64; 2],
    /// Tracked pixel (distorted, as in the frame), when tracking converged.
    pub pixel: Option<(f32, f32)>,
    pub state: LandmarkState,
    /// Forward–backward error and window mismatch of the track.
    pub fb_error: f32,
    pub error: f32,
}

#[derive(Debug, Clone)]
struct Track {
    id: String,
    world: [f64; 2],
    first: (f32, f32),
    template: PointTemplate,
    last: Option<(f32, f32)>,
    /// Consecutive frames not trusted.
    untrusted_frames: u64,
}

/// Tracks a camera's landmarks frame after frame.
#[derive(Debug, Clone)]
pub struct LandmarkTracker {
    params: TrackerParams,
    tracks: Vec<Track>,
    first_frame: Vec<u8>,
    width: usize,
    height: usize,
}

impl LandmarkTracker {
    /// Takes each landmark's appearance from the first frame at its
    /// configured pixel.
    pub fn new(first: Gray<'_>, landmarks: &[Landmark], params: TrackerParams) -> Self {
        let tracks = landmarks
            .iter()
            .map(|l| {
                let p = (l.pixel[0] as f32, l.pixel[1] as f32);
                Track {
                    id: l.id.clone(),
                    world: [l.world[0], l.world[1]],
                    first: p,
                    template: PointTemplate::new(first, p, &params.lk),
                    last: Some(p),
                    untrusted_frames: 0,
                }
            })
            .collect();
        Self {
            params,
            tracks,
            first_frame: first.data.to_vec(),
            width: first.width,
            height: first.height,
        }
    }

    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// Id of landmark `i`.
    pub fn id(&self, i: usize) -> &str {
        &self.tracks[i].id
    }

    /// World coordinates of landmark `i`.
    pub fn world(&self, i: usize) -> [f64; 2] {
        self.tracks[i].world
    }

    /// Whether landmark `i`'s first-frame window can be tracked at all.
    pub fn usable(&self, i: usize) -> bool {
        self.tracks[i].template.is_usable()
    }

    /// Frames in a row that landmark `i` has not been trusted.
    pub fn untrusted_frames(&self, i: usize) -> u64 {
        self.tracks[i].untrusted_frames
    }

    /// Tracks landmark `i` into `frame` from `guess` (default: where it was
    /// last trusted), checking against `prediction` if given.
    pub fn observe(
        &self,
        i: usize,
        frame: Gray<'_>,
        guess: Option<(f32, f32)>,
        prediction: Option<(f32, f32)>,
    ) -> Observation {
        let t = &self.tracks[i];
        let guess = guess.or(t.last).unwrap_or(t.first);
        let fwd = track(&t.template, frame, Some(guess));
        let mut obs = Observation {
            index: i,
            id: t.id.clone(),
            world: t.world,
            pixel: None,
            state: LandmarkState::OutOfView,
            fb_error: f32::INFINITY,
            error: fwd.error,
        };
        if fwd.status.is_err() {
            return obs;
        }
        obs.pixel = Some(fwd.point);
        obs.state = LandmarkState::Occluded;
        if fwd.error > self.params.max_error {
            return obs;
        }
        if let Some(p) = prediction {
            if ((fwd.point.0 - p.0).powi(2) + (fwd.point.1 - p.1).powi(2)).sqrt()
                > self.params.max_prediction_gap
            {
                return obs;
            }
        }
        // Backward: from the new position into the first frame.
        let Some(first) = Gray::new(self.width, self.height, &self.first_frame) else {
            return obs;
        };
        let back_t = PointTemplate::new(frame, fwd.point, &self.params.lk);
        let back = track(&back_t, first, Some(t.first));
        if back.status.is_err() {
            return obs;
        }
        obs.fb_error =
            ((back.point.0 - t.first.0).powi(2) + (back.point.1 - t.first.1).powi(2)).sqrt();
        if obs.fb_error <= self.params.max_fb_error {
            obs.state = LandmarkState::Tracked;
        }
        obs
    }

    /// Records the outcome of a frame for landmark `i`.
    pub fn commit(&mut self, obs: &Observation) {
        if !self.usable(obs.index) {
            return;
        }
        let t = &mut self.tracks[obs.index];
        if obs.state == LandmarkState::Tracked {
            t.last = obs.pixel;
            t.untrusted_frames = 0;
        } else {
            t.untrusted_frames += 1;
        }
    }
}
