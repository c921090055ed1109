//! `deckwatch-node`: what runs on each camera node, as a library.
//!
//! # Layout
//!
//! - [`deck`]: phase 1 of the thesis's pipeline (§4.1.1, §4.1.4): tracking
//!   the fixed landmarks with pyramidal Lucas–Kanade optical flow and
//!   solving, every frame, the homography from pixels to deck (FE)
//!   coordinates, with its uncertainty and a quality state.
//! - [`detect`]: YOLOv8 models through ONNX Runtime (loaded at run time
//!   from a configured `libonnxruntime.so`): letterboxing, decoding, NMS,
//!   masks.
//! - [`track`]: Deep SORT vehicle tracking.
//! - [`tires`]: tire contact points from the tire masks.
//! - [`pipeline`]: one frame in, one `tires` message out — the phases
//!   composed, state in a struct, no I/O.

pub mod deck;
pub mod detect;
pub mod pipeline;
pub mod tires;
pub mod track;
