//! Every threshold of the initialization stage, as one serde struct with documented defaults.
//! Distances are in metres, angles in degrees, image lengths in pixels of the view. The
//! mask-based defaults are tuned on the built-in synthetic rooms (320x240 views, Metric3D-like
//! noise: 1 cm depth noise, 3% per-view depth scale error, 4 degree normal noise); larger
//! images need proportionally larger pixel thresholds, which is why the area threshold is a
//! fraction. The depth-only segmentation (`cells`, for views without masks) and the RANSAC
//! threshold follow a depth noise model instead (`DepthNoise`): a structured-light sensor's
//! error grows with the square of the depth, so a fixed or linear tolerance either shatters far
//! surfaces or merges near ones.

use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InitParams {
    // --- Segmentation ---
    /// Mean-shift bandwidth on the normal sphere. Must sit between the normal prior's noise
    /// (a few degrees) and the smallest crease angle we want to split (box faces, walls: 90;
    /// a yawed box against a wall: 15 and more), so 12 splits all of those.
    pub mean_shift_bandwidth_deg: f64,
    /// Cell size of the normal histogram that mean-shift runs on. Running on weighted cells
    /// instead of pixels makes it O(cells^2) per mask rather than O(pixels^2).
    pub normal_bin_deg: f64,
    pub mean_shift_max_iters: usize,
    /// Regions smaller than this fraction of the view's pixels are dropped (label -1).
    pub min_region_frac: f64,
    /// Neighbouring pixels whose depths differ by more than this fraction of the nearer
    /// depth are not connected: a jump means an occlusion boundary, not the same surface. A
    /// floor seen at a grazing angle changes depth by a few percent per pixel, hence 8%.
    pub depth_jump_rel: f64,
    /// Built-in segmentation (used when a view has no masks): Felzenszwalb-Huttenlocher
    /// scale parameter k, in units of edge weight x pixels. Larger gives bigger segments.
    pub fh_k: f64,
    /// Weight of a normal difference in the FH edge weight, per radian.
    pub fh_normal_weight: f64,
    /// Weight of a relative depth jump in the FH edge weight (a jump of 10% costs 1.0 at 10).
    pub fh_depth_weight: f64,
    /// Weight of the RGB distance (0..1, Euclidean over 255) in the FH edge weight. Low,
    /// because textured materials vary in colour inside one plane.
    pub fh_colour_weight: f64,
    /// How views without masks are segmented: `cells` (depth only: planar cells merged
    /// agglomeratively under the noise model, then grown pixel by pixel, as PEAC does) or
    /// `felzenszwalb` (graph segmentation on the normal prior, depth jumps and colour, then
    /// mean-shift on normals; needs good normals).
    pub segmentation: SegmentationMethod,
    /// The depth noise the tolerances below are multiples of.
    pub depth_noise: DepthNoise,
    /// Scale the noise model per view by the spread measured in its own planar cells (the
    /// lower quartile of cell RMS over the model's sigma), so one default serves sensors and
    /// depth networks of different quality. The scale is clamped to [1, 8]: the model is a
    /// floor, since cells inside one quantization level look cleaner than the sensor is.
    pub estimate_noise: bool,
    /// Side of the square cells in pixels; 0 picks width / 64 (10 px at 640x480), clamped to
    /// 4..20: small enough for a box face, large enough that a cell's plane is not noise.
    pub cell_px: usize,
    /// A cell takes part only if this share of its pixels has depth (low, so that a dark
    /// surface the sensor sees only in speckles still seeds a plane).
    pub cell_min_valid: f64,
    /// A cell is planar when its points' RMS distance to their plane is within this many
    /// sigmas of the noise at its depth.
    pub cell_max_sigmas: f64,
    /// Two regions merge while the RMS of their joint plane, in sigmas of each point's own
    /// depth noise, stays under this.
    pub merge_max_sigmas: f64,
    /// Neighbouring planar cells are linked only if their normals agree within this angle
    /// or within three times the expected spread of a cell normal at their depth, whichever
    /// is larger (far cells' normals are noisy; the merge test then decides).
    pub cell_link_angle_deg: f64,
    /// A pixel joins a plane while it lies within this many sigmas of it.
    pub grow_max_sigmas: f64,
    /// Pixels without depth are labelled with the plane around them up to this many pixels
    /// from a pixel with depth (dark materials and speckle leave holes inside planes); 0
    /// picks the cell size.
    pub max_hole_px: usize,
    /// Window for normals estimated from depth (views without a normal prior): a square of
    /// this metric half-size, so its pixel size shrinks with depth (2 to 12 px).
    pub normal_window_m: f64,

    // --- World-space plane fitting ---
    pub ransac_iters: usize,
    /// RANSAC inlier threshold at zero depth, metres. The threshold used is the larger of
    /// this linear rule and `ransac_max_sigmas` times the view's depth noise.
    pub ransac_threshold_m: f64,
    /// Growth of the RANSAC threshold with depth (metres per metre): depth priors get worse
    /// with distance, so a fixed threshold would call far planes non-planar.
    pub ransac_threshold_per_m: f64,
    /// At most this many points score each hypothesis (a random subset of the region).
    pub ransac_max_points: usize,
    /// RANSAC inlier threshold in sigmas of the view's depth noise model (see above).
    pub ransac_max_sigmas: f64,
    /// A region whose RANSAC inlier share is below this is non-planar and gets no plane.
    pub min_inlier_ratio: f64,
    pub seed: u64,
    /// After the sensor path's flood, give every pixel within a cell of a region border to the
    /// neighbouring plane its depth fits (or to none), so that borders follow depth edges, not
    /// cells (`sensor::borders`).
    pub pixel_borders: bool,
    /// How well a border pixel's depth must fit a plane to join it, in sigmas of the view's
    /// depth noise.
    pub border_max_sigmas: f64,

    // --- Cross-view association ---
    /// Two per-view planes may be one surface only if their normals are this close.
    pub assoc_angle_deg: f64,
    /// Offset tolerance between per-view planes before depth-scale correction: a constant
    /// plus a share of the camera-to-plane distance, since a per-view depth scale error of
    /// s shifts the plane by s times that distance.
    pub assoc_offset_m: f64,
    pub assoc_offset_rel: f64,
    /// Share of one region's points that, projected into the other view where visible, must
    /// land on the other region (the larger of the two directions is used).
    pub assoc_min_overlap: f64,
    /// Estimate one depth scale per view from the planes it shares with others, then refit.
    pub estimate_depth_scale: bool,
    /// After scale correction, a member whose plane is further than this from its group's
    /// refit plane (metres, at its points) is split off again: merging two different planes
    /// is worse than two ids for one, since plane control merges later.
    pub assoc_refine_offset_m: f64,
    /// Fit a smooth per-view depth correction to the associated planes, then refit and
    /// associate again on the corrected depth (see `depth_field`).
    pub depth_correction: bool,
    /// Nodes of the correction grid across the image (x, y): the priors' warp varies over
    /// about a third of the image, so 6 x 5 follows it without fitting noise.
    pub depth_field_grid: [usize; 2],
    /// Weight of neighbouring nodes' difference against the data (per sample and node).
    pub depth_field_smoothness: f64,
    /// `assoc_offset_rel` for the second association, on corrected depth.
    pub assoc_offset_rel_corrected: f64,
    /// The planar bundle adjustment of the views' poses after the first association (see
    /// `planes::pose_refine`); `--no-pose-refine` turns it off.
    pub pose_refine: crate::init::planes::pose_refine::PoseRefineParams,

    // --- Adjacency ---
    /// Pixels of region i within this many pixels (along an axis) of region j are boundary
    /// pixels of the pair; more than 1 bridges the thin gaps left by dropped slivers.
    pub adjacency_gap_px: usize,
    /// Pairs whose boundary's total-least-squares line residual is above this are dropped
    /// (curved or noisy boundaries are not an intersection line).
    pub line_max_rms_px: f64,
    /// Allowance on top of `line_max_rms_px` for the raggedness that depth noise gives a
    /// boundary where two planes meet, in units of sigma(z) f / z pixels (see
    /// `adjacency::view_observations`).
    pub line_noise_sigmas: f64,
    /// Pairs whose boundary spans less than this along its line are dropped.
    pub min_contact_px: f64,
    /// Boundary pixels where the two regions' planes are further apart in depth than this share
    /// of the depth are left out of B_ij: there the boundary is an occlusion, not the place
    /// where the planes meet. A pair that is all occlusion then fails the length test. (An
    /// addition to the paper, which leaves occlusions to the topology weight w_ij; without it
    /// a box face's foot and its sides make one bent boundary that the line test drops.)
    pub max_plane_gap_rel: f64,
    /// The same gap in sigmas of the view's depth noise at that depth (both planes come from
    /// the same view's depth, so its scale error cancels and only noise separates them): a
    /// box 10 cm in front of a wall at 3 m is a 3% gap but seven sigmas of sensor noise.
    pub max_plane_gap_sigmas: f64,
    /// Pairs of regions whose planes are closer to parallel than this make no adjacency: their
    /// intersection line is ill-conditioned, and such a pair is either one surface cut in two
    /// (a bent or noisy wall) or a step between parallel surfaces, never an edge. Assembly
    /// refuses the same pairs (`AssembleParams::min_angle_deg`).
    pub adjacency_min_angle_deg: f64,
    /// End points of different segments this close are one 2D corner.
    pub corner_radius_px: f64,
}

impl Default for InitParams {
    fn default() -> Self {
        InitParams {
            mean_shift_bandwidth_deg: 12.0,
            normal_bin_deg: 2.0,
            mean_shift_max_iters: 30,
            min_region_frac: 0.002,
            depth_jump_rel: 0.08,
            fh_k: 300.0,
            fh_normal_weight: 1.0,
            fh_depth_weight: 10.0,
            fh_colour_weight: 0.3,
            segmentation: SegmentationMethod::Cells,
            depth_noise: DepthNoise::default(),
            estimate_noise: true,
            cell_px: 0,
            cell_min_valid: 0.15,
            cell_max_sigmas: 3.0,
            merge_max_sigmas: 2.5,
            cell_link_angle_deg: 15.0,
            grow_max_sigmas: 3.0,
            max_hole_px: 0,
            normal_window_m: 0.05,
            ransac_iters: 128,
            ransac_threshold_m: 0.02,
            ransac_threshold_per_m: 0.01,
            ransac_max_sigmas: 3.0,
            ransac_max_points: 1500,
            min_inlier_ratio: 0.75,
            seed: 0,
            pixel_borders: true,
            border_max_sigmas: 2.5,
            assoc_angle_deg: 6.0,
            assoc_offset_m: 0.05,
            assoc_offset_rel: 0.08,
            assoc_min_overlap: 0.3,
            estimate_depth_scale: true,
            assoc_refine_offset_m: 0.08,
            depth_correction: true,
            depth_field_grid: [6, 5],
            depth_field_smoothness: 0.05,
            assoc_offset_rel_corrected: 0.03,
            pose_refine: Default::default(),
            adjacency_gap_px: 2,
            line_max_rms_px: 1.5,
            line_noise_sigmas: 1.5,
            min_contact_px: 15.0,
            max_plane_gap_rel: 0.06,
            max_plane_gap_sigmas: 4.0,
            adjacency_min_angle_deg: 10.0,
            corner_radius_px: 5.0,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentationMethod {
    Cells,
    Felzenszwalb,
}

/// Standard deviation of the depth error at depth z: `floor_m + per_m2 * z^2`. The default is
/// a Kinect-class structured-light sensor: Khoshelham and Elberink's 1.425e-3 z^2 random
/// error combined with the RMS of its disparity quantization (a step of 3.07e-3 z^2, whose
/// RMS is the step over sqrt 12), sqrt(1.425^2 + 0.89^2) = 1.68e-3, and 2 mm for the rest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthNoise {
    pub floor_m: f64,
    pub per_m2: f64,
}

impl Default for DepthNoise {
    fn default() -> Self {
        DepthNoise {
            floor_m: 0.002,
            per_m2: 1.68e-3,
        }
    }
}

impl DepthNoise {
    pub fn sigma(&self, z: f64) -> f64 {
        self.floor_m + self.per_m2 * z * z
    }

    pub fn scaled(&self, s: f64) -> DepthNoise {
        DepthNoise {
            floor_m: self.floor_m * s,
            per_m2: self.per_m2 * s,
        }
    }
}

impl InitParams {
    /// How far holes are filled for cells of this side (see `max_hole_px`).
    pub fn hole_fill_px(&self, cell: usize) -> usize {
        if self.max_hole_px > 0 {
            self.max_hole_px
        } else {
            cell
        }
    }

    /// The cell side for a view of this width (see `cell_px`).
    pub fn cell_size(&self, width: u32) -> usize {
        if self.cell_px > 0 {
            self.cell_px
        } else {
            ((width as f64 / 64.0).round() as usize).clamp(4, 20)
        }
    }
}
