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
//!   covariances; completed passages and their summaries.
//! - [`smooth`]: Rauch–Tung–Striebel smoothing of each completed passage's
//!   tire series (outliers left out, short gaps bridged, velocities).
//! - [`score`]: a fused output against ground truth — per-frame maximum
//!   tire error (thesis Fig. 5.9), percentiles, RMS, coverage, identity
//!   switches; [`plot`]: that score as a PNG.
//! - [`parquet`]: the fused long table as Parquet.
//!
//! - [`config`]: the aggregator's TOML; [`daemon`]: `run` — Zenoh in,
//!   aligned, merged, smoothed; written (`tires.csv`, `passages.csv`,
//!   `passages.jsonl`, per passage Parquet and the thesis's 12 columns)
//!   and published (`fused/tires`, `fused/vehicles`).

pub mod align;
pub mod config;
pub mod daemon;
pub mod merge;
pub mod parquet;
pub mod plot;
pub mod score;
pub mod smooth;
