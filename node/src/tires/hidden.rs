//! Tires partly hidden behind another tire of the same vehicle.
//!
//! From a camera beside the lane, a tandem's two tires line up: the nearer
//! one hides the farther one's lower part on its side, and the farther
//! tire's mask, cut there, puts the support point (`contact`) along the
//! road on the visible side of the cut — on `t09`'s middle pairs the
//! farther tandem tire of the truck in the near lane came out 10–25 cm
//! off (mean), every other tire 2–8 cm. A tire whose box meets the box of
//! a tire lower in the image (nearer on the road) is taken as hidden, and
//! the pipeline can widen its σ (`PipelineParams::hidden_sigma_factor`).
//!
//! Where the nearer tire hides the farther one's contact itself, the
//! farther mask's bottom is the nearer tire's outline, not the road: the
//! point found there lies just above the nearer tire's mask
//! ([`contact_on_another`]), and measures nothing of the
//! contact (on `t09` camera 5 such points erred by up to 1.1 m along the
//! road, 6 px, at 30 m); the pipeline leaves them out
//! (`PipelineParams::occlusion_probe_px`).

use crate::detect::yolo::{BoxXyxy, Mask};

/// Whether the road just below contact point `at` (edge coordinates) is
/// another tire: any of `others` holds the pixel `probe_px` below it in
/// its column, or half of that, at probability ≥ 0.5. The column, because
/// the outline is each column's bottom crossing: below it lies what cut
/// the mask there.
pub fn contact_on_another<'a>(
    at: (f32, f32),
    others: impl IntoIterator<Item = &'a Mask>,
    probe_px: f32,
) -> bool {
    if !(at.0 >= 0.0 && at.1 >= 0.0) {
        return false;
    }
    let x = at.0.floor() as usize;
    let rows = [0.5 * probe_px, probe_px].map(|d| (at.1 + d).floor() as usize);
    others
        .into_iter()
        .any(|m| rows.iter().any(|&y| m.at(x, y) >= 0.5))
}

/// For each box, whether it meets (overlaps, or lies within `touch` px
/// of) a box whose bottom is lower in the image.
pub fn hidden_behind(boxes: &[BoxXyxy], touch: f32) -> Vec<bool> {
    boxes
        .iter()
        .enumerate()
        .map(|(i, a)| {
            boxes.iter().enumerate().any(|(j, b)| {
                j != i
                    && b.y2 > a.y2
                    && a.x1 < b.x2 + touch
                    && b.x1 < a.x2 + touch
                    && a.y1 < b.y2 + touch
                    && b.y1 < a.y2 + touch
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::yolo::Region;

    /// A mask holding the pixels of `region` whose centres satisfy `inside`.
    fn mask(region: Region, inside: impl Fn(f32, f32) -> bool) -> Mask {
        let mut prob = Vec::with_capacity(region.width * region.height);
        for y in region.y..region.y + region.height {
            for x in region.x..region.x + region.width {
                prob.push(if inside(x as f32 + 0.5, y as f32 + 0.5) {
                    1.0
                } else {
                    0.0
                });
            }
        }
        Mask { region, prob }
    }

    #[test]
    fn a_contact_on_the_nearer_tires_mask_is_hidden_one_on_the_road_is_not() {
        // The nearer tire: a disc of radius 10 about (50, 50). The farther
        // tire's cut outline ends on it at (45, 41); a contact on the road
        // at (50, 60.5) lies below it.
        let region = Region {
            x: 30,
            y: 30,
            width: 40,
            height: 40,
        };
        let near = mask(region, |x, y| (x - 50.0).hypot(y - 50.0) <= 10.0);
        assert!(contact_on_another((45.0, 41.0), [&near], 2.0));
        assert!(!contact_on_another((50.0, 60.5), [&near], 2.0));
        // Just above the nearer tire's top: the probe reaches it, or not.
        assert!(contact_on_another((50.0, 39.2), [&near], 2.0));
        assert!(!contact_on_another((50.0, 37.0), [&near], 2.0));
        // No other mask, or outside the image: not hidden.
        assert!(!contact_on_another((45.0, 41.0), [], 2.0));
        assert!(!contact_on_another((-1.0, 41.0), [&near], 2.0));
    }

    fn bx(x1: f32, y1: f32, x2: f32, y2: f32) -> BoxXyxy {
        BoxXyxy { x1, y1, x2, y2 }
    }

    #[test]
    fn the_farther_of_two_overlapping_tires_is_hidden() {
        // A tandem seen along the lane: the nearer tire (lower, larger)
        // overlaps the farther one; a front tire stands apart.
        let boxes = [
            bx(100.0, 100.0, 130.0, 140.0),
            bx(122.0, 104.0, 156.0, 150.0),
            bx(300.0, 90.0, 325.0, 125.0),
        ];
        assert_eq!(hidden_behind(&boxes, 0.0), [true, false, false]);
    }

    #[test]
    fn boxes_apart_hide_nothing_unless_within_the_touch_distance() {
        let boxes = [bx(0.0, 0.0, 10.0, 10.0), bx(11.0, 0.0, 21.0, 12.0)];
        assert_eq!(hidden_behind(&boxes, 0.0), [false, false]);
        assert_eq!(hidden_behind(&boxes, 2.0), [true, false]);
        assert!(hidden_behind(&[], 1.0).is_empty());
        assert_eq!(hidden_behind(&boxes[..1], 5.0), [false]);
    }
}
