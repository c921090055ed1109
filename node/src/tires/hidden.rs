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

use crate::detect::yolo::BoxXyxy;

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
