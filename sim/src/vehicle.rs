//! Vehicles: their dimensions, axles, tires and the boxes they are made of.
//!
//! Local frame: origin at the centre of the vehicle's footprint on the road,
//! x forward, y to the left, z up. Axles are given by their distance from
//! the front bumper. The tire's *outer face* lies at |y| = `outer_half_track`;
//! the ground-truth contact point is `(x_axle, ±outer_half_track, 0)`.
//!
//! | kind | L × W × H (m) | axles from the front (m) | tire radius × width (m) |
//! |---|---|---|---|
//! | dump truck (thesis §4.2.5) | 7.63 × 2.92 × 2.76 | 1.25, 5.05, 6.40 | 0.52 × 0.32 (front), 0.52 × 0.50 (tandem duals, one tire each) |
//! | box truck | 7.20 × 2.50 × 3.40 | 1.20, 5.60 | 0.45 × 0.28, 0.45 × 0.45 |
//! | car | 4.50 × 1.80 × 1.45 | 0.85, 3.55 | 0.31 × 0.20 |
//!
//! Outer tire faces are at |y| = 1.38 m (dump truck), 1.20 m (box truck) and
//! 0.88 m (car).

use deckwatch_proto::{Side, VehicleClass};

use crate::math::{v3, Vec3};

/// Which of a vehicle's colours a part takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Paint {
    /// Cab (or car body).
    Primary,
    /// Dump container or cargo box.
    Secondary,
    /// Chassis, bumpers.
    Chassis,
    /// Windows.
    Glass,
}

/// An axis-aligned box in the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Part {
    pub min: Vec3,
    pub max: Vec3,
    pub paint: Paint,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axle {
    pub from_front: f64,
    pub tire_radius: f64,
    pub tire_width: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    pub class: VehicleClass,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub outer_half_track: f64,
    pub axles: Vec<Axle>,
    pub parts: Vec<Part>,
}

/// A box from distances behind the front bumper `d0..d1`, half-width `hy`
/// and heights `z0..z1`.
fn part(length: f64, d0: f64, d1: f64, hy: f64, z0: f64, z1: f64, paint: Paint) -> Part {
    let front = length / 2.0;
    Part {
        min: v3(front - d1, -hy, z0),
        max: v3(front - d0, hy, z1),
        paint,
    }
}

impl VehicleSpec {
    pub fn for_class(class: VehicleClass) -> Self {
        match class {
            VehicleClass::DumpTruck => Self::dump_truck(),
            VehicleClass::BoxTruck => Self::box_truck(),
            VehicleClass::Car => Self::car(),
        }
    }

    /// The thesis's tri-axle dump truck.
    pub fn dump_truck() -> Self {
        let l = 7.63;
        let axle = |d, w| Axle {
            from_front: d,
            tire_radius: 0.52,
            tire_width: w,
        };
        Self {
            class: VehicleClass::DumpTruck,
            length: l,
            width: 2.92,
            height: 2.76,
            outer_half_track: 1.38,
            axles: vec![axle(1.25, 0.32), axle(5.05, 0.50), axle(6.40, 0.50)],
            parts: vec![
                part(l, 0.0, 0.3, 1.25, 0.45, 0.85, Paint::Chassis),
                part(l, 0.3, 7.5, 1.0, 0.55, 1.05, Paint::Chassis),
                part(l, 0.15, 2.35, 1.25, 1.1, 2.6, Paint::Primary),
                part(l, 0.11, 0.16, 1.1, 1.85, 2.5, Paint::Glass),
                part(l, 2.55, 7.63, 1.46, 1.15, 2.76, Paint::Secondary),
            ],
        }
    }

    pub fn box_truck() -> Self {
        let l = 7.2;
        let axle = |d, w| Axle {
            from_front: d,
            tire_radius: 0.45,
            tire_width: w,
        };
        Self {
            class: VehicleClass::BoxTruck,
            length: l,
            width: 2.5,
            height: 3.4,
            outer_half_track: 1.2,
            axles: vec![axle(1.2, 0.28), axle(5.6, 0.45)],
            parts: vec![
                part(l, 0.0, 0.25, 1.2, 0.4, 0.8, Paint::Chassis),
                part(l, 0.25, 7.0, 0.9, 0.5, 0.95, Paint::Chassis),
                part(l, 0.1, 2.1, 1.2, 1.0, 2.7, Paint::Primary),
                part(l, 0.06, 0.11, 1.05, 1.8, 2.45, Paint::Glass),
                part(l, 2.3, 7.2, 1.25, 1.0, 3.4, Paint::Secondary),
            ],
        }
    }

    pub fn car() -> Self {
        let l = 4.5;
        let axle = |d| Axle {
            from_front: d,
            tire_radius: 0.31,
            tire_width: 0.2,
        };
        Self {
            class: VehicleClass::Car,
            length: l,
            width: 1.8,
            height: 1.45,
            outer_half_track: 0.88,
            axles: vec![axle(0.85), axle(3.55)],
            parts: vec![
                // The body stands 2 cm inside the tires' outer faces, as a
                // wheel arch does, so the tires show from the side.
                part(l, 0.0, 4.5, 0.86, 0.28, 0.85, Paint::Primary),
                part(l, 1.3, 3.5, 0.76, 0.85, 1.38, Paint::Glass),
                part(l, 1.4, 3.4, 0.78, 1.38, 1.45, Paint::Primary),
            ],
        }
    }

    /// Default colours of a class: (primary, secondary, chassis, glass).
    pub fn default_paint(&self) -> [[f32; 3]; 4] {
        let chassis = [38.0, 38.0, 40.0];
        let glass = [36.0, 48.0, 62.0];
        match self.class {
            VehicleClass::DumpTruck => [[214.0, 168.0, 32.0], [178.0, 64.0, 38.0], chassis, glass],
            VehicleClass::BoxTruck => {
                [[225.0, 225.0, 220.0], [200.0, 200.0, 196.0], chassis, glass]
            }
            VehicleClass::Car => [[40.0, 70.0, 150.0], [40.0, 70.0, 150.0], chassis, glass],
        }
    }

    /// Local centre of tire `(axle, left)`.
    pub fn tire_centre(&self, axle: usize, left: bool) -> Vec3 {
        let a = &self.axles[axle];
        let y = self.outer_half_track - a.tire_width / 2.0;
        v3(
            self.length / 2.0 - a.from_front,
            if left { y } else { -y },
            a.tire_radius,
        )
    }
}

/// Where a vehicle is at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehiclePose {
    /// Footprint centre on the deck (Z = 0).
    pub x: f64,
    pub y: f64,
    /// Direction of the local +x axis, radians from +X towards +Y.
    pub heading: f64,
    /// Distance rolled since the start (turns the tires).
    pub rolled: f64,
}

impl VehiclePose {
    /// Local point to world.
    pub fn to_world(&self, p: Vec3) -> Vec3 {
        let (s, c) = self.heading.sin_cos();
        v3(self.x + p.x * c - p.y * s, self.y + p.x * s + p.y * c, p.z)
    }

    /// The deck side (N = +Y) of the vehicle's left (`true`) or right tires.
    pub fn side_of(&self, left: bool) -> Side {
        if left == (self.heading.cos() >= 0.0) {
            Side::N
        } else {
            Side::S
        }
    }
}

/// One tire's ground-truth contact point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub axle: u32,
    pub side: Side,
    pub point: Vec3,
}

/// Outer-edge contact points of every tire (thesis §4.2.6), front axle first.
pub fn contact_points(spec: &VehicleSpec, pose: &VehiclePose) -> Vec<Contact> {
    let mut out = Vec::with_capacity(spec.axles.len() * 2);
    for (i, a) in spec.axles.iter().enumerate() {
        let x = spec.length / 2.0 - a.from_front;
        for left in [true, false] {
            let y = if left {
                spec.outer_half_track
            } else {
                -spec.outer_half_track
            };
            out.push(Contact {
                axle: i as u32,
                side: pose.side_of(left),
                point: pose.to_world(v3(x, y, 0.0)),
            });
        }
    }
    out.sort_by_key(|c| (c.axle, c.side));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dump_truck_matches_the_thesis() {
        let s = VehicleSpec::dump_truck();
        assert_eq!((s.length, s.width, s.height), (7.63, 2.92, 2.76));
        for p in &s.parts {
            assert!(p.min.x >= -s.length / 2.0 - 1e-9 && p.max.x <= s.length / 2.0 + 1e-9);
            assert!(p.max.y <= s.width / 2.0 + 1e-9 && p.max.z <= s.height + 1e-9);
        }
        assert_eq!(s.axles.len(), 3);
    }

    #[test]
    fn contact_sides_follow_the_deck_not_the_driver() {
        let s = VehicleSpec::dump_truck();
        let east = VehiclePose {
            x: 50.0,
            y: 0.0,
            heading: 0.0,
            rolled: 0.0,
        };
        let west = VehiclePose {
            heading: std::f64::consts::PI,
            ..east
        };
        for pose in [east, west] {
            let c = contact_points(&s, &pose);
            assert_eq!(c.len(), 6);
            for t in &c {
                assert_eq!(t.side == Side::N, t.point.y > 0.0);
                assert!((t.point.y.abs() - 1.38).abs() < 1e-9);
            }
            // The front axle is ahead in the direction of travel.
            let front = c[0].point.x;
            let rear = c[4].point.x;
            assert!((front - rear) * pose.heading.cos() > 0.0);
        }
    }
}
