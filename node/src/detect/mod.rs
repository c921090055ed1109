//! Phases 2–3, the model side: YOLOv8 inference through ONNX Runtime.
//!
//! - [`yolo`]: pure functions around a YOLOv8 model — the output layout as
//!   data ([`yolo::Layout`], checked against the model at load),
//!   letterboxing into a reused buffer, decoding, non-maximum suppression
//!   and mask decoding inside each box.
//! - [`onnx`]: the ONNX Runtime shell — loading `libonnxruntime.so` from a
//!   configured path, sessions, running a model on an image.
//!
//! Errors name the library or model file and what is wrong with it; a
//! missing or unsuitable library or model is an error, never a panic.

pub mod onnx;
pub mod yolo;

use std::path::PathBuf;

/// An error of the detection stage.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The ONNX Runtime library could not be loaded or initialised.
    #[error("ONNX Runtime library {path}: {message}")]
    Runtime { path: PathBuf, message: String },
    /// A model file is missing, unreadable or not what it should be.
    #[error("model {path}: {message}")]
    Model { path: PathBuf, message: String },
    /// Running a model failed.
    #[error("inference with {path}: {message}")]
    Inference { path: PathBuf, message: String },
    /// An input image does not fit.
    #[error("image: {0}")]
    Image(String),
}
