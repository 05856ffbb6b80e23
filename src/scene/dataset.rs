//! Views and datasets: what every later stage reads. Loading from disk dispatches to the
//! format loaders, then reads priors and ground truth and validates sizes.

use std::path::PathBuf;

use image::RgbImage;

use super::Camera;
use crate::model::mesh::PlaneMesh;
use crate::model::StructuredModel;

/// One input photo with its camera and the optional priors matched to it by file stem.
#[derive(Clone, Debug)]
pub struct View {
    /// File stem of the image, used to match priors and name outputs.
    pub name: String,
    pub image_path: Option<PathBuf>,
    pub camera: Camera,
    pub image: RgbImage,
    /// Depth prior in metres, row-major, 0 where unknown.
    pub depth: Option<Vec<f32>>,
    /// Normal prior in the camera frame (OpenCV axes), unit length, zero where unknown.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Instance labels of a SAM-like segmenter, 0 where unlabelled.
    pub mask: Option<Vec<u16>>,
}

/// Exact geometry of a synthetic scene, or whatever `gt/` holds for a real one.
#[derive(Clone, Debug)]
pub struct GroundTruth {
    pub model: StructuredModel,
    pub mesh: Option<PlaneMesh>,
    /// Per view (same order as `Dataset::views`), the model plane id per pixel, -1 for none.
    pub plane_ids: Vec<Option<Vec<i32>>>,
}

#[derive(Clone, Debug)]
pub struct Dataset {
    pub name: String,
    /// The folder it was read from; None for a dataset generated in memory.
    pub root: Option<PathBuf>,
    pub views: Vec<View>,
    pub gt: Option<GroundTruth>,
}
