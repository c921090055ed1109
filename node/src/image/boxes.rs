//! Boxes and regions of an image, in *edge* pixel coordinates: pixel
//! `(i, j)` covers `[i, i+1) × [j, j+1)`, its centre is `(i + 0.5, j + 0.5)`
//! (subtract 0.5 for the OpenCV convention of the deck mapping).

use super::Rgb;

/// An axis-aligned box, edge coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxXyxy {
    pub x1: f32,
    pub y1: f32,
    pub x2: f32,
    pub y2: f32,
}

impl BoxXyxy {
    pub fn area(&self) -> f32 {
        (self.x2 - self.x1).max(0.0) * (self.y2 - self.y1).max(0.0)
    }

    /// The area the two boxes share.
    pub fn intersection(&self, o: &BoxXyxy) -> f32 {
        let w = (self.x2.min(o.x2) - self.x1.max(o.x1)).max(0.0);
        let h = (self.y2.min(o.y2) - self.y1.max(o.y1)).max(0.0);
        w * h
    }

    /// The smallest box holding both.
    pub fn hull(&self, o: &BoxXyxy) -> BoxXyxy {
        BoxXyxy {
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
            x2: self.x2.max(o.x2),
            y2: self.y2.max(o.y2),
        }
    }

    pub fn iou(&self, o: &BoxXyxy) -> f32 {
        let inter = self.intersection(o);
        inter / (self.area() + o.area() - inter).max(1e-9)
    }
}

/// A rectangle of whole pixels: columns `x .. x + width`, rows `y .. y + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Region {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

impl Region {
    pub fn whole(img: &Rgb<'_>) -> Self {
        Self {
            x: 0,
            y: 0,
            width: img.width,
            height: img.height,
        }
    }

    /// The whole pixels around an edge-coordinate box grown by `margin` of
    /// its size on each side, clipped to a `width × height` image; `None`
    /// when nothing is left.
    pub fn around(b: &BoxXyxy, margin: f32, width: usize, height: usize) -> Option<Self> {
        let (mx, my) = (margin * (b.x2 - b.x1), margin * (b.y2 - b.y1));
        let x0 = (b.x1 - mx).floor().max(0.0) as usize;
        let y0 = (b.y1 - my).floor().max(0.0) as usize;
        let x1 = ((b.x2 + mx).ceil().max(0.0) as usize).min(width);
        let y1 = ((b.y2 + my).ceil().max(0.0) as usize).min(height);
        (x1 > x0 && y1 > y0).then_some(Self {
            x: x0,
            y: y0,
            width: x1 - x0,
            height: y1 - y0,
        })
    }
}

/// Greedy non-maximum suppression of `boxes`, given best first: the
/// indices kept (at most `max`, in order), each overlapping no better
/// kept box by more than `iou`.
pub fn greedy_nms(boxes: &[BoxXyxy], iou: f32, max: usize) -> Vec<usize> {
    let mut suppressed = vec![false; boxes.len()];
    let mut kept = Vec::new();
    for k in 0..boxes.len() {
        if suppressed[k] {
            continue;
        }
        if kept.len() == max {
            break;
        }
        for (j, s) in suppressed.iter_mut().enumerate().skip(k + 1) {
            if !*s && boxes[k].iou(&boxes[j]) > iou {
                *s = true;
            }
        }
        kept.push(k);
    }
    kept
}
