//! The merge against scripted trucks seen by scripted cameras.

mod binding;
mod kit;
mod passages;
