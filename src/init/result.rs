//! `InitResult`, the hand-off from initialization to training and assembly, and its
//! DESIGN section 4 summary (`init.json`). Pixel conventions everywhere: integer pixels are
//! `[x, y]` (column, row), row-major indices are `y * width + x`, and continuous image
//! coordinates (lines, end points, centroids, corners) have pixel centres at +0.5, the same
//! as `Camera::project`. Planes are world-space n . X + d = 0, |n| = 1, facing the cameras.
//!
//! Who reads what:
//! - the optimizer: `ViewInit::labels` with `Region::plane` (or `ViewInit::plane_labels`) for
//!   the planar pixels and their plane, `InitResult::planes` for the initial parameters,
//!   `AdjacencyObservation::boundary` (B_ij) for the topology loss of each observed pair;
//! - assembly: `InitResult::adjacencies` and each view's `observations` (line, end points),
//!   `corners` (which segments share an end point), and the region contours for boundary
//!   fusion (`ViewInit::region_boundary`).

use serde::{Deserialize, Serialize};

/// Everything initialization found. Plain data with serde; views keep the dataset's order.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InitResult {
    pub views: Vec<ViewInit>,
    /// Global planes, largest (by pixels over all views) first; `id` is the index.
    pub planes: Vec<GlobalPlane>,
    /// One per pair of global planes observed adjacent in at least one view; `id` is the index.
    pub adjacencies: Vec<Adjacency>,
    /// Views skipped and other things the user should know, one line each.
    pub warnings: Vec<String>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewInit {
    /// Index of the view in the dataset.
    pub view: usize,
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Why the view was skipped (no usable depth prior); then everything below is empty.
    pub skipped: Option<String>,
    /// Region index per pixel (row-major), -1 for pixels in no region.
    pub labels: Vec<i32>,
    pub regions: Vec<Region>,
    /// Kept adjacency observations of this view (A_2D restricted to it).
    pub observations: Vec<AdjacencyObservation>,
    pub corners: Vec<Corner>,
    /// The factor this view's depth prior was estimated to be too large by (1 if unknown).
    pub depth_scale: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Region {
    pub pixels: usize,
    /// Mean pixel position (continuous coordinates).
    pub centroid: [f64; 2],
    /// The coarse segment it was cut from: the mask id, or a built-in segment number.
    pub segment: u32,
    /// Global plane id; None when the region is not planar.
    pub plane: Option<usize>,
    /// Its own RANSAC plane from this view's raw depth prior (None if it had too few points).
    pub local_plane: Option<PlaneParams>,
    /// Share of its back-projected pixels within the RANSAC threshold of `local_plane`.
    pub inlier_ratio: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlaneParams {
    pub normal: [f64; 3],
    pub d: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GlobalPlane {
    pub id: usize,
    pub normal: [f64; 3],
    pub d: f64,
    /// Views with a region on this plane, ascending.
    pub views: Vec<usize>,
    /// Pixels of its regions over all views.
    pub pixels: usize,
    /// RMS distance of all its (scale-corrected) inliers to the plane, metres.
    pub rms_m: f64,
    pub regions: Vec<RegionRef>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RegionRef {
    pub view: usize,
    pub region: usize,
}

/// One pair of global planes seen adjacent, with where it was seen.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Adjacency {
    pub id: usize,
    /// Global plane ids, ascending.
    pub planes: [usize; 2],
    pub observations: Vec<ObservationRef>,
}

/// `InitResult::views[view].observations[index]` (view is the dataset index, which is also
/// the position in `views`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObservationRef {
    pub view: usize,
    pub index: usize,
}

/// Two touching regions of one view whose shared boundary is a straight line.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdjacencyObservation {
    /// Region indices in this view, ascending.
    pub regions: [usize; 2],
    /// Their global planes, in the same order as `regions`.
    pub planes: [usize; 2],
    /// B_ij: pixels `[x, y]` of either region next to the other.
    pub boundary: Vec<[u32; 2]>,
    /// Total-least-squares line through the centres of `boundary`.
    pub line: Line2,
    pub rms_px: f64,
    /// Extent of `boundary` along the line.
    pub length_px: f64,
    /// The extreme projections of `boundary` on the line.
    pub endpoints: [[f64; 2]; 2],
    /// Id of the `Adjacency` this observation belongs to.
    pub adjacency: usize,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Line2 {
    pub point: [f64; 2],
    /// Unit direction.
    pub direction: [f64; 2],
}

/// End points of two or more segments of one view within a few pixels of each other.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Corner {
    pub position: [f64; 2],
    pub ends: Vec<CornerEnd>,
    /// Global planes of the segments meeting here, ascending.
    pub planes: Vec<usize>,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CornerEnd {
    /// Index into the view's `observations`.
    pub observation: usize,
    /// 0 or 1: which of its `endpoints`.
    pub end: usize,
}

impl ViewInit {
    /// Global plane id per pixel, -1 where none: the optimizer's planar-pixel map.
    pub fn plane_labels(&self) -> Vec<i32> {
        self.labels
            .iter()
            .map(|&r| {
                if r < 0 {
                    -1
                } else {
                    self.regions[r as usize].plane.map_or(-1, |p| p as i32)
                }
            })
            .collect()
    }

    /// Pixels `[x, y]` of `region` with a 4-neighbour outside it (or on the image border), in
    /// row-major order: the region's contours, outer and holes, for boundary fusion.
    pub fn region_boundary(&self, region: usize) -> Vec<[u32; 2]> {
        let (w, h) = (self.width as usize, self.height as usize);
        let r = region as i32;
        let inside = |x: usize, y: usize| self.labels[y * w + x] == r;
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                if !inside(x, y) {
                    continue;
                }
                let edge = x == 0 || y == 0 || x + 1 == w || y + 1 == h;
                if edge
                    || !inside(x - 1, y)
                    || !inside(x + 1, y)
                    || !inside(x, y - 1)
                    || !inside(x, y + 1)
                {
                    out.push([x as u32, y as u32]);
                }
            }
        }
        out
    }
}

impl InitResult {
    /// The initial global planes' parameters, indexed by global plane id.
    pub fn plane_params(&self) -> Vec<PlaneParams> {
        self.planes
            .iter()
            .map(|p| PlaneParams {
                normal: p.normal,
                d: p.d,
            })
            .collect()
    }

    pub fn observation(&self, r: ObservationRef) -> &AdjacencyObservation {
        &self.views[r.view].observations[r.index]
    }

    /// The `init.json` shape of DESIGN section 4.
    pub fn summary(&self) -> InitSummary {
        InitSummary {
            planes: self
                .planes
                .iter()
                .map(|p| SummaryPlane {
                    id: p.id,
                    normal: p.normal,
                    d: p.d,
                    views: p.views.clone(),
                    pixels: p.pixels,
                })
                .collect(),
            adjacencies: self
                .adjacencies
                .iter()
                .map(|a| SummaryAdjacency {
                    id: a.id,
                    planes: a.planes,
                    observations: a
                        .observations
                        .iter()
                        .map(|&r| {
                            let o = self.observation(r);
                            SummaryObservation {
                                view: r.view,
                                boundary_px: o.boundary.len(),
                                line_rms_px: o.rms_px,
                                endpoints: o.endpoints,
                            }
                        })
                        .collect(),
                })
                .collect(),
            views: self
                .views
                .iter()
                .map(|v| SummaryView {
                    view: v.view,
                    name: v.name.clone(),
                    skipped: v.skipped.clone(),
                    regions: v.regions.len(),
                    depth_scale: v.depth_scale,
                    corners: v
                        .corners
                        .iter()
                        .map(|c| SummaryCorner {
                            position: c.position,
                            planes: c.planes.clone(),
                        })
                        .collect(),
                })
                .collect(),
            warnings: self.warnings.clone(),
        }
    }
}

/// `init.json`: DESIGN section 4's fields (planes, adjacencies) plus per-view notes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InitSummary {
    pub planes: Vec<SummaryPlane>,
    pub adjacencies: Vec<SummaryAdjacency>,
    pub views: Vec<SummaryView>,
    pub warnings: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryPlane {
    pub id: usize,
    pub normal: [f64; 3],
    pub d: f64,
    pub views: Vec<usize>,
    pub pixels: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryAdjacency {
    pub id: usize,
    pub planes: [usize; 2],
    pub observations: Vec<SummaryObservation>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryObservation {
    pub view: usize,
    pub boundary_px: usize,
    pub line_rms_px: f64,
    pub endpoints: [[f64; 2]; 2],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryView {
    pub view: usize,
    pub name: String,
    pub skipped: Option<String>,
    pub regions: usize,
    pub depth_scale: f64,
    pub corners: Vec<SummaryCorner>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryCorner {
    pub position: [f64; 2],
    pub planes: Vec<usize>,
}
