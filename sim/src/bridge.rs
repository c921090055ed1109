//! The test bridge of thesis §4.2: deck, markings, curbs, landmarks and the
//! 16 cameras.
//!
//! | element | geometry (FE metres) | colour |
//! |---|---|---|
//! | deck | X ∈ [0, 122], \|Y\| ≤ 4.9, Z = 0; the road continues as approach slabs to X ∈ [−60, 182] | (56,56,56) |
//! | divider | two 25 cm lines, 30 cm apart: \|Y\| ∈ [0.15, 0.40], along the whole road | (211,156,69) |
//! | curbs | 0.7 × 0.7 m: \|Y\| ∈ [4.9, 5.6], Z ∈ [0, 0.7], along the whole road | (51,51,51) |
//! | landmarks | 75 cm (along X) × 7.5 cm white bars centred at X = −2.5 + 5k (k = 0…30), Y = ±4.2 | (255,255,255) |
//! | terrain | Z = −6 beyond the curbs and the approaches | grass |
//!
//! Landmarks are symmetric pairs about the X axis, 0.7 m inside the curbs
//! (clear of the N curb's shadow and of lane traffic), every 5 m so that every
//! camera sees at least 6 of them; the first pair (X = −2.5 m) and the last
//! six (X > 122 m) stand on the approach slabs, in the deck's plane, so that
//! the cameras at either end have landmarks near them too. Each landmark contributes its four corners
//! as point landmarks (ids `L07N.0` … `L07N.3`: corner 0 at (−X, −Y) of the
//! bar, then counter-clockwise seen from above), since corners, unlike the
//! middle of a bar, pin down motion in both image directions.
//!
//! ## Cameras
//!
//! Eight pairs, each pair at one X on the N (Y = +6.0) and S (Y = −6.0)
//! shoulders, 5 m above the deck, yawed ∓30° from +X towards the road (N
//! cameras look east-south-east, S cameras east-north-east), pitched 30° down,
//! 50° vertical field of view, 30 fps. The thesis's figures number the cameras
//! from 0 and show 4 and 6 at the same X on opposite shoulders; the simplest
//! numbering that agrees puts consecutive pairs in groups of two:
//!
//! | pair X (m) | −6 | 10 | 26 | 42 | 58 | 74 | 90 | 106 |
//! |---|---|---|---|---|---|---|---|---|
//! | N shoulder | 0 | 1 | 4 | 5 | 8 | 9 | 12 | 13 |
//! | S shoulder | 2 | 3 | 6 | 7 | 10 | 11 | 14 | 15 |
//!
//! The first pair stands on the west approach so that the entrance is seen;
//! every point of both lanes is seen by at least two cameras (tested).

use crate::math::{v3, Vec3};

pub const BRIDGE_ID: &str = "ey-sim";
pub const DECK_LENGTH: f64 = 122.0;
pub const DECK_HALF_WIDTH: f64 = 4.9;
pub const ROAD_X_MIN: f64 = -60.0;
pub const ROAD_X_MAX: f64 = 182.0;
pub const DIVIDER_INNER: f64 = 0.15;
pub const DIVIDER_OUTER: f64 = 0.40;
pub const CURB_WIDTH: f64 = 0.7;
pub const CURB_HEIGHT: f64 = 0.7;
pub const TERRAIN_Z: f64 = -6.0;

pub const LANDMARK_LENGTH: f64 = 0.75;
pub const LANDMARK_WIDTH: f64 = 0.075;
pub const LANDMARK_Y: f64 = 4.2;
pub const LANDMARK_X0: f64 = -2.5;
pub const LANDMARK_SPACING: f64 = 5.0;
pub const LANDMARK_COUNT_PER_ROW: usize = 31;

/// Lane centre lines (Y): north lane, south lane.
pub const LANE_N_Y: f64 = 2.45;
pub const LANE_S_Y: f64 = -2.45;

pub const CAMERA_COUNT: usize = 16;
pub const CAMERA_HEIGHT: f64 = 5.0;
pub const CAMERA_SHOULDER_Y: f64 = 6.0;
pub const CAMERA_YAW_DEG: f64 = 30.0;
pub const CAMERA_PITCH_DEG: f64 = 30.0;
pub const CAMERA_VFOV_DEG: f64 = 50.0;
pub const CAMERA_FPS: f64 = 30.0;
pub const PAIR_X: [f64; 8] = [-6.0, 10.0, 26.0, 42.0, 58.0, 74.0, 90.0, 106.0];

/// Colours of thesis §4.2 (sRGB 0–255).
pub const ROAD_RGB: [f32; 3] = [56.0, 56.0, 56.0];
pub const DIVIDER_RGB: [f32; 3] = [211.0, 156.0, 69.0];
pub const CURB_RGB: [f32; 3] = [51.0, 51.0, 51.0];
pub const LANDMARK_RGB: [f32; 3] = [255.0, 255.0, 255.0];
pub const TERRAIN_RGB: [f32; 3] = [78.0, 92.0, 58.0];

/// Shoulder of a camera or side of a tire.
pub use deckwatch_proto::Side;

/// One white landmark bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkBar {
    /// Index along X (0 = westmost).
    pub k: usize,
    pub side: Side,
    pub centre: Vec3,
}

impl LandmarkBar {
    pub fn name(&self) -> String {
        format!("L{:02}{}", self.k, self.side)
    }

    /// The four corners, counter-clockwise from above, starting at (−X, −Y).
    pub fn corners(&self) -> [Vec3; 4] {
        let (hx, hy) = (LANDMARK_LENGTH / 2.0, LANDMARK_WIDTH / 2.0);
        let c = self.centre;
        [
            v3(c.x - hx, c.y - hy, 0.0),
            v3(c.x + hx, c.y - hy, 0.0),
            v3(c.x + hx, c.y + hy, 0.0),
            v3(c.x - hx, c.y + hy, 0.0),
        ]
    }
}

/// All landmark bars, N row then S row, west to east.
pub fn landmark_bars() -> Vec<LandmarkBar> {
    [Side::N, Side::S]
        .into_iter()
        .flat_map(|side| {
            let y = if side == Side::N {
                LANDMARK_Y
            } else {
                -LANDMARK_Y
            };
            (0..LANDMARK_COUNT_PER_ROW).map(move |k| LandmarkBar {
                k,
                side,
                centre: v3(LANDMARK_X0 + LANDMARK_SPACING * k as f64, y, 0.0),
            })
        })
        .collect()
}

/// The nominal mounting of one camera of the default layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    pub id: u32,
    pub side: Side,
    pub position: Vec3,
    pub yaw_deg: f64,
    pub pitch_deg: f64,
}

/// Camera `id` (0–15) of the default layout; see the module docs.
pub fn camera_mount(id: u32) -> Option<CameraMount> {
    if id as usize >= CAMERA_COUNT {
        return None;
    }
    let group = id / 4;
    let within = id % 4;
    let pair = (group * 2 + within % 2) as usize;
    let side = if within < 2 { Side::N } else { Side::S };
    let (y, yaw) = match side {
        Side::N => (CAMERA_SHOULDER_Y, -CAMERA_YAW_DEG),
        Side::S => (-CAMERA_SHOULDER_Y, CAMERA_YAW_DEG),
    };
    Some(CameraMount {
        id,
        side,
        position: v3(PAIR_X[pair], y, CAMERA_HEIGHT),
        yaw_deg: yaw,
        pitch_deg: CAMERA_PITCH_DEG,
    })
}

/// The camera name used in files and key expressions: `cam04`.
pub fn camera_name(id: u32) -> String {
    format!("cam{id:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_4_and_6_share_an_x_on_opposite_shoulders() {
        let a = camera_mount(4).unwrap();
        let b = camera_mount(6).unwrap();
        assert_eq!(a.position.x, b.position.x);
        assert_eq!((a.side, b.side), (Side::N, Side::S));
        let mut xs: Vec<(i64, Side)> = (0..16)
            .map(|i| camera_mount(i).unwrap())
            .map(|m| (m.position.x as i64, m.side))
            .collect();
        xs.sort();
        xs.dedup();
        assert_eq!(xs.len(), 16, "each (X, shoulder) once");
        assert!(camera_mount(16).is_none());
    }

    #[test]
    fn landmarks_are_symmetric_pairs() {
        let bars = landmark_bars();
        assert_eq!(bars.len(), 62);
        for b in bars.iter().filter(|b| b.side == Side::N) {
            assert!(bars.iter().any(|o| o.side == Side::S
                && o.centre.x == b.centre.x
                && o.centre.y == -b.centre.y));
        }
        assert!(bars
            .iter()
            .all(|b| b.centre.x > ROAD_X_MIN && b.centre.x < ROAD_X_MAX));
        // Both rows cover the whole deck.
        assert!(
            bars.iter().any(|b| b.centre.x < 0.0) && bars.iter().any(|b| b.centre.x > DECK_LENGTH)
        );
    }
}
