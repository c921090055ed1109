//! Phase 3, the geometry side: from a tire's mask to its contact point.
//!
//! - [`contact`]: the contact point of a tire mask with the road (the
//!   support point of the mask across the travel direction, sub-pixel).
//! - [`hub`]: the bright hub at the middle of a tire's outer face, whose
//!   centre places the contact point along the road.
//! - [`silhouette`]: a tire drawn standing on the deck through the
//!   camera's projection, and what the contact rule finds on it (its
//!   error at grazing views).
//! - [`side`]: which of a vehicle's tires face the camera (the far side's
//!   are left out).
//! - [`hidden`]: tires partly hidden behind another of the same vehicle
//!   (their masks are cut where the road meets them; the pipeline can
//!   widen their σ).

pub mod contact;
pub mod hidden;
pub mod hub;
pub mod side;
pub mod silhouette;
