//! Phase 2, the tracking side: vehicles followed from frame to frame.
//!
//! - [`kalman`]: Deep SORT's constant-velocity Kalman filter on
//!   `(x, y, aspect, height)`, with the χ² gate.
//! - [`appearance`]: the appearance plug ([`appearance::Embedder`]) and the
//!   built-in colour-histogram descriptor that needs no model.
//! - [`deepsort`]: the matching cascade, IoU matching and track life cycle.

pub mod appearance;
pub mod deepsort;
pub mod kalman;
