//! How well an initialization explains its own input, with no ground truth needed (what
//! `topogs init` and `reconstruct` print on real captures): the share of each view's pixels
//! with depth that lie on a plane, and how far the planes are from those pixels' depth.

use glam::DVec2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::init::InitResult;
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::Dataset;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewQuality {
    pub name: String,
    /// Pixels with a depth value.
    pub depth_pixels: usize,
    /// Of those, pixels labelled with a global plane.
    pub planar_pixels: usize,
    pub coverage: f64,
    /// Median over its planar pixels of |depth (scale-corrected) - the plane's depth|, metres.
    pub median_residual_m: f64,
    /// The same against each region's own plane fitted in this view alone: the part of the
    /// residual that is not pose or scale disagreement between views.
    pub median_local_residual_m: f64,
    /// Each global plane covering at least 1% of the view's depth pixels, largest first:
    /// where a pose or a plane is off, one plane of one view stands out here.
    pub planes: Vec<PlaneQuality>,
    /// Of the pixels of planar regions next to another label (or none), the share whose depth
    /// is within 2.5 sigma (Kinect-class noise model, `DepthNoise::default`) of their region's
    /// own plane: how well region borders follow the depth.
    pub border_fit_share: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlaneQuality {
    pub plane: usize,
    pub pixels: usize,
    /// Median |depth - the plane's depth| over the plane's pixels in this view, metres.
    pub median_residual_m: f64,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InitQuality {
    pub views: Vec<ViewQuality>,
    /// Median over the used views of their coverage.
    pub median_coverage: f64,
    pub min_coverage: f64,
    pub max_coverage: f64,
    /// Median over all planar pixels of all views of the depth residual, metres.
    pub median_residual_m: f64,
    /// The same against the regions' own per-view planes.
    pub median_local_residual_m: f64,
    /// `ViewQuality::border_fit_share` over all views' border pixels.
    pub border_fit_share: f64,
}

impl std::fmt::Display for InitQuality {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "planes cover {:.0}% of the pixels with depth (median over views; {:.0}-{:.0}%), \
             and fit their pixels' depth to {:.1} cm (median; each view's own region planes: \
             {:.1} cm); {:.0}% of the regions' border pixels fit their plane",
            100.0 * self.median_coverage,
            100.0 * self.min_coverage,
            100.0 * self.max_coverage,
            100.0 * self.median_residual_m,
            100.0 * self.median_local_residual_m,
            100.0 * self.border_fit_share,
        )
    }
}

use crate::init::median;

/// Measures `result` against the depth of `dataset`'s views (the same views, in order).
pub fn measure(result: &InitResult, dataset: &Dataset) -> InitQuality {
    // Per view: its quality, its pixels' residuals (global, local) and its border counts.
    type PerView = (ViewQuality, Vec<f64>, Vec<f64>, (usize, usize));
    let per_view: Vec<PerView> = result
        .views
        .par_iter()
        .filter(|v| v.skipped.is_none())
        .filter_map(|v| {
            let view = dataset.views.get(v.view)?;
            let depth = view.depth.as_ref()?;
            let labels = v.plane_labels();
            if labels.len() != depth.len() {
                return None;
            }
            let w = v.width as usize;
            let scale = if v.depth_scale > 0.0 {
                v.depth_scale
            } else {
                1.0
            };
            let residual = |pixel: DVec2, z: f64, plane: &Plane| {
                plane
                    .pixel_depth(&view.camera, pixel)
                    .map_or(f64::INFINITY, |zp| (z - zp).abs())
            };
            let mut global = Vec::new();
            let mut local = Vec::new();
            let mut by_plane: std::collections::BTreeMap<usize, Vec<f64>> = Default::default();
            let mut depth_pixels = 0;
            for (p, (&z, &l)) in depth.iter().zip(&labels).enumerate() {
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                depth_pixels += 1;
                let Some(plane) = usize::try_from(l).ok().and_then(|l| result.planes.get(l)) else {
                    continue;
                };
                let pixel = pixel_centre_at(p, w);
                let r = residual(pixel, z as f64 / scale, &plane.plane);
                global.push(r);
                by_plane.entry(l as usize).or_default().push(r);
                let own = usize::try_from(v.labels[p])
                    .ok()
                    .and_then(|r| v.regions.get(r))
                    .and_then(|r| r.local_plane);
                if let Some(own) = own {
                    local.push(residual(pixel, z as f64, &own));
                }
            }
            let (mut border, mut border_fit) = (0usize, 0usize);
            let noise = crate::init::params::DepthNoise::default();
            let h = v.height as usize;
            for (p, &l) in v.labels.iter().enumerate() {
                let Some(own) = usize::try_from(l)
                    .ok()
                    .and_then(|r| v.regions.get(r))
                    .and_then(|r| r.plane.and(r.local_plane))
                else {
                    continue;
                };
                if !crate::init::neighbours4(p, w, h).any(|q| v.labels[q] != l) {
                    continue;
                }
                let z = depth[p] as f64;
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                border += 1;
                if residual(pixel_centre_at(p, w), z, &own) <= 2.5 * noise.sigma(z) {
                    border_fit += 1;
                }
            }
            let planar_pixels = global.len();
            let mut planes: Vec<PlaneQuality> = by_plane
                .into_iter()
                .filter(|(_, r)| r.len() * 100 >= depth_pixels)
                .map(|(plane, mut r)| PlaneQuality {
                    plane,
                    pixels: r.len(),
                    median_residual_m: median(&mut r),
                })
                .collect();
            planes.sort_by_key(|p| std::cmp::Reverse(p.pixels));
            let q = ViewQuality {
                name: v.name.clone(),
                depth_pixels,
                planar_pixels,
                coverage: planar_pixels as f64 / depth_pixels.max(1) as f64,
                median_residual_m: median(&mut global.clone()),
                median_local_residual_m: median(&mut local.clone()),
                planes,
                border_fit_share: border_fit as f64 / border.max(1) as f64,
            };
            Some((q, global, local, (border, border_fit)))
        })
        .collect();
    let mut coverages: Vec<f64> = per_view.iter().map(|(q, ..)| q.coverage).collect();
    let (border, border_fit) = per_view
        .iter()
        .fold((0, 0), |(a, b), v| (a + v.3 .0, b + v.3 .1));
    let mut all: Vec<f64> = per_view.iter().flat_map(|v| v.1.iter().copied()).collect();
    let mut all_local: Vec<f64> = per_view.iter().flat_map(|v| v.2.iter().copied()).collect();
    InitQuality {
        median_coverage: median(&mut coverages),
        min_coverage: coverages
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
            .min(1.0),
        max_coverage: coverages.iter().copied().fold(0.0, f64::max),
        median_residual_m: median(&mut all),
        median_local_residual_m: median(&mut all_local),
        border_fit_share: border_fit as f64 / border.max(1) as f64,
        views: per_view.into_iter().map(|(q, ..)| q).collect(),
    }
}
