//! Contacts hidden by another tire of the same vehicle.
//!
//! From a camera beside the lane, a tandem's two tires line up and the
//! nearer one can hide the farther one's contact itself. The farther
//! mask's bottom is then the nearer tire's outline, not the road: the
//! point found there lies just above the nearer tire's mask and measures
//! nothing of the contact (errors of up to a metre along the road), so the
//! tire stage leaves such points out ([`contact_on_another`]).

use crate::image::Mask;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Region;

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
}
