//! `deckwatch-sim`: the virtual test bridge of thesis §4.2, rebuilt in Rust.
//!
//! It renders what the 16 shoulder cameras see of scripted traffic
//! (thesis Table 5.1 and TOML scenarios) in software, writes the frames as
//! recorded streams in the same format a field node records, and writes the
//! exact ground truth of every tire's contact point — on the deck and in
//! every camera's pixels. On request it writes randomised training images
//! with exact YOLO segmentation labels. Everything is seeded: the same
//! inputs give byte-identical outputs.
//!
//! # Layout
//!
//! - [`bridge`]: deck, markings, landmarks, the camera layout.
//! - [`vehicle`]: vehicle kinds, axles, tire contact points.
//! - [`scenario`]: Table 5.1 presets, scenario files, closed-form kinematics.
//! - [`camera`]: pinhole + distortion model, poses, wind sway.
//! - [`scene`]: the rig (per-camera timing, sway, clocks), ground truth,
//!   camera configs.
//! - [`mesh`]: triangles and shadow casters of the scene, object ids.
//! - [`render`]: the software renderer (ground, shadows, geometry, sensor).
//! - [`record`]: render jobs → recorded streams + truth.
//! - [`labels`]: randomised training data with YOLO polygon labels.
//! - [`math`], [`rng`]: small vector maths; seeded, domain-separated randomness.

pub mod bridge;
pub mod camera;
pub mod labels;
pub mod math;
pub mod mesh;
pub mod record;
pub mod render;
pub mod rng;
pub mod scenario;
pub mod scene;
pub mod vehicle;
