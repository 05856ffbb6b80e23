//! The input scene: cameras (OpenCV intrinsics and world-to-camera pose), views (an image and
//! its optional priors), datasets, and their loaders and validation. `synthetic` builds the
//! built-in rooms with exact ground truth. This module owns reading inputs; it does not know
//! about planes, Gaussians or models beyond carrying the ground truth it was given.

pub mod camera;
pub mod colmap;
pub mod dataset;
pub mod import;
pub mod keyframes;
pub mod nerfstudio;
pub mod observed;
pub mod pose;
pub mod priors;
pub mod scannet;
pub mod synthetic;
pub mod threedmatch;
pub mod tum;

pub use camera::{Camera, Intrinsics};
pub use dataset::{Dataset, GroundTruth, Layout, View, MAX_PIXELS};
pub use observed::Observed;

use crate::io::IoError;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
}

pub(crate) fn invalid(path: &std::path::Path, problem: impl Into<String>) -> SceneError {
    SceneError::Invalid {
        path: path.display().to_string(),
        problem: problem.into(),
    }
}
