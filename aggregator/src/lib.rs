//! `deckwatch-aggregator`: where the cameras along the bridge are merged
//! into per-vehicle tire histories.
//!
//! # Layout
//!
//! - [`align`]: event-time alignment of the cameras' message streams by
//!   per-camera watermarks, so that the output does not depend on the
//!   nodes' pace.
//! - [`score`]: a fused output against ground truth — per-frame maximum
//!   tire error (thesis Fig. 5.9), percentiles, RMS, coverage, identity
//!   switches.
//!
//! Association of camera tracks into vehicles, fusion, smoothing, the
//! outputs, scoring and the daemon are built on top of these.

pub mod align;
pub mod score;
