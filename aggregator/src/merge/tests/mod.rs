//! The merge against scripted trucks seen by scripted cameras.

mod binding;
pub(crate) mod kit;
mod passages;
