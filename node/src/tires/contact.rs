//! Where a tire touches the road, from its instance mask.
//!
//! The ground truth (and the thesis, §4.2.6) takes the contact point at the
//! bottom of the tire's *outer face*: `(x_axle, ±outer half track, 0)`. The
//! outer face is a vertical disc; the road is tangent to it there, along
//! the vehicle's direction of travel. In the image, that tangent is the
//! line through the contact pixel towards the vanishing point of the travel
//! direction — tilted, for a camera that looks along the bridge — so the
//! contact pixel is not the mask's lowest pixel but its **support point
//! across the travel direction**: the point of the mask's outline farthest
//! along `n`, the image normal of the travel direction that points down
//! (towards the road in front of the tire). The tread and the inner side
//! lie beyond the outer face, away from the camera, so they do not reach
//! as far along `n`.
//!
//! Sub-pixel rule: the outline is the mask's 0.5 level. In each pixel
//! column the bottom crossing is interpolated linearly between the last
//! pixel centre at or above 0.5 and the next one below it; the support
//! point maximises `n · (x, v(x))` over the columns, refined by the vertex
//! of the parabola through the best column and its neighbours; along the
//! line, the point is the weighted centre of the outline within half a
//! pixel of it (a flat bottom leaves the single best column soft). Coordinates
//! here are edge coordinates (pixel `i` covers `[i, i + 1)`), like the
//! masks'; [`ContactPoint::opencv`] gives the OpenCV convention.

use crate::detect::yolo::Mask;

/// A tire's contact point in the image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    /// Edge coordinates.
    pub u: f32,
    pub v: f32,
    /// Columns of the mask whose bottom edge was found.
    pub columns: usize,
}

impl ContactPoint {
    /// In the OpenCV convention (centre of the top-left pixel at 0, 0).
    pub fn opencv(&self) -> (f32, f32) {
        (self.u - 0.5, self.v - 0.5)
    }
}

/// How far below the support line the outline still counts as its flat
/// bottom, pixels (along the normal).
const FLAT: f32 = 0.5;

/// The bottom crossing of the 0.5 level in column `x` of the mask's region,
/// edge coordinates; `None` when the column holds no mask pixel.
fn bottom_edge(mask: &Mask, col: usize) -> Option<f32> {
    let r = &mask.region;
    let at = |row: usize| mask.prob[row * r.width + col];
    let last = (0..r.height).rev().find(|&row| at(row) >= 0.5)?;
    let y_centre = (r.y + last) as f32 + 0.5;
    if last + 1 >= r.height {
        // The mask runs to the region's bottom: its edge is the border.
        return Some((r.y + r.height) as f32);
    }
    let (p0, p1) = (at(last), at(last + 1));
    let t = if p0 > p1 { (p0 - 0.5) / (p0 - p1) } else { 0.5 };
    Some(y_centre + t.clamp(0.0, 1.0))
}

/// The contact point of a tire mask for a vehicle travelling along image
/// direction `travel` (any length, either sense) at the tire; `None` for
/// an empty or malformed mask or a travel direction that is (nearly)
/// vertical in the image, where the rule has no answer.
pub fn contact_point(mask: &Mask, travel: (f32, f32)) -> Option<ContactPoint> {
    let (dx, dy) = travel;
    let len = (dx * dx + dy * dy).sqrt();
    if !len.is_finite() || len <= 0.0 || dx.abs() < 0.05 * len {
        return None;
    }
    // The normal that points down the image.
    let (mut nx, mut ny) = (-dy / len, dx / len);
    if ny < 0.0 {
        (nx, ny) = (-nx, -ny);
    }
    let r = &mask.region;
    if mask.prob.len() != r.width * r.height {
        return None;
    }
    let edges: Vec<Option<f32>> = (0..r.width).map(|c| bottom_edge(mask, c)).collect();
    let columns = edges.iter().filter(|e| e.is_some()).count();
    let score = |c: usize| edges[c].map(|v| nx * ((r.x + c) as f32 + 0.5) + ny * v);
    let best = (0..r.width)
        .filter_map(|c| score(c).map(|s| (c, s)))
        .max_by(|a, b| a.1.total_cmp(&b.1))?
        .0;
    let x_best = (r.x + best) as f32 + 0.5;
    let b = score(best)?;
    // Parabola through the best column and its neighbours (when both
    // exist): its vertex is the support line's offset along the columns
    // and its value the support line itself.
    let neighbours = (
        best.checked_sub(1).and_then(score),
        (best + 1 < r.width).then(|| score(best + 1)).flatten(),
    );
    let (offset, s_max) = match neighbours {
        (Some(a), Some(c)) if a - 2.0 * b + c < -1e-6 => {
            let k = a - 2.0 * b + c;
            let o = (0.5 * (a - c) / k).clamp(-0.5, 0.5);
            (o, b + 0.5 * (c - a) * o + 0.5 * k * o * o)
        }
        _ => (0.0, b),
    };
    // Along the support line a flat bottom leaves the point soft (a small
    // error across moves it far along): take the centre of the outline
    // within `FLAT` pixels of the line, weighted by how close, which is the
    // support point for any outline symmetric about it.
    let floor = s_max - FLAT;
    let (mut sw, mut swx) = (0f32, 0f32);
    for c in 0..r.width {
        if let Some(sc) = score(c) {
            let w = sc - floor;
            if w > 0.0 {
                sw += w;
                swx += w * ((r.x + c) as f32 + 0.5);
            }
        }
    }
    let u = if sw > 0.0 { swx / sw } else { x_best + offset };
    // The point of the support line n·p = s_max at column position u.
    let v = (s_max - nx * u) / ny;
    Some(ContactPoint { u, v, columns })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::yolo::Region;

    /// An anti-aliased ellipse mask: centre, semi-axes, rotation; the
    /// probability is the pixel's covered share (16×16 samples).
    fn ellipse(cx: f32, cy: f32, a: f32, b: f32, rot: f32, region: Region) -> Mask {
        let (s, c) = rot.sin_cos();
        let mut prob = Vec::with_capacity(region.width * region.height);
        for y in region.y..region.y + region.height {
            for x in region.x..region.x + region.width {
                let mut inside = 0;
                for j in 0..16 {
                    for i in 0..16 {
                        let px = x as f32 + (i as f32 + 0.5) / 16.0 - cx;
                        let py = y as f32 + (j as f32 + 0.5) / 16.0 - cy;
                        let (qx, qy) = (c * px + s * py, -s * px + c * py);
                        if (qx / a).powi(2) + (qy / b).powi(2) <= 1.0 {
                            inside += 1;
                        }
                    }
                }
                prob.push(inside as f32 / 256.0);
            }
        }
        Mask { region, prob }
    }

    /// The exact support point of that ellipse along unit normal `n`.
    fn support(cx: f32, cy: f32, a: f32, b: f32, rot: f32, n: (f32, f32)) -> (f32, f32) {
        let (s, c) = rot.sin_cos();
        // n in the ellipse's frame, then x = A⁻¹n / √(nᵀA⁻¹n) with A = diag(1/a², 1/b²).
        let (qx, qy) = (c * n.0 + s * n.1, -s * n.0 + c * n.1);
        let k = (a * a * qx * qx + b * b * qy * qy).sqrt();
        let (ex, ey) = (a * a * qx / k, b * b * qy / k);
        (cx + c * ex - s * ey, cy + s * ex + c * ey)
    }

    #[test]
    fn finds_the_support_point_across_the_travel_direction_to_a_tenth_of_a_pixel() {
        let region = Region {
            x: 90,
            y: 40,
            width: 60,
            height: 60,
        };
        let mut worst: f32 = 0.0;
        for &(a, b, rot) in &[
            (14.0, 20.0, 0.0),
            (9.0, 16.0, 0.3),
            (20.0, 12.0, -0.4),
            (6.0, 8.0, 0.1),
        ] {
            for &travel in &[(1.0, 0.0), (1.0, 0.35), (1.0, -0.6), (-1.0, 0.2)] {
                for &(cx, cy) in &[(120.0, 70.0), (120.37, 69.81), (119.62, 70.55)] {
                    let m = ellipse(cx, cy, a, b, rot, region);
                    let got = contact_point(&m, travel).unwrap();
                    let (dx, dy): (f32, f32) = travel;
                    let l = (dx * dx + dy * dy).sqrt();
                    let mut n = (-dy / l, dx / l);
                    if n.1 < 0.0 {
                        n = (-n.0, -n.1);
                    }
                    let want = support(cx, cy, a, b, rot, n);
                    // Along the normal the point is sharp; along the
                    // tangent a flat bottom makes it soft: score both.
                    let (ex, ey) = (got.u - want.0, got.v - want.1);
                    let across = (ex * n.0 + ey * n.1).abs();
                    let along = (ex * n.1 - ey * n.0).abs();
                    worst = worst.max(across);
                    assert!(
                        across < 0.1 && along < 0.5,
                        "ellipse {a}×{b} rot {rot} at ({cx}, {cy}), travel {travel:?}: got ({}, {}), want {want:?}",
                        got.u,
                        got.v
                    );
                }
            }
        }
        assert!(worst > 0.0);
    }

    #[test]
    fn a_tilted_travel_direction_moves_the_point_off_the_lowest_pixel() {
        let region = Region {
            x: 0,
            y: 0,
            width: 60,
            height: 60,
        };
        let m = ellipse(30.0, 30.0, 10.0, 18.0, 0.0, region);
        let flat = contact_point(&m, (1.0, 0.0)).unwrap();
        let tilted = contact_point(&m, (1.0, 0.5)).unwrap();
        assert!((flat.u - 30.0).abs() < 0.3 && (flat.v - 48.0).abs() < 0.1);
        // Travel down to the right: the support point moves left.
        assert!(tilted.u < flat.u - 2.0, "{tilted:?}");
        assert_eq!(tilted.opencv(), (tilted.u - 0.5, tilted.v - 0.5));
    }

    #[test]
    fn empty_masks_and_vertical_travel_have_no_contact_point() {
        let region = Region {
            x: 0,
            y: 0,
            width: 8,
            height: 8,
        };
        let empty = Mask {
            region,
            prob: vec![0.0; 64],
        };
        assert!(contact_point(&empty, (1.0, 0.0)).is_none());
        let m = ellipse(4.0, 4.0, 2.0, 2.0, 0.0, region);
        assert!(contact_point(&m, (0.0, 1.0)).is_none());
        assert!(contact_point(&m, (0.0, 0.0)).is_none());
        assert!(contact_point(&m, (1.0, 0.0)).is_some());
    }
}
