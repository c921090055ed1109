//! The per-frame pixel→deck mapping and the stage that produces it.
//!
//! [`DeckMapper::process`] runs, for each frame:
//!
//! 1. every landmark trusted in the previous frame is tracked (see
//!    [`super::tracker`]) and its pixel undistorted;
//! 2. a homography deck→pixel is fitted to them with outlier rejection
//!    (errors live in pixels, so that is where the fit minimises them);
//! 3. every other landmark is looked for where that homography predicts
//!    it, and re-admitted if it passes the checks; the fit is redone;
//! 4. landmarks untrusted for `recapture_after` frames although a good
//!    mapping sees them get a new template (see [`super::tracker`]);
//! 5. the quality is judged: [`MappingState::Good`] with at least
//!    `min_landmarks_good` landmarks and an RMS residual within
//!    `max_rms_good_px`; [`MappingState::Degraded`] with fewer (≥ 4) or a higher
//!    residual, or when the last good mapping is held because fewer than 4
//!    landmarks are left (for at most `max_hold_frames`); [`MappingState::Lost`]
//!    after that.
//!
//! [`DeckMapping::map`] undistorts a pixel and maps it to deck X/Y with a
//! 2×2 covariance from the pixel's own uncertainty and the fit's.

use deckwatch_proto::message::MappingState;
use deckwatch_proto::{CameraConfig, Distortion, Intrinsics};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::homography::{fit, FitOptions};
use super::pose::{PoseFit, PoseMotion, PosePrior};
use super::pyramid::{FramePyramid, Pyramid, Source};
use super::readout::Readout;
use super::tracker::{LandmarkState, LandmarkTracker, Observation, Recapture, TrackerParams};
use super::undistort::{undistort_jacobian, undistort_pixel, DEFAULT_ITERATIONS};
use super::DeckError;

/// Thresholds of the mapping stage. The `[mapping]` section of the node's
/// config sets `max_landmarks`; the rest keep their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapperParams {
    #[serde(skip)]
    pub tracker: TrackerParams,
    #[serde(skip)]
    pub fit: FitOptions,
    #[serde(skip)]
    pub min_landmarks_good: usize,
    #[serde(skip)]
    pub max_rms_good_px: f64,
    #[serde(skip)]
    pub max_hold_frames: u64,
    /// The pose covariance uses the residual scatter times this. Tracking
    /// errors of points on one landmark are correlated (the four corners of
    /// a bar share its appearance and sub-pixel phase), so the scatter about
    /// the fit understates the error of the fit by up to √(points per
    /// landmark), 2 for four-corner landmarks; the default 2.5 holds the
    /// 90 % ellipse on the test bridge.
    #[serde(skip)]
    pub sigma_scale: f64,
    /// How fast the camera may turn (1σ, degrees per second) and its centre
    /// move (1σ, m/s): the spread of the prior each frame's pose fit starts
    /// from (the previous frame's pose). Generous for a pole in gusts.
    #[serde(skip)]
    pub sway_rate_deg_s: f64,
    #[serde(skip)]
    pub mount_speed_m_s: f64,
    /// Registration noise common to all landmarks of a frame (1σ, pixels),
    /// added to every mapped pixel's covariance. Lucas–Kanade's sub-pixel
    /// bias depends on the fractional part of the displacement, which sway
    /// gives every landmark alike: the fit absorbs it (the residuals do not
    /// show it) and it moves every mapped point as a pixel error would,
    /// which matters at range, where a pixel spans decimetres.
    #[serde(skip)]
    pub common_mode_px: f64,
    /// Recapture a landmark's template after this many frames untrusted…
    #[serde(skip)]
    pub recapture_after: u64,
    /// …where the mapping predicts it to within this (1σ, pixels)…
    #[serde(skip)]
    pub recapture_max_sigma_px: f64,
    /// …once a candidate has stayed within `recapture_max_gap_px` of the
    /// prediction for this many frames.
    #[serde(skip)]
    pub recapture_confirm: u32,
    #[serde(skip)]
    pub recapture_max_gap_px: f32,
    /// Track at most this many landmarks (0: all, the default), chosen
    /// well spread over the first frame by [`spread_subset`]. Fewer cost
    /// less per frame; the mapping's covariance reflects what is left.
    pub max_landmarks: usize,
}

/// Indices (ascending) of `n` landmarks spread over the image: farthest
/// point sampling on the first-frame pixels, from the first landmark;
/// all of them when `n` is 0 or at least their number.
pub fn spread_subset(landmarks: &[deckwatch_proto::Landmark], n: usize) -> Vec<usize> {
    if n == 0 || n >= landmarks.len() {
        return (0..landmarks.len()).collect();
    }
    let d2 = |a: &[f64; 2], b: &[f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let mut chosen = vec![0usize];
    let mut nearest: Vec<f64> = landmarks
        .iter()
        .map(|l| d2(&l.pixel, &landmarks[0].pixel))
        .collect();
    while chosen.len() < n {
        let (next, _) =
            nearest.iter().enumerate().fold(
                (0, -1.0),
                |best, (i, &d)| if d > best.1 { (i, d) } else { best },
            );
        chosen.push(next);
        for (i, l) in landmarks.iter().enumerate() {
            nearest[i] = nearest[i].min(d2(&l.pixel, &landmarks[next].pixel));
        }
    }
    chosen.sort_unstable();
    chosen
}

impl Default for MapperParams {
    fn default() -> Self {
        Self {
            tracker: TrackerParams::default(),
            fit: FitOptions::default(),
            min_landmarks_good: 6,
            max_rms_good_px: 0.5,
            max_hold_frames: 30,
            sigma_scale: 2.5,
            sway_rate_deg_s: 3.0,
            mount_speed_m_s: 0.15,
            common_mode_px: 0.06,
            recapture_after: 15,
            recapture_max_sigma_px: 0.3,
            recapture_confirm: 5,
            recapture_max_gap_px: 0.3,
            max_landmarks: 0,
        }
    }
}

/// A deck point with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckPoint {
    pub x: f64,
    pub y: f64,
    /// Covariance of (x, y), m².
    pub cov: [[f64; 2]; 2],
}

/// The mapping of one frame.
#[derive(Debug, Clone)]
pub struct DeckMapping {
    pub frame: u64,
    pub quality: MappingState,
    /// The camera's pose on the deck (deck → undistorted pixel), when there
    /// is one (fresh or held).
    pub fit: Option<PoseFit>,
    /// Frames since the fit was made (0 = this frame).
    pub held_frames: u64,
    /// Every landmark's observation in this frame.
    pub landmarks: Vec<Observation>,
    /// Indices of the landmarks the fit used.
    pub trusted: Vec<usize>,
    intrinsics: Intrinsics,
    distortion: Distortion,
    common_mode_px: f64,
    /// The row timing and the camera's turn during this frame's readout:
    /// the fit is the pose at the frame's time.
    readout: Readout,
}

impl DeckMapping {
    /// RMS reprojection residual of the fit, pixels.
    pub fn rms_px(&self) -> Option<f64> {
        self.fit.as_ref().map(|f| f.rms)
    }

    /// The (distorted) pixel of deck point `(x, y)`, when there is a pose
    /// and the point is in front of the camera.
    pub fn project(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let f = self.fit.as_ref()?;
        if !f.in_front([x, y]) {
            return None;
        }
        let p = f.h.map([x, y])?;
        let row = distorted(&self.intrinsics, &self.distortion, p).1;
        let p = self.readout.to_row_time(p, row);
        Some(distorted(&self.intrinsics, &self.distortion, p))
    }

    /// The camera's centre in deck coordinates (m), from the pose.
    pub fn camera_centre(&self) -> Option<[f64; 3]> {
        let f = self.fit.as_ref()?;
        let c = -(f.rotation.transpose() * f.translation);
        Some([c.x, c.y, c.z])
    }

    /// Maps a (distorted) pixel to the deck; `pixel_cov` is the pixel's own
    /// covariance (px²). `None` when lost or the pixel is above the horizon.
    pub fn map(&self, u: f64, v: f64, pixel_cov: [[f64; 2]; 2]) -> Option<DeckPoint> {
        if self.quality == MappingState::Lost {
            return None;
        }
        let f = self.fit.as_ref()?;
        let (ux, uy) =
            undistort_pixel(&self.intrinsics, &self.distortion, u, v, DEFAULT_ITERATIONS);
        let at_frame_time = self.readout.to_frame_time([ux, uy], v);
        let to_deck = f.h.inverse()?;
        let w = to_deck.map(at_frame_time)?;
        // The point must be in front of the camera: the deck→pixel map's
        // homogeneous scale has the sign it has at the landmarks there.
        if !f.in_front(w) {
            return None;
        }
        let ju = undistort_jacobian(&self.intrinsics, &self.distortion, u, v);
        let mut sp = mat_mul(&mat_mul(&ju, &pixel_cov), &transpose(&ju));
        let turn = self.readout.turn_sigma_px(v);
        let c2 = self.common_mode_px * self.common_mode_px + turn * turn;
        sp[0][0] += c2;
        sp[1][1] += c2;
        let (sg, jg) = f.propagate(w);
        // w solves G(w) = p: dw = (∂G/∂w)⁻¹ (dp − dG).
        let a = inverse2(&jg)?;
        let s = [
            [sp[0][0] + sg[0][0], sp[0][1] + sg[0][1]],
            [sp[1][0] + sg[1][0], sp[1][1] + sg[1][1]],
        ];
        let cov = mat_mul(&mat_mul(&a, &s), &transpose(&a));
        Some(DeckPoint {
            x: w[0],
            y: w[1],
            cov,
        })
    }
}

/// An undistorted pixel back in the (distorted) image.
fn distorted(k: &Intrinsics, d: &Distortion, p: [f64; 2]) -> (f64, f64) {
    let (xd, yd) = d.distort((p[0] - k.cx) / k.fx, (p[1] - k.cy) / k.fy);
    (xd * k.fx + k.cx, yd * k.fy + k.cy)
}

fn mat_mul(a: &[[f64; 2]; 2], b: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    std::array::from_fn(|i| std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j]))
}

fn transpose(a: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

fn inverse2(a: &[[f64; 2]; 2]) -> Option<[[f64; 2]; 2]> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    (det.abs() > 1e-300).then(|| {
        [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ]
    })
}

/// Phase 1 for one camera: landmark tracking and the per-frame mapping.
#[derive(Debug, Clone)]
pub struct DeckMapper {
    params: MapperParams,
    tracker: LandmarkTracker,
    intrinsics: Intrinsics,
    distortion: Distortion,
    /// Allowed motion per frame.
    motion: PoseMotion,
    frame: u64,
    last_fit: Option<(PoseFit, u64)>,
    /// Landmarks trusted in the previous frame.
    trusted: Vec<bool>,
    /// Row timing, and the turn rate for the next frame's readout.
    readout: Readout,
    fps: f64,
    /// The turn rate between the last two fits.
    last_rate: Option<Vector3<f64>>,
    /// The frame's pyramid buffers, reused.
    pyramid: Pyramid,
}

/// The turn rate is taken from two fits at most this many frames apart.
const MAX_RATE_FRAMES: u64 = 3;

/// The rate between two fits is that of the middle of their interval,
/// about this many of its changes from one frame to the next behind the
/// middle of the next frame's readout (1.5 frames, and half of a 20 ms
/// readout at 30 fps): its 1σ error.
const RATE_LAG_FACTOR: f64 = 2.0;

impl DeckMapper {
    /// Starts from the first frame of the stream the camera config's
    /// landmark pixels refer to.
    pub fn new<'a>(
        camera: &CameraConfig,
        first: impl Into<Source<'a>>,
        params: MapperParams,
    ) -> Result<Self, DeckError> {
        let first = first.into();
        let size = (first.width(), first.height());
        if size != (camera.width as usize, camera.height as usize) {
            return Err(DeckError::Image(format!(
                "frame is {}x{} but camera {} is configured for {}x{}",
                size.0, size.1, camera.camera, camera.width, camera.height
            )));
        }
        // Observation indices refer to this subset (in config order).
        let landmarks: Vec<_> = spread_subset(&camera.landmarks, params.max_landmarks)
            .into_iter()
            .map(|i| camera.landmarks[i].clone())
            .collect();
        let lk = params.tracker.lk;
        let mut pyramid = Pyramid::new(lk.max_level, lk.pad());
        let tracker = LandmarkTracker::new(&mut pyramid.frame(first), &landmarks, params.tracker);
        // The camera config's validation guarantees a positive frame rate.
        let motion = PoseMotion {
            rotation: params.sway_rate_deg_s.to_radians() / camera.fps,
            position: params.mount_speed_m_s / camera.fps,
        };
        Ok(Self {
            motion,
            trusted: vec![true; tracker.len()],
            tracker,
            params,
            intrinsics: camera.intrinsics,
            distortion: camera.distortion,
            frame: 0,
            last_fit: None,
            readout: Readout::new(camera),
            fps: camera.fps,
            last_rate: None,
            pyramid,
        })
    }

    /// Frames in a row that landmark `i` has not been trusted.
    pub fn untrusted_frames(&self, i: usize) -> u64 {
        self.tracker.untrusted_frames(i)
    }

    /// Landmarks whose template window cannot be tracked at all (outside
    /// the image, or textureless: too small or too faint at this range, or
    /// covered by something plain), by index: a node reports them at
    /// start-up. They are used once a recapture finds them trackable.
    pub fn unusable_landmarks(&self) -> Vec<usize> {
        (0..self.tracker.len())
            .filter(|&i| !self.tracker.usable(i))
            .collect()
    }

    /// A tracked pixel undistorted and carried to the frame's time.
    fn undistorted(&self, p: (f32, f32)) -> [f64; 2] {
        let (u, v) = undistort_pixel(
            &self.intrinsics,
            &self.distortion,
            f64::from(p.0),
            f64::from(p.1),
            DEFAULT_ITERATIONS,
        );
        self.readout.to_frame_time([u, v], f64::from(p.1))
    }

    /// Predicted distorted pixel of landmark `i` under a deck→pixel fit
    /// (at the frame's time), in the row that sees it.
    fn predict(&self, f: &PoseFit, i: usize) -> Option<(f32, f32)> {
        let p = f.h.map(self.tracker.world(i))?;
        let row = distorted(&self.intrinsics, &self.distortion, p).1;
        let p = self.readout.to_row_time(p, row);
        let (u, v) = distorted(&self.intrinsics, &self.distortion, p);
        Some((u as f32, v as f32))
    }

    /// The prior for this frame's pose: the last fit, widened by the motion
    /// allowed since.
    fn prior(&self) -> Option<PosePrior> {
        let (f, at) = self.last_fit.as_ref()?;
        f.predict(&self.motion, self.frame - at)
    }

    /// A robust homography picks the inliers among the tracked landmarks;
    /// the calibrated pose is then fitted to those (with the previous
    /// frame's pose as prior), and landmarks the pose does not explain are
    /// rejected in turn until the set is stable.
    fn fit_trusted(&self, obs: &mut [Observation]) -> Option<(PoseFit, Vec<usize>)> {
        let idx: Vec<usize> = obs
            .iter()
            .filter(|o| o.state == LandmarkState::Tracked && o.pixel.is_some())
            .map(|o| o.index)
            .collect();
        if idx.len() < 4 {
            return None;
        }
        let src: Vec<[f64; 2]> = idx.iter().map(|&i| obs[i].world).collect();
        let dst: Vec<[f64; 2]> = idx
            .iter()
            .filter_map(|&i| obs[i].pixel)
            .map(|p| self.undistorted(p))
            .collect();
        let f = fit(&src, &dst, &self.params.fit).ok()?;
        let mut inliers = f.inliers.clone();
        let prior = self.prior();
        let opts = &self.params.fit;
        let mut pose = None;
        for _round in 0..4 {
            let used: Vec<usize> = (0..idx.len()).filter(|&k| inliers[k]).collect();
            if used.len() < 4 {
                break;
            }
            let ws: Vec<[f64; 2]> = used.iter().map(|&k| src[k]).collect();
            let ps: Vec<[f64; 2]> = used.iter().map(|&k| dst[k]).collect();
            let p = PoseFit::refine(
                &self.intrinsics,
                &ws,
                &ps,
                &f.h,
                opts.sigma_floor,
                self.params.sigma_scale,
                prior.as_ref(),
            )
            .ok()?;
            // Residuals of every tracked landmark under this pose.
            let res: Vec<f64> = (0..idx.len())
                .map(|k| {
                    p.h.map(src[k]).map_or(f64::INFINITY, |m| {
                        ((m[0] - dst[k][0]).powi(2) + (m[1] - dst[k][1]).powi(2)).sqrt()
                    })
                })
                .collect();
            let mut r: Vec<f64> = used.iter().map(|&k| res[k]).collect();
            r.sort_by(f64::total_cmp);
            let thr = if opts.reject_sigmas > 0.0 {
                (opts.reject_sigmas * 1.4826 * r[r.len() / 2]).max(opts.reject_floor)
            } else {
                f64::INFINITY
            };
            let next: Vec<bool> = res.iter().map(|&e| e <= thr).collect();
            let stable = next == inliers;
            pose = Some((p, inliers.clone()));
            if stable {
                break;
            }
            inliers = next;
        }
        let (pose, inliers) = pose?;
        let mut used = Vec::new();
        for (k, &i) in idx.iter().enumerate() {
            if inliers[k] {
                used.push(i);
            } else {
                obs[i].state = LandmarkState::Occluded;
            }
        }
        Some((pose, used))
    }

    /// Recapture steps for the landmarks untrusted for long, in view of a
    /// good fit.
    fn recapture(&mut self, frame: &mut FramePyramid<'_>, f: &PoseFit, obs: &[Observation]) {
        let margin = 16.0;
        let (w, h) = (
            frame.source().width() as f32,
            frame.source().height() as f32,
        );
        for o in obs {
            let i = o.index;
            if o.state == LandmarkState::Tracked
                || self.tracker.untrusted_frames(i) < self.params.recapture_after
            {
                continue;
            }
            let world = self.tracker.world(i);
            if !f.in_front(world) {
                continue;
            }
            let Some(at) = self.predict(f, i) else {
                continue;
            };
            if at.0 < margin || at.1 < margin || at.0 > w - 1.0 - margin || at.1 > h - 1.0 - margin
            {
                continue;
            }
            let (c, _) = f.propagate(world);
            if (c[0][0] + c[1][1]).sqrt() > self.params.recapture_max_sigma_px {
                continue;
            }
            let r = self.tracker.recapture(
                i,
                frame,
                at,
                self.params.recapture_max_gap_px,
                self.params.recapture_confirm,
            );
            if r == Recapture::Adopted {
                self.trusted[i] = true;
            }
        }
    }

    /// How often landmark `i`'s template has been recaptured.
    pub fn recaptures(&self, i: usize) -> u32 {
        self.tracker.recaptures(i)
    }

    /// The turn rate for the next frame's readout once frame `frame_no` is
    /// fitted as `f` (the rate between the last fit and this one, zero
    /// without a fit within [`MAX_RATE_FRAMES`]), and how far it may be off
    /// (rad/s, 1σ): [`RATE_LAG_FACTOR`] times its change since the rate
    /// before, which it has to catch up with.
    fn next_rate(&mut self, f: &PoseFit, frame_no: u64) -> (Vector3<f64>, f64) {
        let rate = match &self.last_fit {
            Some((last, at)) if frame_no > *at && frame_no - at <= MAX_RATE_FRAMES => {
                let dt = (frame_no - at) as f64 / self.fps;
                Some(Readout::rate_between(&last.rotation, &f.rotation, dt))
            }
            _ => None,
        };
        let sigma = match (rate, self.last_rate) {
            (Some(r), Some(before)) => RATE_LAG_FACTOR * (r - before).norm(),
            _ => 0.0,
        };
        self.last_rate = rate;
        (rate.unwrap_or_else(Vector3::zeros), sigma)
    }

    /// Maps one frame (the same size as the first).
    pub fn process<'a>(&mut self, frame: impl Into<Source<'a>>) -> DeckMapping {
        let mut pyramid = std::mem::replace(&mut self.pyramid, Pyramid::new(0, 0));
        let mapping = self.process_in(&mut pyramid.frame(frame.into()));
        self.pyramid = pyramid;
        mapping
    }

    fn process_in(&mut self, frame: &mut FramePyramid<'_>) -> DeckMapping {
        let n = self.tracker.len();
        let previous = self.last_fit.as_ref().map(|(f, _)| f.clone());
        let mut obs = Vec::with_capacity(n);
        for i in 0..n {
            obs.push(if self.trusted[i] {
                let pred = previous.as_ref().and_then(|f| self.predict(f, i));
                self.tracker
                    .observe(i, frame, None, pred.filter(|_| self.frame > 0))
            } else {
                Observation {
                    index: i,
                    id: self.tracker.id(i).to_string(),
                    world: self.tracker.world(i),
                    pixel: None,
                    state: LandmarkState::OutOfView,
                    fb_error: f32::INFINITY,
                    error: f32::INFINITY,
                    original: false,
                }
            });
        }
        let mut fitted = self.fit_trusted(&mut obs);
        // Re-acquire the others where this frame's fit (or the last) predicts them.
        let reference = fitted.as_ref().map(|(f, _)| f.clone()).or(previous);
        if let Some(f) = &reference {
            let mut added = false;
            for (i, slot) in obs.iter_mut().enumerate() {
                if slot.state == LandmarkState::Tracked {
                    continue;
                }
                let Some(pred) = self.predict(f, i) else {
                    continue;
                };
                let o = self.tracker.observe(i, frame, Some(pred), Some(pred));
                added |= o.state == LandmarkState::Tracked;
                *slot = o;
            }
            if added {
                fitted = self.fit_trusted(&mut obs);
            }
        }
        for o in &obs {
            self.tracker.commit(o);
        }
        self.trusted = obs
            .iter()
            .map(|o| o.state == LandmarkState::Tracked)
            .collect();
        if let Some((f, used)) = &fitted {
            if used.len() >= self.params.min_landmarks_good && f.rms <= self.params.max_rms_good_px
            {
                self.recapture(frame, f, &obs);
            }
        }
        let frame_no = self.frame;
        self.frame += 1;
        // This frame's pixels were carried at the rate known before it; the
        // next frame's are carried at the rate this fit gives.
        let readout = self.readout;
        let (fit, held, trusted, quality) = match fitted {
            Some((f, used)) => {
                let good = used.len() >= self.params.min_landmarks_good
                    && f.rms <= self.params.max_rms_good_px;
                let (rate, sigma) = self.next_rate(&f, frame_no);
                self.last_fit = Some((f.clone(), frame_no));
                self.readout = self.readout.with_rate(rate, sigma);
                (
                    Some(f),
                    0,
                    used,
                    if good {
                        MappingState::Good
                    } else {
                        MappingState::Degraded
                    },
                )
            }
            None => match &self.last_fit {
                Some((f, at)) if frame_no - at <= self.params.max_hold_frames => (
                    Some(f.clone()),
                    frame_no - at,
                    Vec::new(),
                    MappingState::Degraded,
                ),
                _ => (None, 0, Vec::new(), MappingState::Lost),
            },
        };
        DeckMapping {
            frame: frame_no,
            quality,
            fit,
            held_frames: held,
            landmarks: obs,
            trusted,
            intrinsics: self.intrinsics,
            distortion: self.distortion,
            common_mode_px: self.params.common_mode_px,
            readout,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lm(u: f64, v: f64) -> deckwatch_proto::Landmark {
        deckwatch_proto::Landmark {
            id: format!("{u}-{v}"),
            world: [0.0; 3],
            pixel: [u, v],
        }
    }

    #[test]
    fn a_spread_subset_takes_the_far_corners_first() {
        // A 5×5 grid: 4 points are its corners and the centre is next.
        let grid: Vec<_> = (0..25)
            .map(|i| lm(f64::from(i % 5) * 100.0, f64::from(i / 5) * 100.0))
            .collect();
        assert_eq!(spread_subset(&grid, 4), vec![0, 4, 20, 24]);
        assert_eq!(spread_subset(&grid, 5), vec![0, 4, 12, 20, 24]);
        assert_eq!(spread_subset(&grid, 0).len(), 25);
        assert_eq!(spread_subset(&grid, 30).len(), 25);
    }
}
