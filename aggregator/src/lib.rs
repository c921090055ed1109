//! `deckwatch-aggregator`: where the cameras along the bridge are merged
//! into per-vehicle tire histories.
//!
//! # Layout
//!
//! - [`align`]: event-time alignment of the cameras' message streams by
//!   per-camera watermarks, so that the output does not depend on the
//!   nodes' pace.
//! - [`merge`]: camera tracks bound into vehicles, tires into slots of a
//!   rigid vehicle, observations fused on a time grid by their
//!   covariances; completed passages.
//! - [`score`]: a fused output against ground truth — per-frame maximum
//!   tire error (thesis Fig. 5.9), percentiles, RMS, coverage, identity
//!   switches.
//!
//! Smoothing, the outputs, the daemon and the end-to-end demo are built on
//! top of these.

pub mod align;
pub mod merge;
pub mod score;
