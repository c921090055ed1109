//! The hub of a tire: the bright disc at the middle of its outer face.
//!
//! The contact rule ([`crate::tires::contact`]) finds the support line
//! sharply (the mask's bottom, snapped to the image's edge) but the point
//! along it softly: a tire's bottom is flat, so a tenth of a pixel across
//! the line moves the point pixels along it, and along the line is along
//! the road, where a camera looking down the bridge sees a pixel as
//! 10–20 cm at 20–30 m. The hub is a blob of many pixels whose centroid
//! is the axle's image to a fraction of a pixel (the centroid of an
//! ellipse is the image of its disc's centre, up to perspective's
//! millimetres), and the contact point is where the image of the vertical
//! through the axle meets the support line.
//!
//! The hub is told from the rubber by brightness alone: the mask's pixels
//! a little inside its outline (the model's outline is soft) split at the
//! midpoint between the rubber's grey (their 25th percentile) and the
//! hub's (their 95th); a tire without that contrast, or whose bright part
//! is not a compact blob, has no hub here. Only a little: a camera looking
//! along the bridge sees the outer face foreshortened, the hub close to
//! its rim on one side, and an inset of 10 % of the tire's height cut the
//! hub there and pulled the centroid up to 2 px off on exact masks.

use crate::detect::yolo::{Mask, Rgb};

/// How the hub is found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HubParams {
    /// Only mask pixels at least this share of the tire's height (the
    /// rows its mask covers) inside its outline count, rounded to whole
    /// pixels (none for a tire under 10 px).
    pub inset: f32,
    /// The hub is at least this many grey levels brighter than the rubber.
    pub min_contrast: f32,
    /// At least this many hub pixels.
    pub min_pixels: usize,
    /// The hub's pixels spread (standard deviation, each axis) at most
    /// this share of the tire's height: a disc of 0.6 of the tire's
    /// radius spreads 0.15.
    pub max_spread: f32,
    /// The hub's centroid lies within this share of the tire's height of
    /// its middle row (the axle is half-way up; a hub partly hidden, or a
    /// bright blob that is not the hub, is not).
    pub max_off_centre: f32,
}

impl Default for HubParams {
    fn default() -> Self {
        Self {
            inset: 0.05,
            min_contrast: 20.0,
            min_pixels: 8,
            max_spread: 0.22,
            max_off_centre: 0.15,
        }
    }
}

/// The centroid of the tire's hub (edge coordinates: pixel `i` covers
/// `[i, i + 1)`), from its mask and the frame; `None` when no hub is found.
pub fn hub_centre(mask: &Mask, img: &Rgb<'_>, p: &HubParams) -> Option<(f32, f32)> {
    let r = &mask.region;
    if mask.prob.len() != r.width * r.height
        || r.x + r.width > img.width
        || r.y + r.height > img.height
    {
        return None;
    }
    let inside = |c: i64, row: i64| {
        c >= 0
            && row >= 0
            && (c as usize) < r.width
            && (row as usize) < r.height
            && mask.prob[row as usize * r.width + c as usize] >= 0.5
    };
    // The tire's height: the rows its mask covers.
    let rows: Vec<usize> = (0..r.height)
        .filter(|&row| (0..r.width).any(|c| mask.prob[row * r.width + c] >= 0.5))
        .collect();
    let (top, height) = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => ((r.y + a) as f32, (b - a + 1) as f32),
        _ => return None,
    };
    let e = (p.inset * height).round() as i64;
    let mut pixels = Vec::new();
    for row in 0..r.height as i64 {
        for c in 0..r.width as i64 {
            if inside(c, row)
                && (e == 0
                    || (inside(c - e, row)
                        && inside(c + e, row)
                        && inside(c, row - e)
                        && inside(c, row + e)))
            {
                let (x, y) = (r.x + c as usize, r.y + row as usize);
                pixels.push((x, y, img.grey(x, y)));
            }
        }
    }
    if pixels.len() < 2 * p.min_pixels {
        return None;
    }
    let mut greys: Vec<f32> = pixels.iter().map(|q| q.2).collect();
    greys.sort_by(f32::total_cmp);
    let at = |q: f32| greys[((greys.len() - 1) as f32 * q).round() as usize];
    let (rubber, bright) = (at(0.25), at(0.95));
    if bright - rubber < p.min_contrast {
        return None;
    }
    let split = 0.5 * (rubber + bright);
    let hub: Vec<(f32, f32)> = pixels
        .iter()
        .filter(|q| q.2 >= split)
        .map(|q| (q.0 as f32 + 0.5, q.1 as f32 + 0.5))
        .collect();
    if hub.len() < p.min_pixels {
        return None;
    }
    let n = hub.len() as f32;
    let (mx, my) = hub
        .iter()
        .fold((0.0, 0.0), |a, q| (a.0 + q.0 / n, a.1 + q.1 / n));
    let (vx, vy) = hub.iter().fold((0.0, 0.0), |a, q| {
        (a.0 + (q.0 - mx).powi(2) / n, a.1 + (q.1 - my).powi(2) / n)
    });
    let max = p.max_spread * height;
    // The axle is half-way up the tire.
    let up = (my - top) / height;
    (vx.sqrt() <= max && vy.sqrt() <= max && (0.5 - up).abs() <= p.max_off_centre)
        .then_some((mx, my))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detect::yolo::Region;

    /// A tire face: an ellipse of rubber with a two-tone hub of 0.6 of its
    /// size, on a road; its mask, optionally grown by `grow` pixels.
    fn face(cx: f32, cy: f32, a: f32, b: f32, grow: f32) -> (Vec<u8>, Mask, usize) {
        let w = 100;
        let h = 100;
        let region = Region {
            x: 10,
            y: 5,
            width: 80,
            height: 90,
        };
        let mut data = Vec::with_capacity(w * h * 3);
        let mut prob = vec![0.0; region.width * region.height];
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                let q = (px / a).powi(2) + (py / b).powi(2);
                let g = if q <= 0.36 {
                    // Eight sectors, alternately light and dark.
                    let s = ((py.atan2(px) + std::f32::consts::PI) / (std::f32::consts::PI / 4.0))
                        as usize;
                    if s.is_multiple_of(2) {
                        150
                    } else {
                        100
                    }
                } else if q <= 1.0 {
                    28
                } else {
                    52
                };
                data.extend([g, g, g]);
                let qg = (px / (a + grow)).powi(2) + (py / (b + grow)).powi(2);
                if qg <= 1.0
                    && (region.x..region.x + region.width).contains(&x)
                    && (region.y..region.y + region.height).contains(&y)
                {
                    prob[(y - region.y) * region.width + (x - region.x)] = 1.0;
                }
            }
        }
        (data, Mask { region, prob }, w)
    }

    #[test]
    fn finds_the_hub_centre_to_a_tenth_of_a_pixel_despite_a_grown_mask() {
        for &(cx, cy, a, b, grow) in &[
            (50.3, 48.7, 20.0, 30.0, 0.0),
            (49.6, 51.2, 12.0, 18.0, 2.0),
            (50.0, 50.0, 30.0, 40.0, 3.0),
        ] {
            let (data, mask, w) = face(cx, cy, a, b, grow);
            let img = Rgb::new(w, 100, &data).unwrap();
            let (hx, hy) = hub_centre(&mask, &img, &HubParams::default()).unwrap();
            assert!(
                (hx - cx).abs() < 0.1 && (hy - cy).abs() < 0.1,
                "face at ({cx}, {cy}) {a}×{b}, mask grown {grow}: hub at ({hx}, {hy})"
            );
        }
    }

    #[test]
    fn a_tire_without_a_bright_hub_has_none() {
        let (mut data, mask, w) = face(50.0, 50.0, 20.0, 30.0, 0.0);
        for v in data.iter_mut() {
            if *v > 60 {
                *v = 30;
            }
        }
        let img = Rgb::new(w, 100, &data).unwrap();
        assert_eq!(hub_centre(&mask, &img, &HubParams::default()), None);
    }
}
