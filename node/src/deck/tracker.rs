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
//! - tracking back from the new position into the frame the template was
//!   cut from returns to the template's pixel within `max_fb_error` (forward–backward check), and
//! - when a prediction is given (from the other landmarks' homography), the
//!   new position is within `max_prediction_gap` of it.
//!
//! Otherwise the landmark is flagged [`LandmarkState::Occluded`] (in view
//! but not trusted) or [`LandmarkState::OutOfView`], and it is re-acquired
//! from the prediction as soon as the checks pass again.
//!
//! A template can be wrong from the start — a vehicle stood on the landmark
//! in the first frame — or go stale (a new shadow, a repainted marking).
//! Such a landmark never passes the checks again although the deck around
//! it is plainly visible, so it can be *recaptured*: where a good mapping
//! predicts it, a candidate template is cut from the frame and adopted once
//! it has stayed put on the deck for a number of frames (a vehicle or its
//! shadow moves on and resets the candidate). See [`LandmarkTracker::recapture`].

use deckwatch_proto::Landmark;

use super::lk::{track, LkParams, PointTemplate};
use super::pyramid::{FramePyramid, Patch};

/// How far (level pixels, at every level) the backward check may move from
/// the template's pixel and still read the frame it was cut from.
const BACK_MARGIN: i64 = 8;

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
    /// Tracked with the first-frame template although a recaptured one is
    /// in use (the landmark returns to it).
    pub original: bool,
}

/// A landmark's appearance: its template, the pixels around it of the
/// frame it was cut from and where (the backward check tracks into that
/// frame).
#[derive(Debug, Clone)]
struct Appearance {
    template: PointTemplate,
    reference: Patch,
    at: (f32, f32),
}

impl Appearance {
    fn cut(frame: &mut FramePyramid<'_>, at: (f32, f32), params: &LkParams) -> Self {
        Self {
            template: PointTemplate::new(frame, at, params),
            reference: Patch::cut(frame, at, (params.win / 2) as i64 + 2 + BACK_MARGIN),
            at,
        }
    }
}

#[derive(Debug, Clone)]
struct Track {
    id: String,
    world: [f64; 2],
    appearance: Appearance,
    last: Option<(f32, f32)>,
    /// Consecutive frames not trusted.
    untrusted_frames: u64,
    /// A recapture in progress and the frames it has held still.
    candidate: Option<(Appearance, u32)>,
    /// The first-frame appearance, while a recaptured one is in use.
    original: Option<Appearance>,
    recaptures: u32,
}

/// Tracks a camera's landmarks frame after frame.
#[derive(Debug, Clone)]
pub struct LandmarkTracker {
    params: TrackerParams,
    tracks: Vec<Track>,
    /// The backward check's template, cut anew for every track.
    back: PointTemplate,
}

/// How a recapture attempt went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recapture {
    /// The window there cannot be tracked (textureless, at the border).
    Unusable,
    /// A candidate was started, or restarted because it moved.
    Started,
    /// The candidate held still for this many frames.
    Holding(u32),
    /// The candidate is now the landmark's template.
    Adopted,
}

impl LandmarkTracker {
    /// Takes each landmark's appearance from the first frame at its
    /// configured pixel.
    pub fn new(
        first: &mut FramePyramid<'_>,
        landmarks: &[Landmark],
        params: TrackerParams,
    ) -> Self {
        let tracks = landmarks
            .iter()
            .map(|l| {
                let p = (l.pixel[0] as f32, l.pixel[1] as f32);
                Track {
                    id: l.id.clone(),
                    world: [l.world[0], l.world[1]],
                    appearance: Appearance::cut(first, p, &params.lk),
                    last: Some(p),
                    untrusted_frames: 0,
                    candidate: None,
                    original: None,
                    recaptures: 0,
                }
            })
            .collect();
        Self {
            params,
            tracks,
            back: PointTemplate::new(first, (0.0, 0.0), &params.lk),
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

    /// Whether landmark `i`'s template window can be tracked at all.
    pub fn usable(&self, i: usize) -> bool {
        self.tracks[i].appearance.template.is_usable()
    }

    /// How often landmark `i`'s template has been recaptured.
    pub fn recaptures(&self, i: usize) -> u32 {
        self.tracks[i].recaptures
    }

    /// Frames in a row that landmark `i` has not been trusted.
    pub fn untrusted_frames(&self, i: usize) -> u64 {
        self.tracks[i].untrusted_frames
    }

    /// Tracks landmark `i` into `frame` from `guess` (default: where it was
    /// last trusted), checking against `prediction` if given. A recaptured
    /// landmark whose current template fails is tried with its first-frame
    /// template too (a recapture made under a passing shadow goes stale
    /// when the shadow does).
    pub fn observe(
        &mut self,
        i: usize,
        frame: &mut FramePyramid<'_>,
        guess: Option<(f32, f32)>,
        prediction: Option<(f32, f32)>,
    ) -> Observation {
        let Self {
            params,
            tracks,
            back,
        } = self;
        let t = &mut tracks[i];
        let mut obs = Observation {
            index: i,
            id: t.id.clone(),
            world: t.world,
            pixel: None,
            state: LandmarkState::OutOfView,
            fb_error: f32::INFINITY,
            error: f32::INFINITY,
            original: false,
        };
        let guess = guess.or(t.last);
        check(
            params,
            back,
            &mut t.appearance,
            frame,
            guess,
            prediction,
            &mut obs,
        );
        if let Some(original) = &mut t.original {
            if obs.state != LandmarkState::Tracked {
                let mut o = obs.clone();
                check(params, back, original, frame, guess, prediction, &mut o);
                if o.state == LandmarkState::Tracked {
                    o.original = true;
                    obs = o;
                }
            }
        }
        obs
    }

    /// Records the outcome of a frame for landmark `i`.
    pub fn commit(&mut self, obs: &Observation) {
        let t = &mut self.tracks[obs.index];
        if obs.state == LandmarkState::Tracked {
            t.last = obs.pixel;
            t.untrusted_frames = 0;
            t.candidate = None;
            if obs.original {
                if let Some(original) = t.original.take() {
                    t.appearance = original;
                }
            }
        } else {
            t.untrusted_frames += 1;
        }
    }

    /// One step of recapturing landmark `i` at `at`, where a good mapping
    /// puts it in `frame`. A candidate template is cut there; in each later
    /// frame it must track to within `max_gap` pixels of the prediction
    /// with a window mismatch within `max_error` (static on the deck);
    /// after `confirm` such frames it replaces the landmark's template.
    pub fn recapture(
        &mut self,
        i: usize,
        frame: &mut FramePyramid<'_>,
        at: (f32, f32),
        max_gap: f32,
        confirm: u32,
    ) -> Recapture {
        let params = self.params;
        let t = &mut self.tracks[i];
        if let Some((cand, held)) = &mut t.candidate {
            let r = track(&cand.template, frame, Some(at));
            let gap = ((r.point.0 - at.0).powi(2) + (r.point.1 - at.1).powi(2)).sqrt();
            if r.status.is_ok() && r.error <= params.max_error && gap <= max_gap {
                *held += 1;
                if *held < confirm {
                    return Recapture::Holding(*held);
                }
                if let Some((cand, _)) = t.candidate.take() {
                    let previous = std::mem::replace(&mut t.appearance, cand);
                    t.original.get_or_insert(previous);
                    t.last = Some(r.point);
                    t.recaptures += 1;
                }
                return Recapture::Adopted;
            }
        }
        let cand = Appearance::cut(frame, at, &params.lk);
        if !cand.template.is_usable() {
            t.candidate = None;
            return Recapture::Unusable;
        }
        t.candidate = Some((cand, 0));
        Recapture::Started
    }
}

/// Tracks appearance `a` into `frame` from `guess` (default: its own
/// pixel) and runs the checks, filling in `obs`.
fn check(
    params: &TrackerParams,
    back: &mut PointTemplate,
    a: &mut Appearance,
    frame: &mut FramePyramid<'_>,
    guess: Option<(f32, f32)>,
    prediction: Option<(f32, f32)>,
    obs: &mut Observation,
) {
    let fwd = track(&a.template, frame, Some(guess.unwrap_or(a.at)));
    obs.pixel = None;
    obs.state = LandmarkState::OutOfView;
    obs.fb_error = f32::INFINITY;
    obs.error = fwd.error;
    if fwd.status.is_err() {
        return;
    }
    obs.pixel = Some(fwd.point);
    obs.state = LandmarkState::Occluded;
    if fwd.error > params.max_error {
        return;
    }
    if let Some(p) = prediction {
        if ((fwd.point.0 - p.0).powi(2) + (fwd.point.1 - p.1).powi(2)).sqrt()
            > params.max_prediction_gap
        {
            return;
        }
    }
    // Backward: from the new position into the template's frame.
    back.recut(frame, fwd.point);
    let r = track(back, &mut a.reference, Some(a.at));
    if r.status.is_err() {
        return;
    }
    obs.fb_error = ((r.point.0 - a.at.0).powi(2) + (r.point.1 - a.at.1).powi(2)).sqrt();
    if obs.fb_error <= params.max_fb_error {
        obs.state = LandmarkState::Tracked;
    }
}
