//! The image of a tire standing on the deck, drawn from the camera's pose,
//! and what the contact rule finds on it.
//!
//! The contact rule ([`super::contact`]) takes the support point of the
//! mask's 0.5 level. Where the camera sees a tire's outer face nearly
//! edge-on (a camera on the shoulder looking along the lane beside it),
//! that face is a pixel or two wide in the image and the last pixels of
//! its bottom taper to a sliver that no pixel's 0.5 level reaches: every
//! mask of it, exact or not, ends up the face's edge from the contact,
//! and the point lands farther from the camera along the deck (`t09`
//! camera 5, exact masks: +3 / +5 / +10 cm at 20–30 / 30–40 / 40–50 m).
//! That error is the pixels', so it can be drawn: [`Drawing::rule_offset`] draws
//! the tire as a cylinder standing at a deck point, through the camera's
//! projection, with its pixels sampled as the camera samples them
//! ([`Sampling`]), and returns where the rule puts its contact against
//! where the contact projects. Subtracting it from a found point takes
//! the rule's share of the error out. On the simulator's exact masks,
//! sampled at pixel centres, that leaves ±2.5 cm along the deck at
//! 10–50 m on `t07` and `t09`; on the tire model's masks the gain is
//! smaller and not everywhere (`node/README.md`, "Drawing the tire").
//!
//! Layout: [`TireShape`] (radius, width); [`Sampling`]; [`Drawing`] (a
//! tire to draw: its outline, the convex hull of its two rims' images;
//! the rule's point on it; the rule's error; a found point less it);
//! [`coverage_mask`] (a convex polygon drawn into a [`Mask`]).

use super::contact::{contact_point, down_normal};
use crate::detect::yolo::{Mask, Region};

/// A tire as a cylinder (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireShape {
    pub radius_m: f64,
    pub width_m: f64,
}

impl Default for TireShape {
    /// A truck tire (a 315/80 R22.5 is 0.54 m in radius and 0.31 m wide).
    fn default() -> Self {
        Self {
            radius_m: 0.5,
            width_m: 0.3,
        }
    }
}

/// Points on each rim of the tire drawn.
const RIM_POINTS: usize = 96;

/// Sub-rows per pixel row of [`coverage_mask`].
const SUB_ROWS: usize = 8;

/// A tire to draw, and how: the camera's projection (`project` gives the
/// pixel, OpenCV convention, of the point `height` m above a deck point:
/// `DeckMapping::project_above`), the side its outer face looks to
/// (`outward`, +1: +Y, −1: −Y), its shape, the image direction its
/// vehicle travels in at it (`travel`, for the contact rule) and how the
/// camera samples pixels.
#[derive(Clone, Copy)]
pub struct Drawing<'a> {
    pub project: &'a dyn Fn(f64, f64, f64) -> Option<(f64, f64)>,
    pub outward: f64,
    pub shape: TireShape,
    pub travel: (f32, f32),
    pub sampling: Sampling,
}

impl Drawing<'_> {
    /// The image of the tire whose outer face touches the deck at `(x,
    /// y)`, rolling along X: the convex hull of the images of its two
    /// rims, which is the image of the cylinder; `None` when a rim point
    /// does not project.
    pub fn outline(&self, x: f64, y: f64) -> Option<Vec<(f64, f64)>> {
        let r = self.shape.radius_m;
        let inner = y - self.outward.signum() * self.shape.width_m;
        let mut pts = Vec::with_capacity(2 * RIM_POINTS);
        for face in [y, inner] {
            for k in 0..RIM_POINTS {
                let a = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
                pts.push((self.project)(x + r * a.cos(), face, r + r * a.sin())?);
            }
        }
        convex_hull(pts)
    }

    /// The contact rule's point (OpenCV pixel convention) on the tire
    /// drawn standing on `(x, y)` ([`Drawing::outline`]) and moved
    /// `shift` px in the image; `None` where the tire cannot be drawn or
    /// the rule has no answer.
    pub fn contact(&self, x: f64, y: f64, shift: (f64, f64)) -> Option<(f64, f64)> {
        self.contact_on(&self.outline(x, y)?, shift)
    }

    /// The contact rule's point on the drawn outline `outline` moved
    /// `shift` px in the image.
    fn contact_on(&self, outline: &[(f64, f64)], shift: (f64, f64)) -> Option<(f64, f64)> {
        let poly: Vec<(f64, f64)> = outline
            .iter()
            .map(|p| (p.0 + shift.0, p.1 + shift.1))
            .collect();
        // The rule looks only at the outline near its support line: draw
        // that part (within `NEAR_SUPPORT_PX` of it along the normal).
        let (nx, ny) = down_normal(self.travel)?;
        let along = |p: &(f64, f64)| f64::from(nx) * p.0 + f64::from(ny) * p.1;
        let top = poly.iter().map(along).fold(f64::MIN, f64::max) - NEAR_SUPPORT_PX;
        let near = clip(&poly, |p| along(p) - top);
        let cp = contact_point(
            &coverage_mask_within(&poly, self.sampling, &near)?,
            self.travel,
        )?;
        let (u, v) = cp.opencv();
        Some((f64::from(u), f64::from(v)))
    }

    /// Where the contact rule puts the contact of the tire drawn standing
    /// on `(x, y)`, less where that point projects: the rule's own error
    /// there (px, `(du, dv)`). The error of a sliver depends on where the
    /// pixel grid cuts it, which a point found to a fraction of a pixel
    /// does not tell: it is averaged over the tire drawn at `PHASES` ×
    /// `PHASES` sub-pixel shifts. `None` where the tire cannot be drawn or
    /// the rule has no answer at half the shifts.
    pub fn rule_offset(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let (tu, tv) = (self.project)(x, y, 0.0)?;
        let outline = self.outline(x, y)?;
        let (mut sum, mut n) = ((0.0, 0.0), 0usize);
        for i in 0..PHASES {
            for j in 0..PHASES {
                let d = (
                    (i as f64 + 0.5) / PHASES as f64 - 0.5,
                    (j as f64 + 0.5) / PHASES as f64 - 0.5,
                );
                let Some((u, v)) = self.contact_on(&outline, d) else {
                    continue;
                };
                sum.0 += u - (tu + d.0);
                sum.1 += v - (tv + d.1);
                n += 1;
            }
        }
        (2 * n >= PHASES * PHASES).then(|| (sum.0 / n as f64, sum.1 / n as f64))
    }

    /// The rule's point `(u, v)` (OpenCV pixel convention) less the
    /// rule's own error ([`Drawing::rule_offset`]) where it maps: the tire
    /// is drawn at `to_deck` of the point, then again at `to_deck` of the
    /// point so moved. The point itself where the tire cannot be drawn.
    pub fn without_rule_error(
        &self,
        (u, v): (f64, f64),
        to_deck: &dyn Fn(f64, f64) -> Option<(f64, f64)>,
    ) -> (f64, f64) {
        let mut out = (u, v);
        for _ in 0..ROUNDS {
            let Some((x, y)) = to_deck(out.0, out.1) else {
                break;
            };
            let Some((du, dv)) = self.rule_offset(x, y) else {
                break;
            };
            out = (u - du, v - dv);
        }
        out
    }
}

/// The convex hull of `pts`, counter-clockwise in a y-down image
/// (Andrew's monotone chain); `None` for fewer than three distinct
/// points or non-finite ones.
fn convex_hull(mut pts: Vec<(f64, f64)>) -> Option<Vec<(f64, f64)>> {
    if pts.iter().any(|p| !p.0.is_finite() || !p.1.is_finite()) {
        return None;
    }
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup();
    if pts.len() < 3 {
        return None;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    // The lower chain left to right, then the upper one back, which never
    // pops into the lower one.
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(pts.len() + 1);
    let push = |hull: &mut Vec<(f64, f64)>, p, floor: usize| {
        while hull.len() >= floor && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    };
    for &p in &pts {
        push(&mut hull, p, 2);
    }
    let floor = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        push(&mut hull, p, floor);
    }
    hull.pop();
    (hull.len() >= 3).then_some(hull)
}

/// How a pixel's value comes from the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Sampling {
    /// The share of the pixel the tire covers: a sensor integrating over
    /// its pixels' area.
    #[default]
    Area,
    /// The point at the pixel's centre: a renderer's object-id buffer
    /// (the simulator draws its geometry so, and its tire masks).
    Centre,
}

/// Convex polygon `poly` (OpenCV pixel convention) drawn into a mask
/// with a pixel of background around it, each pixel sampled as
/// `sampling` says; `None` when the polygon reaches above or left of the
/// image.
pub fn coverage_mask(poly: &[(f64, f64)], sampling: Sampling) -> Option<Mask> {
    coverage_mask_within(poly, sampling, poly)
}

/// [`coverage_mask`] drawn only over the bounding box of `within`.
fn coverage_mask_within(
    poly: &[(f64, f64)],
    sampling: Sampling,
    within: &[(f64, f64)],
) -> Option<Mask> {
    // Edge coordinates: pixel i covers [i, i + 1).
    let pts: Vec<(f64, f64)> = poly.iter().map(|&(u, v)| (u + 0.5, v + 0.5)).collect();
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for &(u, v) in within {
        x0 = x0.min(u + 0.5);
        y0 = y0.min(v + 0.5);
        x1 = x1.max(u + 0.5);
        y1 = y1.max(v + 0.5);
    }
    if !(x0 >= 1.0 && y0 >= 1.0 && x1 - x0 < 4096.0 && y1 - y0 < 4096.0) {
        return None;
    }
    let region = Region {
        x: x0 as usize - 1,
        y: y0 as usize - 1,
        width: x1 as usize - x0 as usize + 3,
        height: y1 as usize - y0 as usize + 3,
    };
    let mut prob = vec![0f32; region.width * region.height];
    let sub_rows = match sampling {
        Sampling::Area => SUB_ROWS,
        Sampling::Centre => 1,
    };
    let n = pts.len();
    for row in 0..region.height {
        for s in 0..sub_rows {
            let yy = (region.y + row) as f64 + (s as f64 + 0.5) / sub_rows as f64;
            // Where the sub-row crosses the polygon's edges.
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for i in 0..n {
                let (a, b) = (pts[i], pts[(i + 1) % n]);
                if (a.1 <= yy) != (b.1 <= yy) {
                    let u = a.0 + (yy - a.1) / (b.1 - a.1) * (b.0 - a.0);
                    lo = lo.min(u);
                    hi = hi.max(u);
                }
            }
            if lo >= hi {
                continue;
            }
            let first = (lo.floor() as usize).saturating_sub(region.x);
            let last = ((hi.ceil() as usize).saturating_sub(region.x)).min(region.width);
            for col in first..last {
                let px = (region.x + col) as f64;
                let value = match sampling {
                    Sampling::Area => (hi.min(px + 1.0) - lo.max(px)).max(0.0) / SUB_ROWS as f64,
                    Sampling::Centre => f64::from(u8::from((lo..hi).contains(&(px + 0.5)))),
                };
                prob[row * region.width + col] += value as f32;
            }
        }
    }
    Some(Mask { region, prob })
}

/// How far from the support line along its normal the outline is drawn
/// for the contact rule, pixels (the rule looks half a pixel in, and two
/// for the outline's continuation).
const NEAR_SUPPORT_PX: f64 = 4.0;

/// The part of convex polygon `poly` where `f` is non-negative (`f`
/// affine).
fn clip(poly: &[(f64, f64)], f: impl Fn(&(f64, f64)) -> f64) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(poly.len() + 1);
    for (i, a) in poly.iter().enumerate() {
        let b = &poly[(i + 1) % poly.len()];
        let (fa, fb) = (f(a), f(b));
        if fa >= 0.0 {
            out.push(*a);
        }
        if (fa >= 0.0) != (fb >= 0.0) {
            let t = fa / (fa - fb);
            out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
        }
    }
    out
}

/// Sub-pixel shifts per axis over which [`Drawing::rule_offset`]
/// averages.
const PHASES: usize = 4;

/// Rounds of [`Drawing::without_rule_error`]: each draws the tire where
/// the last round's point maps.
const ROUNDS: usize = 2;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_covers_its_pixels_in_part_at_its_edges() {
        // OpenCV corners (9.75, 9.75)–(12.25, 11.5): edge 10.25–12.75 × 10.25–12.0.
        let sq = [(9.75, 9.75), (12.25, 9.75), (12.25, 11.5), (9.75, 11.5)];
        let m = coverage_mask(&sq, Sampling::Area).unwrap();
        let total: f32 = m.prob.iter().sum();
        assert!((total - 2.5 * 1.75).abs() < 0.02, "area {total}");
        assert!((m.at(11, 11) - 1.0).abs() < 1e-3);
        assert!((m.at(10, 11) - 0.75).abs() < 1e-3);
        assert!((m.at(12, 11) - 0.75).abs() < 1e-3);
        assert!((m.at(11, 10) - 0.75).abs() < 0.07);
        assert_eq!(m.at(13, 11), 0.0);
    }

    #[test]
    fn the_hull_is_the_outline_of_the_points() {
        let pts = vec![
            (0.0, 0.0),
            (4.0, 0.0),
            (4.0, 3.0),
            (0.0, 3.0),
            (2.0, 1.0),
            (1.0, 2.0),
        ];
        let h = convex_hull(pts).unwrap();
        assert_eq!(h.len(), 4);
        assert!(convex_hull(vec![(0.0, 0.0), (1.0, 1.0)]).is_none());
    }

    /// A pinhole 5 m above the deck at the origin, looking along deck
    /// direction `yaw` (rad from +X) and pitched down 15°, 1000 px focal
    /// length, a 1280 × 720 image.
    fn camera(yaw: f64) -> impl Fn(f64, f64, f64) -> Option<(f64, f64)> {
        move |x, y, h| {
            let (ys, yc) = yaw.sin_cos();
            let (ahead, left, dz) = (x * yc + y * ys, -x * ys + y * yc, h - 5.0);
            let (s, c) = 15f64.to_radians().sin_cos();
            let fwd = ahead * c - dz * s;
            let down = -(ahead * s + dz * c);
            (fwd > 0.1).then(|| (640.0 - 1000.0 * left / fwd, 360.0 + 1000.0 * down / fwd))
        }
    }

    fn offset(yaw: f64, x: f64, y: f64, outward: f64) -> (f64, f64) {
        let cam = camera(yaw);
        let a = cam(x - 0.5, y, 0.0).unwrap();
        let b = cam(x + 0.5, y, 0.0).unwrap();
        let drawing = Drawing {
            project: &cam,
            outward,
            shape: TireShape::default(),
            travel: ((b.0 - a.0) as f32, (b.1 - a.1) as f32),
            sampling: Sampling::Area,
        };
        drawing.rule_offset(x, y).unwrap()
    }

    #[test]
    fn a_tire_seen_face_on_leaves_the_rule_little_error_and_edge_on_more() {
        // Face on: the camera looking across the road at a tire 12 m
        // off, its outer face towards the camera.
        let near = offset(std::f64::consts::FRAC_PI_2, 0.0, 12.0, -1.0);
        assert!(near.0.hypot(near.1) < 0.2, "{near:?}");
        // Edge on: the camera looking along the road at a tire 40 m
        // ahead and 2 m beside it, the face seen at 3°: the rule's point
        // lies up the image, farther along the road.
        let far = offset(0.0, 40.0, 2.0, -1.0);
        assert!(far.1 < -0.1, "{far:?}");
    }
}
