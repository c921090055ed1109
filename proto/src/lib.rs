//! deckwatch's contracts between programs: the files a camera node, the
//! simulator and the aggregator read and write.
//!
//! Every format carries a `format` name and a `version` string
//! `"MAJOR.MINOR"`. A reader accepts any minor version of the major version it
//! knows and rejects other majors with [`ProtoError::Version`]. Every error
//! names the file (and, where there is one, the line and the field) it is
//! about, so a field engineer can fix the file without reading code.
//!
//! # Conventions used everywhere
//!
//! - **World (FE) frame**: metres; X along the bridge from the west entrance
//!   (east positive), Y across it from mid-width (north positive), Z up from
//!   the deck surface. Right-handed.
//! - **Pixels**: OpenCV's convention: `u` to the right, `v` down, the centre of
//!   the top-left pixel is `(0, 0)`, so an image of width `W` spans
//!   `u ∈ [-0.5, W - 0.5]`.
//! - **Camera frame**: OpenCV's: x right, y down, z forward (the optical axis).
//! - **Time**: GPS-disciplined UTC in integer nanoseconds since the Unix epoch;
//!   a camera's own capture clock in integer nanoseconds of its own epoch.
//!   A frame's time is when its first row was exposed; with a rolling
//!   shutter each later row was exposed one line period after the one
//!   before ([`camera::Sensor`]), and each tire point carries its row's
//!   time.
//!
//! # Layout
//!
//! - [`camera`]: the camera config (TOML): intrinsics, distortion, nominal
//!   pose, landmarks; and its validation.
//! - [`config`]: what the programs' config files share (errors naming
//!   the file and key, one-line TOML errors, ids).
//! - [`stream`]: the recorded-stream directory: manifest, H.264 Annex-B
//!   video, `rpicam-vid`-style timestamp file, per-frame index.
//! - [`message`]: the wire messages (JSON) and their Zenoh key expressions.
//! - [`truth`]: ground truth of tire contact points: the long table, the
//!   thesis's 12-column table, and the per-camera pixel table.
//! - [`fused`]: the aggregator's fused tire points (long table).
//! - `transport` (feature `zenoh`): the Zenoh link of a config as a Zenoh
//!   config.
//! - `service` (feature `zenoh`): what both daemons do as system services:
//!   stop on SIGTERM or SIGINT, tell systemd how they are.
//! - [`version`]: format versions.
//! - [`error`]: the error type, which names the file, line and field.

/// The text names of a plain enum: `ALL` (every variant, in order),
/// `as_str`, `Display` and a `FromStr` whose error names the `noun` and
/// every accepted name: `text_enum!(Side, "side", { N => "N", S => "S" });`.
#[macro_export]
macro_rules! text_enum {
    ($ty:ident, $noun:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            pub const ALL: [$ty; [$($name),+].len()] = [$(Self::$variant),+];

            pub fn as_str(self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)+
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                Self::ALL.into_iter().find(|x| x.as_str() == s).ok_or_else(|| {
                    format!(
                        concat!("unknown ", $noun, " \"{}\" ({})"),
                        s,
                        [$($name),+].join(", ")
                    )
                })
            }
        }
    };
}

pub mod camera;
pub mod config;
pub mod error;
pub mod fused;
pub mod message;
#[cfg(feature = "zenoh")]
pub mod service;
pub mod stream;
#[cfg(feature = "zenoh")]
pub mod transport;
pub mod truth;
pub mod version;

mod csvio;

pub use camera::{CameraConfig, Distortion, FirstRow, Intrinsics, Landmark, Pose, Sensor, Shutter};
pub use error::ProtoError;
pub use stream::{ClockSource, IndexRecord, StreamManifest, SyncState};
pub use truth::{Axle12, PixelTruthRecord, Side, TruthRecord, VehicleClass};
pub use version::Version;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_names_round_trip_and_an_unknown_one_lists_the_known() {
        for c in VehicleClass::ALL {
            assert_eq!(c.to_string().parse::<VehicleClass>(), Ok(c));
        }
        for s in SyncState::ALL {
            assert_eq!(s.as_str().parse::<SyncState>(), Ok(s));
        }
        assert_eq!(Side::ALL, [Side::N, Side::S]);
        assert_eq!(
            "E".parse::<Side>(),
            Err("unknown side \"E\" (N, S)".to_string())
        );
        assert_eq!(
            "van".parse::<VehicleClass>(),
            Err("unknown vehicle class \"van\" (dump_truck, box_truck, car)".to_string())
        );
    }
}
