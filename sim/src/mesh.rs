//! Turns the scene at one instant into flat-shaded triangles and shadow
//! casters, each tagged with the object id that the renderer writes into its
//! id buffer (the source of exact training masks).

use crate::bridge::{CURB_HEIGHT, CURB_WIDTH, DECK_HALF_WIDTH, ROAD_X_MAX, ROAD_X_MIN};
use crate::math::{v3, Vec3};
use crate::vehicle::{Paint, VehiclePose, VehicleSpec};

pub const ID_SKY: u16 = 0;
pub const ID_TERRAIN: u16 = 1;
pub const ID_ROAD: u16 = 2;
pub const ID_CURB: u16 = 3;

/// Object id of vehicle `v`'s body (its cab, boxes and glass).
pub fn vehicle_id(v: usize) -> u16 {
    (0x100 * (v + 1)) as u16
}

/// Object id of vehicle `v`'s tire on `axle`, left or right.
pub fn tire_id(v: usize, axle: usize, left: bool) -> u16 {
    vehicle_id(v) + 1 + (axle * 2 + usize::from(!left)) as u16
}

/// What an id names: `(vehicle, Some((axle, left)))` for a tire,
/// `(vehicle, None)` for a body, `None` for the static scene.
pub fn decode_id(id: u16) -> Option<(usize, Option<(usize, bool)>)> {
    if id < 0x100 {
        return None;
    }
    let v = usize::from(id / 0x100) - 1;
    let k = usize::from(id % 0x100);
    if k == 0 {
        Some((v, None))
    } else {
        Some((v, Some(((k - 1) / 2, (k - 1) % 2 == 0))))
    }
}

/// A triangle with its outward normal and albedo.
#[derive(Debug, Clone, Copy)]
pub struct Tri {
    pub p: [Vec3; 3],
    pub normal: Vec3,
    pub rgb: [f32; 3],
    pub id: u16,
}

/// A vehicle as the renderer sees it at one instant.
#[derive(Debug, Clone)]
pub struct VehicleInstance<'a> {
    pub spec: &'a VehicleSpec,
    pub pose: VehiclePose,
    /// Colours for [`Paint`] primary, secondary, chassis, glass.
    pub paint: [[f32; 3]; 4],
}

/// Facets of a tire's tread. The truth's contact point is under the axle
/// on a round tire; with 16 facets the rendered tire touched the road up to
/// 10 cm ahead of or behind it and stood up to 1 cm above it (a mean 3 mm:
/// 2–4 cm along the deck at 30–50 m from a camera 5 m up), and the contact
/// rule on the exact masks erred 6–8 px p95 within 10 m
/// (`node/tests/contact_truth.rs`). 64 leave ±2.5 cm and 0.6 mm.
pub const TIRE_SEGMENTS: usize = 64;
/// The tread's light and dark stripes around a tire, as before the facets
/// were refined (the models were trained on 16).
const TREAD_STRIPES: usize = 16;
const HUB_SECTORS: usize = 8;
const TREAD_RGB: [[f32; 3]; 2] = [[34.0, 34.0, 34.0], [24.0, 24.0, 25.0]];
const SIDEWALL_RGB: [f32; 3] = [40.0, 40.0, 41.0];
const HUB_RGB: [[f32; 3]; 2] = [[168.0, 168.0, 162.0], [112.0, 112.0, 108.0]];

#[allow(clippy::too_many_arguments)]
fn quad(
    out: &mut Vec<Tri>,
    a: Vec3,
    b: Vec3,
    c: Vec3,
    d: Vec3,
    normal: Vec3,
    rgb: [f32; 3],
    id: u16,
) {
    out.push(Tri {
        p: [a, b, c],
        normal,
        rgb,
        id,
    });
    out.push(Tri {
        p: [a, c, d],
        normal,
        rgb,
        id,
    });
}

/// The six faces of a box given by a corner function and its local axes.
fn box_faces(
    out: &mut Vec<Tri>,
    corner: impl Fn(usize) -> Vec3,
    axes: [Vec3; 3],
    rgb: [f32; 3],
    id: u16,
) {
    // Corner index bits: 1 = +x, 2 = +y, 4 = +z.
    let faces: [([usize; 4], Vec3); 6] = [
        ([0, 2, 6, 4], -axes[0]),
        ([1, 5, 7, 3], axes[0]),
        ([0, 4, 5, 1], -axes[1]),
        ([2, 3, 7, 6], axes[1]),
        ([0, 1, 3, 2], -axes[2]),
        ([4, 6, 7, 5], axes[2]),
    ];
    for (idx, n) in faces {
        quad(
            out,
            corner(idx[0]),
            corner(idx[1]),
            corner(idx[2]),
            corner(idx[3]),
            n,
            rgb,
            id,
        );
    }
}

/// Appends the triangles of one vehicle (index `v` in the scene).
pub fn vehicle_tris(out: &mut Vec<Tri>, v: usize, inst: &VehicleInstance<'_>) {
    let pose = &inst.pose;
    let (s, c) = pose.heading.sin_cos();
    let axes = [v3(c, s, 0.0), v3(-s, c, 0.0), v3(0.0, 0.0, 1.0)];
    for part in &inst.spec.parts {
        let rgb = inst.paint[match part.paint {
            Paint::Primary => 0,
            Paint::Secondary => 1,
            Paint::Chassis => 2,
            Paint::Glass => 3,
        }];
        let corner = |i: usize| {
            pose.to_world(v3(
                if i & 1 != 0 { part.max.x } else { part.min.x },
                if i & 2 != 0 { part.max.y } else { part.min.y },
                if i & 4 != 0 { part.max.z } else { part.min.z },
            ))
        };
        box_faces(out, corner, axes, rgb, vehicle_id(v));
    }
    for axle in 0..inst.spec.axles.len() {
        for left in [true, false] {
            tire_tris(out, v, inst, axle, left, axes);
        }
    }
}

/// A tire: a 16-sided prism about the local y axis with alternating tread
/// blocks, dark sidewalls and, on the outer face, a two-tone hub whose
/// sectors turn with the distance rolled (angle = rolled / radius).
fn tire_tris(
    out: &mut Vec<Tri>,
    v: usize,
    inst: &VehicleInstance<'_>,
    axle: usize,
    left: bool,
    axes: [Vec3; 3],
) {
    let spec = inst.spec;
    let a = &spec.axles[axle];
    let r = a.tire_radius;
    let centre = spec.tire_centre(axle, left);
    let hw = a.tire_width / 2.0;
    let (y_out, y_in) = if left {
        (centre.y + hw, centre.y - hw)
    } else {
        (centre.y - hw, centre.y + hw)
    };
    let out_sign = if left { 1.0 } else { -1.0 };
    let phi = -inst.pose.rolled / r;
    let id = tire_id(v, axle, left);
    let pose = &inst.pose;
    let rim = |k: usize, y: f64, radius: f64| {
        let ang = phi + std::f64::consts::TAU * k as f64 / TIRE_SEGMENTS as f64;
        pose.to_world(v3(
            centre.x + radius * ang.cos(),
            y,
            centre.z + radius * ang.sin(),
        ))
    };
    let world_dir = |d: Vec3| axes[0] * d.x + axes[1] * d.y + axes[2] * d.z;
    for k in 0..TIRE_SEGMENTS {
        let ang = phi + std::f64::consts::TAU * (k as f64 + 0.5) / TIRE_SEGMENTS as f64;
        let n = world_dir(v3(ang.cos(), 0.0, ang.sin()));
        let k1 = (k + 1) % TIRE_SEGMENTS;
        quad(
            out,
            rim(k, y_out, r),
            rim(k1, y_out, r),
            rim(k1, y_in, r),
            rim(k, y_in, r),
            n,
            TREAD_RGB[(k * TREAD_STRIPES / TIRE_SEGMENTS) % 2],
            id,
        );
    }
    let c_out = pose.to_world(v3(centre.x, y_out, centre.z));
    let c_in = pose.to_world(v3(centre.x, y_in, centre.z));
    let n_out = world_dir(v3(0.0, out_sign, 0.0));
    for k in 0..TIRE_SEGMENTS {
        let k1 = (k + 1) % TIRE_SEGMENTS;
        for (cc, y, n) in [(c_out, y_out, n_out), (c_in, y_in, -n_out)] {
            out.push(Tri {
                p: [cc, rim(k, y, r), rim(k1, y, r)],
                normal: n,
                rgb: SIDEWALL_RGB,
                id,
            });
        }
    }
    // The hub stands 5 mm proud of the outer sidewall so it wins the depth test.
    let y_hub = y_out + out_sign * 0.005;
    let c_hub = pose.to_world(v3(centre.x, y_hub, centre.z));
    let step = TIRE_SEGMENTS / HUB_SECTORS;
    for s in 0..HUB_SECTORS {
        out.push(Tri {
            p: [
                c_hub,
                rim(s * step, y_hub, 0.6 * r),
                rim((s + 1) * step % TIRE_SEGMENTS, y_hub, 0.6 * r),
            ],
            normal: n_out,
            rgb: HUB_RGB[s % 2],
            id,
        });
    }
}

/// The two curbs as boxes along the whole road.
pub fn curb_tris(out: &mut Vec<Tri>) {
    let axes = [v3(1.0, 0.0, 0.0), v3(0.0, 1.0, 0.0), v3(0.0, 0.0, 1.0)];
    for sign in [1.0, -1.0] {
        let (y0, y1) = if sign > 0.0 {
            (DECK_HALF_WIDTH, DECK_HALF_WIDTH + CURB_WIDTH)
        } else {
            (-DECK_HALF_WIDTH - CURB_WIDTH, -DECK_HALF_WIDTH)
        };
        let corner = |i: usize| {
            v3(
                if i & 1 != 0 { ROAD_X_MAX } else { ROAD_X_MIN },
                if i & 2 != 0 { y1 } else { y0 },
                if i & 4 != 0 { CURB_HEIGHT } else { 0.0 },
            )
        };
        box_faces(out, corner, axes, crate::bridge::CURB_RGB, ID_CURB);
    }
}

/// The points of each shadow caster: one set per box or tire, whose convex
/// hull projected along the light is its shadow.
pub fn shadow_casters(out: &mut Vec<Vec<Vec3>>, tris: &[Tri]) {
    // Triangles of one caster are contiguous and share an id; boxes of one
    // body share an id too, so split whenever the id changes or a box ends
    // (12 triangles). Tires are one caster each.
    out.clear();
    let mut i = 0;
    while i < tris.len() {
        let id = tris[i].id;
        let is_tire = decode_id(id).is_some_and(|(_, t)| t.is_some());
        let mut j = i + 1;
        while j < tris.len() && tris[j].id == id && (is_tire || j - i < 12) {
            j += 1;
        }
        out.push(tris[i..j].iter().flat_map(|t| t.p).collect());
        i = j;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip() {
        assert_eq!(decode_id(vehicle_id(0)), Some((0, None)));
        assert_eq!(decode_id(tire_id(2, 1, false)), Some((2, Some((1, false)))));
        assert_eq!(decode_id(tire_id(0, 2, true)), Some((0, Some((2, true)))));
        assert_eq!(decode_id(ID_ROAD), None);
    }
}
