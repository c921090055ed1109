//! `deckwatch-aggregator`: where the cameras along the bridge are merged
//! into per-vehicle tire histories.
//!
//! # Layout
//!
//! - [`align`]: event-time alignment of the cameras' message streams by
//!   per-camera watermarks, so that the output does not depend on the
//!   nodes' pace.
//!
//! Association of camera tracks into vehicles, fusion, smoothing, the
//! outputs, scoring and the daemon are built on top of these.

pub mod align;
