//! Stage 3: from a confirmed vehicle's crop to its tires on the deck.
//!
//! - [`stage`]: the tire stage itself ([`stage::TireStage`]) and its
//!   settings, the `[tires]` section.
//! - [`contact`]: the contact point of a tire mask with the road (the
//!   support point of the mask across the travel direction, sub-pixel,
//!   snapped to the image's tire–road edge).
//! - [`hidden`]: contacts hidden by another tire of the same vehicle.
//! - [`side`]: which of a vehicle's tires face the camera (the far side's
//!   are left out).
//! - [`track`]: tires tracked within their vehicle and numbered front to
//!   rear.

pub mod contact;
pub mod hidden;
pub mod side;
pub mod stage;
pub mod track;
