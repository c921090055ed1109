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
//! - [`config`]: the aggregator's TOML; [`daemon`]: `run` — Zenoh in,
//!   aligned, merged, passages appended to `tires.csv` and `passages.csv`.
//!
//! Still to come: smoothing of completed passages (RTS), the fused Zenoh
//! outputs, the thesis's 12-column and Parquet outputs, the score plot.

pub mod align;
pub mod config;
pub mod daemon;
pub mod merge;
pub mod score;
