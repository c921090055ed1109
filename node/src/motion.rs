//! Does anything move on the deck? The test that lets a node skip the
//! models on frames of an empty deck.
//!
//! A grid of deck points is fixed on the first mapped frame (every
//! [`GRID_STEP_PX`] pixels of the image that map onto the deck plane). Each
//! frame, every point is projected through *that frame's* mapping — so the
//! camera's sway is compensated: for a rotating camera the homography is
//! exact for everything it sees — and its grey level sampled (bilinear,
//! averaged over four taps ±1 px, which keeps sub-pixel registration error on
//! sharp road markings below the threshold). A point whose level changed by
//! more than `threshold` since the previous frame "moved"; the deck moves
//! when at least `min_changed` of the points did. Without a mapping the
//! answer is "moving" (the safe side).

use deckwatch_proto::message::MappingState;
use serde::{Deserialize, Serialize};

use crate::deck::mapping::DeckMapping;
use crate::deck::pyramid::Source;

/// Spacing of the sampling grid on the first frame, pixels.
pub const GRID_STEP_PX: usize = 8;

/// Settings of the motion test: the `[motion]` section of the node's
/// config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotionParams {
    /// Skip the models on frames where nothing moves on the deck and no
    /// vehicle is tracked (default true); off, they run on every frame.
    pub enabled: bool,
    /// A deck sample "moves" when its grey level changes by more than
    /// this (grey levels, default 24).
    pub threshold: u8,
    /// The deck moves when at least this share of its samples do (default
    /// 0.002).
    pub min_changed: f32,
    /// Run the models at least every this many frames regardless (default
    /// 15).
    pub check_every: u32,
}

impl Default for MotionParams {
    fn default() -> Self {
        Self {
            enabled: true,
            threshold: 24,
            min_changed: 0.002,
            check_every: 15,
        }
    }
}

/// The motion test with its state (the grid and the previous samples).
#[derive(Debug, Clone)]
pub struct MotionGate {
    params: MotionParams,
    grid: Vec<[f64; 2]>,
    /// Previous frame's level per grid point (`None`: outside the image).
    prev: Vec<Option<f32>>,
    cur: Vec<Option<f32>>,
}

/// One frame's verdict.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub moving: bool,
    /// Share of the compared points that changed.
    pub changed: f32,
    pub compared: usize,
}

/// The mean of the bilinear samples at `(u ± 1, v ± 1)`: separable
/// weights over the 4 × 4 pixels around `(u, v)`; `None` unless all are in
/// the image.
fn sample(img: &Source<'_>, u: f64, v: f64) -> Option<f32> {
    if !(u >= 1.0 && v >= 1.0) {
        return None;
    }
    // Truncation is the floor here (both are at least 1).
    let (x0, y0) = (u as usize, v as usize);
    if x0 + 2 >= img.width() || y0 + 2 >= img.height() {
        return None;
    }
    let (fx, fy) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    let wx = [1.0 - fx, fx, 1.0 - fx, fx];
    let wy = [1.0 - fy, fy, 1.0 - fy, fy];
    let block = img.block::<4>(x0 - 1, y0 - 1);
    let mut s = 0.0;
    for (row, wy) in block.iter().zip(wy) {
        let r: f32 = row.iter().zip(wx).map(|(&p, w)| f32::from(p) * w).sum();
        s += r * wy;
    }
    Some(s / 4.0)
}

impl MotionGate {
    pub fn new(params: MotionParams) -> Self {
        Self {
            params,
            grid: Vec::new(),
            prev: Vec::new(),
            cur: Vec::new(),
        }
    }

    /// Forgets the previous frame's samples: the next frame is compared
    /// with none ("moving").
    pub fn forget(&mut self) {
        self.prev.clear();
    }

    /// Compares this frame with the previous one.
    pub fn update(&mut self, img: Source<'_>, mapping: &DeckMapping) -> Motion {
        let moving = Motion {
            moving: true,
            changed: 1.0,
            compared: 0,
        };
        if mapping.quality == MappingState::Lost || mapping.fit.is_none() {
            self.prev.clear();
            return moving;
        }
        if self.grid.is_empty() {
            for v in (GRID_STEP_PX / 2..img.height()).step_by(GRID_STEP_PX) {
                for u in (GRID_STEP_PX / 2..img.width()).step_by(GRID_STEP_PX) {
                    if let Some(p) = mapping.map(u as f64, v as f64, [[0.0; 2]; 2]) {
                        self.grid.push([p.x, p.y]);
                    }
                }
            }
        }
        self.cur.clear();
        for p in &self.grid {
            let s = mapping
                .project(p[0], p[1])
                .and_then(|(u, v)| sample(&img, u, v));
            self.cur.push(s);
        }
        let verdict = if self.prev.len() == self.cur.len() {
            let (mut compared, mut changed) = (0usize, 0usize);
            let t = f32::from(self.params.threshold);
            for (a, b) in self.prev.iter().zip(&self.cur) {
                if let (Some(a), Some(b)) = (a, b) {
                    compared += 1;
                    if (a - b).abs() > t {
                        changed += 1;
                    }
                }
            }
            if compared == 0 {
                moving
            } else {
                let share = changed as f32 / compared as f32;
                Motion {
                    moving: share >= self.params.min_changed,
                    changed: share,
                    compared,
                }
            }
        } else {
            moving
        };
        std::mem::swap(&mut self.prev, &mut self.cur);
        verdict
    }
}
