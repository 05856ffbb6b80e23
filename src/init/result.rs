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

pub use crate::init::planes::pose_refine::{PoseRefinement, PoseStatus};
use crate::model::geometry::Plane;
use crate::scene::{Camera, Dataset};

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
    /// The view's pose refined against the planes, and how far it moved; None when pose
    /// refinement was off or the view skipped. The dataset keeps the original pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseRefinement>,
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
    pub local_plane: Option<Plane>,
    /// Share of its back-projected pixels within the RANSAC threshold of `local_plane`.
    pub inlier_ratio: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GlobalPlane {
    pub id: usize,
    #[serde(flatten)]
    pub plane: Plane,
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

impl GlobalPlane {
    /// Plane `id` with parameters `plane` and its regions, views and pixels gathered from
    /// `views` (each region whose `plane` is `id`).
    pub fn from_views(id: usize, plane: Plane, rms_m: f64, views: &[ViewInit]) -> GlobalPlane {
        let regions: Vec<RegionRef> = views
            .iter()
            .flat_map(|v| {
                v.regions
                    .iter()
                    .enumerate()
                    .filter(|(_, r)| r.plane == Some(id))
                    .map(|(region, _)| RegionRef {
                        view: v.view,
                        region,
                    })
            })
            .collect();
        let mut seen: Vec<usize> = regions.iter().map(|r| r.view).collect();
        seen.dedup();
        GlobalPlane {
            id,
            plane,
            views: seen,
            pixels: regions
                .iter()
                .map(|r| views[r.view].regions[r.region].pixels)
                .sum(),
            rms_m,
            regions,
        }
    }
}

impl InitResult {
    /// The initial global planes' parameters, indexed by global plane id.
    pub fn plane_params(&self) -> Vec<Plane> {
        self.planes.iter().map(|p| p.plane).collect()
    }

    pub fn observation(&self, r: ObservationRef) -> &AdjacencyObservation {
        &self.views[r.view].observations[r.index]
    }

    /// The `init.json` shape of DESIGN section 4.
    /// The camera later stages use for dataset view `view`: the refined one where
    /// initialization refined it, else `original`.
    pub fn camera(&self, view: usize, original: &Camera) -> Camera {
        self.views
            .get(view)
            .and_then(|v| v.pose.as_ref())
            .map_or(*original, |p| p.camera)
    }

    /// Puts the refined poses into `dataset`'s views (the same views, in order), so that
    /// training, assembly, evaluation and the app see the cameras the planes were fused with.
    pub fn apply_poses(&self, dataset: &mut Dataset) {
        for (i, view) in dataset.views.iter_mut().enumerate() {
            view.camera = self.camera(i, &view.camera);
        }
    }

    /// The views whose pose moved the most, largest first: (view index, degrees, metres).
    pub fn largest_pose_corrections(&self, count: usize) -> Vec<(usize, f64, f64)> {
        let mut moved: Vec<(usize, f64, f64)> = self
            .views
            .iter()
            .filter_map(|v| {
                let p = v.pose.as_ref()?;
                (p.status == PoseStatus::Refined).then_some((
                    v.view,
                    p.rotation_deg,
                    p.translation_m,
                ))
            })
            .collect();
        // Degrees and metres on one scale: a degree at 2 m moves a point 3.5 cm.
        moved.sort_by(|a, b| (b.1 * 0.035 + b.2).total_cmp(&(a.1 * 0.035 + a.2)));
        moved.truncate(count);
        moved
    }

    pub fn summary(&self) -> InitSummary {
        InitSummary {
            planes: self
                .planes
                .iter()
                .map(|p| SummaryPlane {
                    id: p.id,
                    plane: p.plane,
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
                    pose: v.pose.clone(),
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
    #[serde(flatten)]
    pub plane: Plane,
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
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseRefinement>,
    pub corners: Vec<SummaryCorner>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryCorner {
    pub position: [f64; 2],
    pub planes: Vec<usize>,
}

/// Checks a file's `InitResult` against itself before anything indexes by its numbers: every
/// region, plane, adjacency, observation and corner end it names exists, labels cover the
/// image, and every number is finite. The message names the field and its index.
impl InitResult {
    pub fn validate(&self) -> Result<(), String> {
        let init = self;
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        let (n_views, n_planes, n_adj) =
            (init.views.len(), init.planes.len(), init.adjacencies.len());
        for (vi, v) in init.views.iter().enumerate() {
            let at = format!("views[{vi}]");
            if v.view != vi {
                return Err(format!(
                    "{at}.view is {}, expected its position {vi}",
                    v.view
                ));
            }
            let pixels = (v.width as usize)
                .checked_mul(v.height as usize)
                .filter(|&p| p <= crate::scene::MAX_PIXELS)
                .ok_or_else(|| format!("{at} is {}x{}, too large", v.width, v.height))?;
            if !(v.labels.len() == pixels || v.skipped.is_some() && v.labels.is_empty()) {
                return Err(format!(
                    "{at}.labels has {} entries for a {}x{} view",
                    v.labels.len(),
                    v.width,
                    v.height
                ));
            }
            if !v.depth_scale.is_finite() || v.depth_scale <= 0.0 {
                return Err(format!("{at}.depth_scale is {}", v.depth_scale));
            }
            let n_regions = v.regions.len();
            if let Some((i, l)) = v
                .labels
                .iter()
                .enumerate()
                .find(|(_, &l)| l < -1 || l >= 0 && l as usize >= n_regions)
            {
                return Err(format!(
                    "{at}.labels[{i}] is {l}, the view has {n_regions} regions"
                ));
            }
            for (ri, r) in v.regions.iter().enumerate() {
                if r.plane.is_some_and(|p| p >= n_planes) {
                    return Err(format!(
                        "{at}.regions[{ri}].plane is {}, there are {n_planes} planes",
                        r.plane.unwrap_or_default()
                    ));
                }
                let lp_ok = r.local_plane.is_none_or(|p| p.is_finite());
                if !finite(&r.centroid) || !r.inlier_ratio.is_finite() || !lp_ok {
                    return Err(format!("{at}.regions[{ri}] holds a non-finite number"));
                }
            }
            let n_obs = v.observations.len();
            for (oi, o) in v.observations.iter().enumerate() {
                let at = format!("{at}.observations[{oi}]");
                if let Some(r) = o.regions.iter().find(|&&r| r >= n_regions) {
                    return Err(format!(
                        "{at}.regions names region {r}, the view has {n_regions}"
                    ));
                }
                if let Some(p) = o.planes.iter().find(|&&p| p >= n_planes) {
                    return Err(format!("{at}.planes names plane {p}, there are {n_planes}"));
                }
                if o.adjacency >= n_adj {
                    return Err(format!(
                        "{at}.adjacency is {}, there are {n_adj} adjacencies",
                        o.adjacency
                    ));
                }
                if let Some(b) = o
                    .boundary
                    .iter()
                    .find(|b| b[0] >= v.width || b[1] >= v.height)
                {
                    return Err(format!(
                        "{at}.boundary holds pixel {b:?}, outside the {}x{} view",
                        v.width, v.height
                    ));
                }
                let nums = [
                    o.line.point[0],
                    o.line.point[1],
                    o.line.direction[0],
                    o.line.direction[1],
                    o.rms_px,
                    o.length_px,
                    o.endpoints[0][0],
                    o.endpoints[0][1],
                    o.endpoints[1][0],
                    o.endpoints[1][1],
                ];
                if !finite(&nums) {
                    return Err(format!("{at} holds a non-finite number"));
                }
            }
            for (ci, c) in v.corners.iter().enumerate() {
                let at = format!("{at}.corners[{ci}]");
                if let Some(e) = c.ends.iter().find(|e| e.observation >= n_obs || e.end > 1) {
                    return Err(format!(
                        "{at} names end {} of observation {}, the view has {n_obs} observations",
                        e.end, e.observation
                    ));
                }
                if let Some(p) = c.planes.iter().find(|&&p| p >= n_planes) {
                    return Err(format!("{at}.planes names plane {p}, there are {n_planes}"));
                }
                if !finite(&c.position) {
                    return Err(format!("{at}.position is not finite"));
                }
            }
        }
        for (pi, p) in init.planes.iter().enumerate() {
            let at = format!("planes[{pi}]");
            if p.id != pi {
                return Err(format!("{at}.id is {}, expected its position {pi}", p.id));
            }
            let len2 = p.plane.normal.length_squared();
            if !p.plane.is_finite() || !p.rms_m.is_finite() || (len2 - 1.0).abs() > 1e-3 {
                return Err(format!(
                    "{at} has a non-unit or non-finite normal or offset"
                ));
            }
            if let Some(v) = p.views.iter().find(|&&v| v >= n_views) {
                return Err(format!("{at}.views names view {v}, there are {n_views}"));
            }
            if let Some(r) = p.regions.iter().find(|r| {
                init.views
                    .get(r.view)
                    .is_none_or(|v| r.region >= v.regions.len())
            }) {
                return Err(format!(
                    "{at}.regions names region {} of view {}, which does not exist",
                    r.region, r.view
                ));
            }
        }
        for (ai, a) in init.adjacencies.iter().enumerate() {
            let at = format!("adjacencies[{ai}]");
            if a.id != ai {
                return Err(format!("{at}.id is {}, expected its position {ai}", a.id));
            }
            if a.planes[0] >= a.planes[1] || a.planes[1] >= n_planes {
                return Err(format!(
                    "{at}.planes is {:?}: must be two ascending plane ids under {n_planes}",
                    a.planes
                ));
            }
            if let Some(r) = a.observations.iter().find(|r| {
                init.views
                    .get(r.view)
                    .is_none_or(|v| r.index >= v.observations.len())
            }) {
                return Err(format!(
                    "{at}.observations names observation {} of view {}, which does not exist",
                    r.index, r.view
                ));
            }
        }
        Ok(())
    }
}
