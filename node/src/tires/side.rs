//! Which of a vehicle's tires are on the side facing the camera.
//!
//! A camera on a shoulder sees the outer faces of the vehicle's near-side
//! tires. The far-side tires show, if at all, under the body: their inner
//! faces, whose bottoms are a tire width nearer than the far side's contact
//! points (the outer faces' bottoms, which the tires themselves hide). A
//! far-side tire mapped to the deck is therefore biased, and labelled with
//! the camera's side it would put a tire a track width off its line; the
//! other shoulder's cameras see that side properly. So a node publishes
//! only the near side.
//!
//! On the deck the near side is a line along the vehicle: its lateral
//! distance from the camera is the smallest of the vehicle's tires', and
//! the far side lies a track width (1.2 m or more) beyond it. [`NearSide`]
//! keeps that line per vehicle track across frames, so that a frame where
//! only far-side tires were found does not take them for the near side:
//!
//! - the first frame's nearest tire starts the line;
//! - a nearest tire within [`FAR_SIDE_OFFSET_M`] of the line moves it
//!   (exponential average, weight [`LINE_GAIN`]);
//! - a nearest tire that much nearer than the line moves the line to it
//!   once it has been seen in [`NEARER_FRAMES`] frames in a row (the first
//!   frames held only far-side tires; a single spurious detection on the
//!   road does not move it);
//! - a tire more than [`FAR_SIDE_OFFSET_M`] beyond the line is on the far
//!   side;
//! - when every tire is that far beyond the line in [`FARTHER_FRAMES`]
//!   frames in a row, the line was not this vehicle's near side (another
//!   vehicle's tires in its crop, or a spurious detection, started it) and
//!   moves out to the nearest tire. A vehicle's near-side tires face the
//!   camera and are the ones seen best: they do not stay unseen for that
//!   long while its far side, under the body, is seen. Without this rule a
//!   line started too near (a far-lane truck whose track began while it
//!   passed a near-lane truck) never recovers, and the vehicle loses all
//!   its tires.

/// A tire this far beyond the near line (m, lateral) is on the far side:
/// half the narrowest track width (1.2 m).
pub const FAR_SIDE_OFFSET_M: f64 = 0.6;

/// Weight of a frame's nearest tire in the line's running average.
pub const LINE_GAIN: f64 = 0.2;

/// Frames in a row a nearer line must be seen before it is adopted.
pub const NEARER_FRAMES: u32 = 2;

/// Frames in a row with every tire beyond the line before the line moves
/// out to the nearest of them.
pub const FARTHER_FRAMES: u32 = 5;

/// The near side's line of one vehicle track.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NearSide {
    /// Lateral distance of the near side from the camera (m).
    line: Option<f64>,
    /// Consecutive frames whose nearest tire was well inside the line.
    nearer: u32,
    /// Consecutive frames whose nearest tire was well beyond the line.
    farther: u32,
}

impl NearSide {
    /// The line's lateral distance from the camera (m), once known.
    pub fn line(&self) -> Option<f64> {
        self.line
    }

    /// Takes one frame's tires of the vehicle, each as its lateral distance
    /// from the camera on the deck (`None`: not mapped), and tells which are
    /// on the near side. Unmapped tires count as near: nothing tells
    /// otherwise, and without a deck point the aggregator does not use
    /// them.
    pub fn classify(&mut self, lateral: &[Option<f64>]) -> Vec<bool> {
        let nearest = lateral
            .iter()
            .flatten()
            .copied()
            .filter(|d| d.is_finite())
            .min_by(f64::total_cmp);
        if let Some(m) = nearest {
            match self.line {
                None => self.line = Some(m),
                Some(l) if m < l - FAR_SIDE_OFFSET_M => {
                    self.farther = 0;
                    self.nearer += 1;
                    if self.nearer >= NEARER_FRAMES {
                        self.line = Some(m);
                        self.nearer = 0;
                    }
                }
                Some(l) if m > l + FAR_SIDE_OFFSET_M => {
                    self.nearer = 0;
                    self.farther += 1;
                    if self.farther >= FARTHER_FRAMES {
                        self.line = Some(m);
                        self.farther = 0;
                    }
                }
                Some(l) => {
                    self.nearer = 0;
                    self.farther = 0;
                    self.line = Some(l + LINE_GAIN * (m - l));
                }
            }
        }
        let line = self.line;
        lateral
            .iter()
            .map(|d| match (d, line) {
                (Some(d), Some(l)) => *d <= l + FAR_SIDE_OFFSET_M,
                _ => true,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A truck 2.2 m from the camera's line with a 2.5 m track: near tires
    /// at 2.2 m, far ones (their inner faces) at about 4.4 m.
    const NEAR: f64 = 2.2;
    const FAR: f64 = 4.4;

    #[test]
    fn the_far_side_is_told_from_the_near_side() {
        let mut s = NearSide::default();
        let frame = [
            Some(NEAR),
            Some(FAR),
            Some(NEAR + 0.05),
            None,
            Some(FAR - 0.1),
        ];
        assert_eq!(s.classify(&frame), [true, false, true, true, false]);
        assert_eq!(s.line(), Some(NEAR));
    }

    #[test]
    fn a_frame_of_far_side_tires_alone_stays_far() {
        let mut s = NearSide::default();
        s.classify(&[Some(NEAR), Some(FAR)]);
        assert_eq!(s.classify(&[Some(FAR), Some(FAR + 0.1)]), [false, false]);
        assert_eq!(s.line(), Some(NEAR));
    }

    #[test]
    fn a_track_first_seen_by_its_far_side_finds_the_near_side() {
        let mut s = NearSide::default();
        assert_eq!(s.classify(&[Some(FAR)]), [true]);
        // The near side appears; the first frame keeps the old line...
        assert_eq!(s.classify(&[Some(NEAR), Some(FAR)]), [true, true]);
        // ...the second adopts the new one.
        assert_eq!(s.classify(&[Some(NEAR), Some(FAR)]), [true, false]);
        assert_eq!(s.line(), Some(NEAR));
    }

    #[test]
    fn a_single_spurious_tire_nearer_does_not_move_the_line() {
        let mut s = NearSide::default();
        s.classify(&[Some(NEAR), Some(FAR)]);
        s.classify(&[Some(0.5), Some(NEAR), Some(FAR)]);
        assert_eq!(s.classify(&[Some(NEAR), Some(FAR)]), [true, false]);
        assert_eq!(s.line(), Some(NEAR));
    }

    #[test]
    fn a_line_started_on_another_vehicles_tires_moves_out_to_its_own() {
        let mut s = NearSide::default();
        // The first frame's crop held the near lane's truck's tire, 3.5 m
        // nearer than this truck's near side.
        assert_eq!(s.classify(&[Some(NEAR - 3.5)]), [true]);
        for k in 1..FARTHER_FRAMES {
            assert_eq!(
                s.classify(&[Some(NEAR), Some(FAR)]),
                [false, false],
                "frame {k}"
            );
        }
        assert_eq!(s.classify(&[Some(NEAR), Some(FAR)]), [true, false]);
        assert_eq!(s.line(), Some(NEAR));
        // A few frames of the far side alone do not move it.
        for _ in 1..FARTHER_FRAMES {
            assert_eq!(s.classify(&[Some(FAR)]), [false]);
        }
        assert_eq!(s.classify(&[Some(NEAR), Some(FAR)]), [true, false]);
        assert_eq!(s.line(), Some(NEAR));
    }

    #[test]
    fn the_line_follows_noise_and_a_lane_change() {
        let mut s = NearSide::default();
        let mut d = NEAR;
        for k in 0..60 {
            // The truck drifts 1 cm a frame away from the camera; its near
            // tires are noisy by ±5 cm.
            d += 0.01;
            let noise = if k % 2 == 0 { 0.05 } else { -0.05 };
            let near = s.classify(&[Some(d + noise), Some(d + 2.2 + noise)]);
            assert_eq!(near, [true, false], "frame {k}");
        }
        let l = s.line().unwrap_or(f64::NAN);
        assert!((l - d).abs() < 0.1, "line {l} at {d}");
    }
}
