//! `deckwatch-node`: what runs on each camera node, as a library, and the
//! daemon around it (the `deckwatch-node` binary is a thin `main`).
//!
//! # Layout
//!
//! - [`frame`] and [`image`]: the types every stage shares — the frame
//!   with its GPS stamp, pixel views, boxes, regions, masks.
//! - [`deck`]: phase 1 of the thesis's pipeline (§4.1.1, §4.1.4): tracking
//!   the fixed landmarks with pyramidal Lucas–Kanade optical flow and
//!   solving, every frame, the homography from pixels to deck (FE)
//!   coordinates, with its uncertainty and a quality state.
//! - [`detect`]: YOLOv8 models through ONNX Runtime (loaded at run time
//!   from a configured `libonnxruntime.so`): letterboxing, decoding, NMS,
//!   masks.
//! - [`track`]: Deep SORT vehicle tracking.
//! - [`tires`]: the tire stage — a vehicle's crop to its tires' contact
//!   points on the deck, tracked within the vehicle.
//! - [`motion`]: whether anything moves on the deck (sway compensated), so
//!   that an empty deck costs little.
//! - [`pipeline`]: one frame in, one `tires` message out — the phases
//!   composed, state in a struct, no I/O.
//! - The daemon's shells: [`config`] (the node's TOML), [`capture`]
//!   (replay, V4L2, the frame queue), [`clock`] (gpsd and the GPS clock
//!   model), [`publish`] (Zenoh), [`daemon`] (`run` and `record`),
//!   [`logging`].

pub mod capture;
pub mod clock;
pub mod config;
pub mod daemon;
pub mod deck;
pub mod detect;
pub mod frame;
pub mod image;
pub mod logging;
pub mod motion;
pub mod pipeline;
pub mod publish;
pub mod record;
pub mod spool;
pub mod tires;
pub mod track;
