//! Structural assembly (paper section 3.3): from planes (initial or trained), the adjacency
//! observations of initialization and the user's decisions to a connected `StructuredModel`.
//! Stages, one file each: `verify` (median mu_ij per adjacency, the keep decision),
//! `decisions` (Auto/Accept/Reject per plane pair and their file), `lines` (vertices at
//! observed corners, segments cut at vertices or the observed extent), `fusion` (multi-view
//! contours, faces enclosed by edges, gaps). `testing` builds exact inputs from synthetic
//! ground truth. Deterministic: the same inputs give the same model, bit for bit.

pub mod close;
pub mod decisions;
pub mod extent;
pub mod fusion;
pub mod lines;
pub mod state;
pub mod testing;
pub mod validate;
pub mod verify;

use std::collections::BTreeMap;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use close::{Closing, ClosingKind, ClosingVerdict};
pub use decisions::{Decision, Decisions};
pub use verify::{AdjacencyReport, Verdict};

use crate::init::InitResult;
use crate::model::geometry::{Plane, PlaneFrame};
use crate::model::{ModelEdge, ModelPlane, ModelVertex, StructuredModel};
use crate::scene::Camera;

/// Every threshold of assembly. Pixel values are in pixels of the views (tuned at 320x240),
/// except verification's, which scale with each view's size and its boundaries' noise;
/// lengths in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AssembleParams {
    /// An adjacency is verified when the median over its views of mu_ij / limit_ij is under
    /// 1, where a view's limit is this share of its image diagonal (4 px at 320x240, 8 px at
    /// 640x480: the same angle of view)...
    pub max_mu_frac: f64,
    /// ... plus this many times the observation's own line residual (the RMS distance of
    /// B_ij to its fitted 2D line): a ragged boundary gives a large mu to exact planes too.
    /// Exact planes give about 0.6 px of mu on the built-in rooms (B_ij holds pixels on both
    /// sides of the line, up to 2 px off), with a line residual of about as much.
    pub max_mu_rms: f64,
    /// Planes closer to parallel than this (degrees) have no usable intersection line.
    pub min_angle_deg: f64,
    /// A three-plane point must project this close to an observed 2D corner to be a vertex.
    pub corner_tol_px: f64,
    /// Corner points closer than this are one vertex (where four or more planes meet).
    pub vertex_merge_m: f64,
    /// Boundary pixels further than this from the projected line do not count for its extent.
    pub extent_max_dist_px: f64,
    /// Within one view, back-projected boundary pixels further apart along the line than this
    /// many pixel footprints split the observed extent.
    pub extent_gap_px: f64,
    /// An open end is the median of the views' own ends within this distance of the outermost
    /// (`extent`), so that it does not creep outward as views are added.
    pub end_window_m: f64,
    /// A piece of a line between two vertices observed over at least this share of its length
    /// becomes one edge; less, and only its observed parts are kept.
    pub min_cover: f64,
    /// An observed extent ending this close to a vertex ends at it; open pieces shorter than
    /// this are dropped (a vertex's overshoot by a few pixels).
    pub snap_m: f64,
    pub min_edge_m: f64,
    /// Region contours are inset by this before fusion (pixel-edge contours overshoot).
    pub contour_inset_px: f64,
    /// Douglas-Peucker tolerance on the contours, pixels.
    pub simplify_px: f64,
    /// A face enclosed by a plane's edges is part of the plane when its fused contours cover
    /// at least this share of it.
    pub min_face_cover: f64,
    /// Fused parts outside every enclosed face are kept (and reported as gaps) only when at
    /// least this large and this wide (2 area / perimeter).
    pub min_piece_m2: f64,
    pub sliver_m: f64,
    /// Polygon points this close to a vertex are moved onto it.
    pub snap_eps_m: f64,
    /// Gap closing (`close`): off keeps every unobserved corner open, as the paper does.
    pub gap_closing: bool,
    /// An inferred corner must lie within this of each of its three planes' observed regions.
    pub close_max_dist_m: f64,
    /// An open end moves at most this far to reach an inferred corner.
    pub close_max_extend_m: f64,
    /// Two open ends of one line facing each other across at most this are joined.
    pub bridge_max_m: f64,
}

impl Default for AssembleParams {
    fn default() -> Self {
        AssembleParams {
            max_mu_frac: 0.01,
            max_mu_rms: 1.0,
            min_angle_deg: 10.0,
            corner_tol_px: 6.0,
            vertex_merge_m: 0.005,
            extent_max_dist_px: 4.0,
            extent_gap_px: 4.0,
            end_window_m: 0.1,
            min_cover: 0.5,
            snap_m: 0.1,
            min_edge_m: 0.02,
            contour_inset_px: 0.5,
            simplify_px: 0.5,
            min_face_cover: 0.5,
            min_piece_m2: 0.01,
            sliver_m: 0.05,
            snap_eps_m: 1e-5,
            gap_closing: true,
            close_max_dist_m: 0.05,
            close_max_extend_m: 1.0,
            bridge_max_m: 0.25,
        }
    }
}

/// What assembly could not close, reported rather than hidden (the paper's limitation:
/// unobserved corners leave non-watertight gaps).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Gap {
    /// An edge ends where no corner was observed: model vertex `vertex` has only two planes.
    OpenEnd {
        vertex: usize,
        planes: [usize; 2],
        position: [f64; 3],
    },
    /// Part of a plane's fused contours that no loop of its edges encloses; kept as observed.
    UnboundedPart { plane: usize, area_m2: f64 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneReport {
    pub plane: usize,
    /// Faces its edges enclose, and those its contours covered (kept).
    pub faces: usize,
    pub faces_kept: usize,
    pub area_m2: f64,
}

/// The model and everything the user needs to judge it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Assembly {
    pub model: StructuredModel,
    /// One per global adjacency of the `InitResult`, in its order.
    pub adjacencies: Vec<AdjacencyReport>,
    pub planes: Vec<PlaneReport>,
    pub gaps: Vec<Gap>,
    /// Every gap-closing candidate with its evidence, closed or not (`close`).
    #[serde(default)]
    pub closings: Vec<Closing>,
    /// Decisions naming a pair that initialization never saw adjacent, and similar notes.
    pub warnings: Vec<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum AssembleError {
    #[error("assembly got {planes} planes but the initialization has {init} global planes")]
    PlaneCount { planes: usize, init: usize },
    #[error("assembly: view {view} has no camera ({cameras} cameras given)")]
    MissingCamera { view: usize, cameras: usize },
    #[error("plane {plane} has a non-unit or non-finite normal or offset")]
    BadPlane { plane: usize },
    #[error("decisions: {0}")]
    Decisions(String),
    #[error("inconsistent initialization: {0}")]
    Inconsistent(String),
}

fn check_inputs(
    planes: &[Plane],
    init: &InitResult,
    cameras: &[Camera],
    decisions: &Decisions,
    params: &AssembleParams,
) -> Result<(), AssembleError> {
    if planes.len() != init.planes.len() {
        return Err(AssembleError::PlaneCount {
            planes: planes.len(),
            init: init.planes.len(),
        });
    }
    for (i, p) in planes.iter().enumerate() {
        if !p.is_unit(1e-6) {
            return Err(AssembleError::BadPlane { plane: i });
        }
    }
    if let Some(v) = init.views.iter().find(|v| v.view >= cameras.len()) {
        return Err(AssembleError::MissingCamera {
            view: v.view,
            cameras: cameras.len(),
        });
    }
    // The stages index by the file's numbers; a hand-edited or truncated file must fail here.
    init.validate()
        .and_then(|()| validate::check_cameras(init, cameras))
        .map_err(AssembleError::Inconsistent)?;
    decisions
        .check(planes, params.min_angle_deg)
        .map_err(AssembleError::Decisions)
}

/// Assembles the model. `planes[i]` are the current parameters of global plane i of `init`;
/// `cameras[v]` is the camera of dataset view v.
pub fn assemble(
    planes: &[Plane],
    init: &InitResult,
    cameras: &[Camera],
    decisions: &Decisions,
    params: &AssembleParams,
) -> Result<Assembly, AssembleError> {
    check_inputs(planes, init, cameras, decisions, params)?;
    let mut warnings = Vec::new();
    for ((a, b), d) in decisions.iter() {
        if !init.adjacencies.iter().any(|x| x.planes == [a, b]) {
            warnings.push(format!(
                "decision {d:?} for planes [{a}, {b}] ignored: they were never observed adjacent"
            ));
        }
    }
    let adjacencies = verify::verify(planes, init, cameras, decisions, params);
    let kept: BTreeMap<(usize, usize), usize> = adjacencies
        .iter()
        .filter(|r| r.kept)
        .map(|r| ((r.planes[0], r.planes[1]), r.adjacency))
        .collect();
    let skeleton = lines::skeleton(planes, init, cameras, &kept, params);
    let per_view = fusion::view_polygons(init);
    let frames: Vec<_> = planes.iter().map(PlaneFrame::of).collect();
    let fused: Vec<_> = (0..planes.len())
        .into_par_iter()
        .map(|i| fusion::fused_region(i, &frames[i], init, cameras, params, &per_view))
        .collect();
    let (skeleton, closings) = if params.gap_closing {
        let regions = close::Regions {
            frames: &frames,
            fused: &fused,
        };
        close::close_gaps(skeleton, planes, &regions, decisions, params)
    } else {
        (skeleton, Vec::new())
    };
    let boundaries: Vec<fusion::PlaneBoundary> = (0..planes.len())
        .into_par_iter()
        .map(|i| fusion::plane_boundary(i, &frames[i], &fused[i], &skeleton, params))
        .collect();

    let mut gaps = skeleton.gaps.clone();
    let mut model_planes = Vec::new();
    let mut plane_reports = Vec::new();
    for (i, b) in boundaries.into_iter().enumerate() {
        gaps.extend(b.gaps);
        let plane = ModelPlane {
            id: i,
            plane: planes[i],
            polygons: b.polygons,
        };
        let frame = &frames[i];
        plane_reports.push(PlaneReport {
            plane: i,
            faces: b.faces,
            faces_kept: b.faces_kept,
            area_m2: plane.polygons.iter().map(|p| frame.polygon_area(p)).sum(),
        });
        model_planes.push(plane);
    }
    let model = StructuredModel {
        planes: model_planes,
        edges: skeleton
            .edges
            .iter()
            .enumerate()
            .map(|(id, e)| ModelEdge {
                id,
                vertices: e.vertices,
                planes: e.planes,
                inferred: e.inferred,
            })
            .collect(),
        vertices: skeleton
            .vertices
            .iter()
            .enumerate()
            .map(|(id, v)| ModelVertex {
                id,
                position: v.position.to_array(),
                planes: v.planes.clone(),
                inferred: v.inferred,
            })
            .collect(),
    };
    Ok(Assembly {
        model,
        adjacencies,
        planes: plane_reports,
        gaps,
        closings,
        warnings,
    })
}
