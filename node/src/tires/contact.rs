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

use crate::image::{Mask, Region, Rgb};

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

    /// The point of this one's support line (across `travel`, as
    /// [`contact_point`] found it) where the line through `through` along
    /// `direction` meets it (edge coordinates); `None` when the two are
    /// within about 10° of parallel.
    pub fn on_line_through(
        &self,
        travel: (f32, f32),
        through: (f32, f32),
        direction: (f32, f32),
    ) -> Option<ContactPoint> {
        let (nx, ny) = down_normal(travel)?;
        let dl = direction.0.hypot(direction.1);
        let across = nx * direction.0 + ny * direction.1;
        if !dl.is_finite() || across.abs() < 0.17 * dl {
            return None;
        }
        let s = nx * self.u + ny * self.v;
        let t = (s - (nx * through.0 + ny * through.1)) / across;
        Some(ContactPoint {
            u: through.0 + t * direction.0,
            v: through.1 + t * direction.1,
            columns: self.columns,
        })
    }
}

/// The unit normal of image direction `travel` that points down the
/// image; `None` for a travel direction that is (nearly) vertical.
pub(crate) fn down_normal(travel: (f32, f32)) -> Option<(f32, f32)> {
    let (dx, dy) = travel;
    let len = (dx * dx + dy * dy).sqrt();
    if !len.is_finite() || len <= 0.0 || dx.abs() < 0.05 * len {
        return None;
    }
    let (nx, ny) = (-dy / len, dx / len);
    Some(if ny < 0.0 { (-nx, -ny) } else { (nx, ny) })
}

/// With at least this many columns snapped to the image's edge, the
/// columns without an edge are left out ([`contact_point_on`]).
const MIN_SNAPPED_COLUMNS: usize = 3;

/// The largest step along the normal between a column's bottom edge and
/// its neighbour's for the outline to continue there, pixels.
const MAX_OUTLINE_STEP_PX: f32 = 2.0;

/// With at least this many columns continued by a neighbour, the others
/// (spurs) are left out ([`contact_point_on`]).
const MIN_CONTINUED_COLUMNS: usize = 3;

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

/// Snapping a mask's bottom outline to the tire–road edge of the image.
///
/// The tire model's masks are decoded from prototypes at a quarter of its
/// input, so their outline is soft and can sit a fraction of a cell off
/// the tire's edge; at 30 m a quarter of a pixel down the image is 6 cm
/// along the deck. The image itself has the edge sharp: rubber is darker
/// than the road, in sun or in shade. In each column of the mask the
/// bottom crossing moves to the nearest step up in brightness (downwards)
/// within `reach` of it, located to sub-pixel by the parabola through the
/// step and its neighbours. The nearest step rather than the strongest: a
/// vehicle's shadow on the road ends in a second, often stronger, step
/// just below the tire. Columns without such a step are left out of the
/// support point, unless fewer than [`MIN_SNAPPED_COLUMNS`] have one (then
/// the mask's outline stands as it is): where the face is in shade on a
/// shaded road the edge is faint, and there the model's outline, which
/// can reach a pixel below the tire beside the contact, is no guide.
///
/// Limit: the step is taken between two rows, so a faint edge spread over
/// two (rubber in shade on a shaded road, crossed obliquely) can be missed
/// and a farther, stronger one taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeSnap {
    /// Search this share of the mask's height above and below its edge…
    pub reach: f32,
    /// …but at least this many pixels.
    pub min_reach_px: f32,
    /// The rise in brightness (grey levels, from one row to the next)
    /// that counts as an edge.
    pub min_step: f32,
}

impl Default for EdgeSnap {
    fn default() -> Self {
        Self {
            reach: 0.1,
            min_reach_px: 2.0,
            min_step: 4.0,
        }
    }
}

impl EdgeSnap {
    /// The image's tire–road edge in image column `x` nearest to `edge`
    /// (edge coordinates), within `reach` pixels; `None` when there is no
    /// step of `min_step` there.
    fn snap(&self, img: &Rgb<'_>, x: usize, edge: f32, reach: f32) -> Option<f32> {
        if x >= img.width || img.height < 3 {
            return None;
        }
        // Step i lies between rows i and i + 1: at edge coordinate i + 1.
        let step = |i: usize| img.grey(x, i + 1) - img.grey(x, i);
        let lo = ((edge - reach - 1.0).floor().max(1.0)) as usize;
        let hi = ((edge + reach - 1.0).ceil().max(0.0) as usize).min(img.height - 3);
        let mut best: Option<(f32, f32)> = None;
        for i in lo..=hi {
            let (a, b, c) = (step(i - 1), step(i), step(i + 1));
            if b < self.min_step || b < a || b < c {
                continue;
            }
            let k = a - 2.0 * b + c;
            let o = if k < -1e-6 {
                (0.5 * (a - c) / k).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let at = (i + 1) as f32 + o;
            let d = (at - edge).abs();
            if d <= reach && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, at));
            }
        }
        best.map(|(_, at)| at)
    }
}

/// The contact point of a tire mask for a vehicle travelling along image
/// direction `travel` (any length, either sense) at the tire; `None` for
/// an empty or malformed mask or a travel direction that is (nearly)
/// vertical in the image, where the rule has no answer.
pub fn contact_point(mask: &Mask, travel: (f32, f32)) -> Option<ContactPoint> {
    contact_point_on(mask, travel, None)
}

/// [`contact_point`] with the mask's bottom outline snapped to the image's
/// edge ([`EdgeSnap`]) when `image` is given (the frame the mask is of).
pub fn contact_point_on(
    mask: &Mask,
    travel: (f32, f32),
    image: Option<(&Rgb<'_>, &EdgeSnap)>,
) -> Option<ContactPoint> {
    let (nx, ny) = down_normal(travel)?;
    let r = &mask.region;
    if mask.prob.len() != r.width * r.height {
        return None;
    }
    let outline: Vec<Option<f32>> = (0..r.width).map(|c| bottom_edge(mask, c)).collect();
    let columns = outline.iter().filter(|e| e.is_some()).count();
    let mut edges = outline.clone();
    if let Some((img, snap)) = image {
        let reach = (snap.reach * r.height as f32).max(snap.min_reach_px);
        let snapped: Vec<Option<f32>> = edges
            .iter()
            .enumerate()
            .map(|(c, e)| e.and_then(|v| snap.snap(img, r.x + c, v, reach)))
            .collect();
        // The columns where the image shows no edge are left out (see
        // `EdgeSnap`), unless too few show one.
        if snapped.iter().flatten().count() >= MIN_SNAPPED_COLUMNS {
            edges = snapped;
        }
    }
    support_point(&outline, edges, r, (nx, ny), columns)
}

/// The support point along the down normal `n` of the bottom outline
/// `edges` (one bottom edge per column of region `r`, some left out),
/// with the spurs left out; `outline` is the mask's own, which stands in
/// for a neighbour that `edges` leaves out.
fn support_point(
    outline: &[Option<f32>],
    mut edges: Vec<Option<f32>>,
    r: &Region,
    (nx, ny): (f32, f32),
    columns: usize,
) -> Option<ContactPoint> {
    let along_n =
        |e: &[Option<f32>], c: usize| e[c].map(|v| nx * ((r.x + c) as f32 + 0.5) + ny * v);
    // A column the outline does not continue from is a spur, not the
    // tire's bottom: at the support point the outline is tangent to the
    // support line, so a neighbouring column (its edge, or the mask's
    // where it has none) lies within a pixel or so of it along `n`.
    let continued: Vec<Option<f32>> = (0..r.width)
        .map(|c| {
            let s = along_n(&edges, c)?;
            let neighbours = [c.checked_sub(1), (c + 1 < r.width).then_some(c + 1)];
            neighbours
                .into_iter()
                .flatten()
                .filter_map(|k| along_n(&edges, k).or_else(|| along_n(outline, k)))
                .any(|sk| (sk - s).abs() <= MAX_OUTLINE_STEP_PX)
                .then_some(edges[c])
                .flatten()
        })
        .collect();
    if continued.iter().flatten().count() >= MIN_CONTINUED_COLUMNS {
        edges = continued;
    }
    let score = |c: usize| along_n(&edges, c);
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
    use crate::image::Region;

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
    fn a_spur_the_outline_does_not_continue_is_not_the_support_point() {
        // A tire (ellipse 14 × 20 about (120, 70), bottom at 90) whose mask
        // also holds a one-column finger at its left, down to row 93: the
        // model reaching into the tire beside it (`t07` camera 4, frame 80).
        let region = Region {
            x: 90,
            y: 40,
            width: 60,
            height: 60,
        };
        let mut m = ellipse(120.0, 70.0, 14.0, 20.0, 0.0, region);
        for row in 66..93 {
            m.prob[(row - region.y) * region.width + (105 - region.x)] = 1.0;
        }
        for travel in [(1.0, 0.0), (1.0, 0.2), (-1.0, 0.15)] {
            let got = contact_point(&m, travel).unwrap();
            let clean =
                contact_point(&ellipse(120.0, 70.0, 14.0, 20.0, 0.0, region), travel).unwrap();
            assert!(
                (got.u - clean.u).abs() < 0.05 && (got.v - clean.v).abs() < 0.05,
                "travel {travel:?}: got ({}, {}), without the finger ({}, {})",
                got.u,
                got.v,
                clean.u,
                clean.v
            );
        }
    }

    /// A grey image (as RGB) of the anti-aliased ellipse at `level` on a
    /// road at `road`, with a band of `shadow` from the ellipse's lowest
    /// point down to `shadow_to` rows below it (a vehicle's shadow).
    #[allow(clippy::too_many_arguments)]
    fn scene(
        w: usize,
        h: usize,
        e: (f32, f32, f32, f32, f32),
        level: f32,
        road: f32,
        shadow: f32,
        shadow_to: f32,
    ) -> Vec<u8> {
        let whole = Region {
            x: 0,
            y: 0,
            width: w,
            height: h,
        };
        let m = ellipse(e.0, e.1, e.2, e.3, e.4, whole);
        let bottom = e.1 + e.3;
        let mut data = Vec::with_capacity(w * h * 3);
        for (i, p) in m.prob.iter().enumerate() {
            let y = (i / w) as f32 + 0.5;
            let ground = if y > bottom - e.3 / 2.0 && y < bottom + shadow_to {
                shadow
            } else {
                road
            };
            let g = (p * level + (1.0 - p) * ground).round() as u8;
            data.extend([g, g, g]);
        }
        data
    }

    /// The ellipse's mask as a coarse model gives it: shifted and soft.
    fn coarse(e: (f32, f32, f32, f32, f32), shift: (f32, f32), region: Region) -> Mask {
        let mut m = ellipse(e.0 + shift.0, e.1 + shift.1, e.2 + 1.0, e.3, e.4, region);
        // Soften: a 5-row vertical box blur of the probabilities.
        let r = m.region;
        let src = m.prob.clone();
        for y in 0..r.height {
            for x in 0..r.width {
                let (lo, hi) = (y.saturating_sub(2), (y + 2).min(r.height - 1));
                let sum: f32 = (lo..=hi).map(|j| src[j * r.width + x]).sum();
                m.prob[y * r.width + x] = sum / (hi - lo + 1) as f32;
            }
        }
        m
    }

    #[test]
    fn snapping_to_the_image_edge_undoes_a_coarse_masks_offset() {
        let (w, h) = (120, 100);
        let region = Region {
            x: 30,
            y: 10,
            width: 60,
            height: 80,
        };
        let snap = EdgeSnap::default();
        for &(e, travel) in &[
            ((60.3, 48.0, 12.0, 22.0, 0.0), (1.0, 0.0)),
            ((59.6, 47.4, 10.0, 20.0, 0.2), (1.0, 0.4)),
            ((60.0, 48.6, 14.0, 24.0, -0.1), (-1.0, 0.25)),
        ] {
            // Sunlit (rubber 30 on road 52) and in shade (10 on 26, with
            // the shadow ending 3 rows below the tire in a stronger step).
            for &(level, road, shadow, shadow_to) in
                &[(30.0, 52.0, 52.0, 0.0), (10.0, 52.0, 26.0, 3.0)]
            {
                let data = scene(w, h, e, level, road, shadow, shadow_to);
                let img = Rgb::new(w, h, &data).unwrap();
                let (dx, dy): (f32, f32) = travel;
                let l = dx.hypot(dy);
                let mut n = (-dy / l, dx / l);
                if n.1 < 0.0 {
                    n = (-n.0, -n.1);
                }
                let want = support(e.0, e.1, e.2, e.3, e.4, n);
                let across = |p: ContactPoint| (p.u - want.0) * n.0 + (p.v - want.1) * n.1;
                for shift in [(0.8, -1.2), (-0.5, 1.1)] {
                    let m = coarse(e, shift, region);
                    let raw = contact_point(&m, travel).unwrap();
                    let got = contact_point_on(&m, travel, Some((&img, &snap))).unwrap();
                    assert!(
                        across(raw).abs() > 0.5,
                        "the coarse mask is off: {}",
                        across(raw)
                    );
                    assert!(
                        across(got).abs() < 0.2,
                        "{e:?} level {level} on {shadow}, shift {shift:?}: {} px across after snapping ({} before)",
                        across(got),
                        across(raw)
                    );
                }
            }
        }
    }

    #[test]
    fn columns_without_an_edge_are_left_out_where_enough_have_one() {
        // A sunlit tire on the road, but right of x = 63 the road is as
        // dark as the rubber (no edge), and there the mask reaches 2 rows
        // below the tire.
        let (w, h) = (120, 100);
        let e = (60.3, 48.0, 12.0, 22.0, 0.0);
        let mut data = scene(w, h, e, 30.0, 52.0, 52.0, 0.0);
        for (i, px) in data.chunks_mut(3).enumerate() {
            if (i % w) >= 63 && (i / w) as f32 > e.1 {
                px.fill(30);
            }
        }
        let img = Rgb::new(w, h, &data).unwrap();
        let region = Region {
            x: 30,
            y: 10,
            width: 60,
            height: 80,
        };
        let mut m = ellipse(e.0, e.1, e.2, e.3, e.4, region);
        for c in 63 - region.x..region.width {
            if let Some(last) = (0..region.height)
                .rev()
                .find(|&r| m.prob[r * region.width + c] >= 0.5)
            {
                for r in last + 1..(last + 3).min(region.height) {
                    m.prob[r * region.width + c] = 1.0;
                }
            }
        }
        let want = (e.0, e.1 + e.3);
        let raw = contact_point(&m, (1.0, 0.0)).unwrap();
        assert!(
            raw.u > want.0 + 1.0,
            "the protrusion moves the mask's point: {raw:?}"
        );
        let got = contact_point_on(&m, (1.0, 0.0), Some((&img, &EdgeSnap::default()))).unwrap();
        assert!(
            (got.u - want.0).abs() < 0.3 && (got.v - want.1).abs() < 0.2,
            "{got:?}, want {want:?}"
        );
    }

    #[test]
    fn without_an_edge_in_reach_the_masks_outline_stands() {
        let (w, h) = (80, 80);
        let region = Region {
            x: 10,
            y: 5,
            width: 60,
            height: 70,
        };
        let e = (40.0, 38.0, 10.0, 18.0, 0.0);
        let m = coarse(e, (0.0, 0.0), region);
        let flat = vec![40u8; w * h * 3];
        let img = Rgb::new(w, h, &flat).unwrap();
        let snap = EdgeSnap::default();
        let raw = contact_point(&m, (1.0, 0.1)).unwrap();
        let got = contact_point_on(&m, (1.0, 0.1), Some((&img, &snap))).unwrap();
        assert_eq!(raw, got);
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
    fn a_point_moves_along_its_support_line_to_meet_a_line() {
        let cp = ContactPoint {
            u: 10.0,
            v: 20.0,
            columns: 5,
        };
        // Travel along (1, 0.5): the support line through (10, 20) has that
        // direction; the vertical through (14, 0) meets it at (14, 22).
        let got = cp
            .on_line_through((1.0, 0.5), (14.0, 0.0), (0.0, 1.0))
            .unwrap();
        assert!(
            (got.u - 14.0).abs() < 1e-4 && (got.v - 22.0).abs() < 1e-4,
            "{got:?}"
        );
        // A line along the support line itself meets it nowhere.
        assert!(cp
            .on_line_through((1.0, 0.5), (14.0, 0.0), (2.0, 1.0))
            .is_none());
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
