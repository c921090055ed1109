//! Phase 2, the tracking side: vehicles followed from frame to frame.
//!
//! - [`deepsort`]: Deep SORT's core — track life cycle, the matching
//!   cascade, the IoU match — and its one entry, [`deepsort::DeepSort`].
//! - [`params`]: its settings, the config's `[track]` section.
//! - [`matching`]: cost matrices and their optimal assignment.
//! - [`kalman`]: the constant-velocity Kalman filter on
//!   `(x, y, aspect, height)`, with the χ² gates.
//! - [`appearance`]: the appearance plug ([`appearance::Embedder`]) and the
//!   built-in colour-histogram descriptor that needs no model.
//!
//! This tracker's additions to the paper, each a file beside the core and
//! each turned off by its setting:
//!
//! - [`reconcile`]: detections dropped before association (boxes around
//!   two tracked vehicles, pieces of one, duplicates);
//! - [`pieces`]: a box joining a confirmed track's and a tentative one's
//!   goes to the confirmed one;
//! - [`recovery`]: a track lost after `max_age` kept for a new one to take
//!   its id over.

pub mod appearance;
pub mod deepsort;
pub mod kalman;
pub mod matching;
pub mod params;
pub mod pieces;
pub mod reconcile;
pub mod recovery;
#[cfg(test)]
mod testing;
