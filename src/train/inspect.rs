//! What a trainer reports about its state without changing it: per-adjacency mu / sigma2 / w,
//! the viewer's snapshot, held-out PSNR (on all pixels and on the plane pixels), how far the
//! planes moved, plane depth and the finiteness check.

use serde::{Deserialize, Serialize};

use super::image_loss::psnr_where;
use super::planes::{resolve, PlaneState};
use super::trainer::{AdjacencyStats, Snapshot, Trainer};
use super::TrainError;
use crate::model::geometry::Plane;
use crate::scene::Camera;

impl Trainer {
    /// Per-adjacency mu / sigma2 / w over the training views with the current planes.
    pub fn adjacency_stats(&self) -> Vec<AdjacencyStats> {
        self.adjacency_stats_with(&self.current_planes())
    }

    /// The same statistics with other plane parameters (indexed by global plane id), such as
    /// the ground-truth planes the metrics compare with.
    pub(super) fn adjacency_stats_with(&self, planes: &[Plane]) -> Vec<AdjacencyStats> {
        let mut by_id: std::collections::BTreeMap<usize, AdjacencyStats> = Default::default();
        for &v in &self.train_views {
            for (o, i, j, t) in self.view_topo_terms(v, planes) {
                let e = by_id.entry(o.adjacency).or_insert(AdjacencyStats {
                    id: o.adjacency,
                    planes: [i.min(j), i.max(j)],
                    ..Default::default()
                });
                e.mu += t.mu;
                e.sigma2 += t.sigma2;
                e.w += t.w;
                e.observations += 1;
            }
        }
        by_id
            .into_values()
            .map(|mut a| {
                let k = a.observations as f64;
                a.mu /= k;
                a.sigma2 /= k;
                a.w /= k;
                a
            })
            .collect()
    }

    /// Per view (dataset order), the plane each pixel shows in the current model: the plane
    /// (after plane control) of the anchored Gaussian with the largest blending weight there,
    /// -1 where a free Gaussian wins or the render is less than half opaque. The images
    /// assembly re-observes the structure from (`observe`). Rendered on the CPU rasterizer
    /// whatever the backend, as it needs each pixel's contributors.
    pub fn plane_images(&self) -> Result<Vec<Vec<i32>>, TrainError> {
        let mut raster = crate::splat::CpuRasterizer::new();
        let opts = self.render_opts();
        let mut out = Vec::with_capacity(self.views.len());
        for view in &self.views {
            let alpha: Vec<f32> = raster
                .forward(&self.host, &view.camera, &opts)?
                .image
                .chunks_exact(crate::splat::IMAGE_CHANNELS)
                .map(|px| px[7])
                .collect();
            let labels = raster
                .dominant()
                .iter()
                .zip(&alpha)
                .map(|(&g, &a)| {
                    let p = self.plane_ids.get(g as usize).copied().unwrap_or(-1);
                    if a < 0.5 || p < 0 {
                        return -1;
                    }
                    resolve(&self.planes, p as usize).map_or(-1, |q| q as i32)
                })
                .collect();
            out.push(labels);
        }
        Ok(out)
    }

    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            iteration: self.iteration,
            stage: self.stage(),
            losses: self.last.losses,
            adjacencies: self.adjacency_stats(),
            gaussians: self.host.clone(),
            plane_ids: self.plane_ids.clone(),
            planes: self.planes.clone(),
        }
    }

    /// PSNR (dB) of each held-out view, in `eval_views` order.
    pub fn heldout_psnr(&mut self) -> Result<Vec<f64>, TrainError> {
        Ok(self
            .heldout_psnr_split()?
            .iter()
            .map(|p| p.all_db)
            .collect())
    }

    /// PSNR of each held-out view on all its pixels and on the pixels its initialization
    /// labelled with a plane (the init labels, not the resolved ones, so that the pixel set
    /// stays the same before and after training and between runs), in `eval_views` order.
    pub fn heldout_psnr_split(&mut self) -> Result<Vec<HeldoutPsnr>, TrainError> {
        let mut out = Vec::new();
        for v in self.eval_views.clone() {
            let img = self.render(v)?;
            let (target, labels) = (&self.views[v].target(), &self.views[v].plane_of_pixel);
            let planar = labels.iter().filter(|&&p| p >= 0).count();
            out.push(HeldoutPsnr {
                view: v,
                all_db: psnr_where(&img.rgb, target, |_| true).unwrap_or(120.0),
                plane_db: psnr_where(&img.rgb, target, |p| labels[p] >= 0),
                plane_share: planar as f64 / labels.len().max(1) as f64,
            });
        }
        Ok(out)
    }

    /// How far the planes moved from `before` (the same planes earlier, e.g. at the start):
    /// the turn of each active plane's normal and how far the centre of its Gaussians lies
    /// from the earlier plane (an offset change measured where the plane's content is, not at
    /// the world origin, where a small turn of a distant wall reads as metres).
    pub fn plane_motion(&self, before: &[PlaneState]) -> PlaneMotion {
        let pivots = self.plane_pivots();
        let (mut turns, mut shifts) = (Vec::new(), Vec::new());
        for ((now, old), c) in self.planes.iter().zip(before).zip(&pivots) {
            if !now.active {
                continue;
            }
            let (n0, n1) = (old.plane.normal, now.plane.normal);
            turns.push(n0.dot(n1).clamp(-1.0, 1.0).acos().to_degrees());
            shifts.push((n0.dot(*c) + old.plane.d).abs());
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        PlaneMotion {
            planes: turns.len(),
            mean_turn_deg: mean(&turns),
            max_turn_deg: max(&turns),
            mean_shift_m: mean(&shifts),
            max_shift_m: max(&shifts),
        }
    }

    /// Rendered depth and the camera of view `v` for metrics.
    pub fn camera(&self, v: usize) -> &Camera {
        &self.views[v].camera
    }

    /// Plane depth D_pi of view `v` from the current planes and labels.
    pub fn plane_depth(&self, v: usize) -> Vec<f32> {
        super::geo::plane_depth(
            &self.views[v].camera,
            &self.resolved_labels(v),
            &self.current_planes(),
        )
    }

    /// Whether every parameter (Gaussians and planes) is finite.
    pub fn all_finite(&self) -> bool {
        let h = &self.host;
        h.means.iter().flatten().all(|v| v.is_finite())
            && h.quats.iter().flatten().all(|v| v.is_finite())
            && h.log_scales.iter().flatten().all(|v| v.is_finite())
            && h.logit_opacities.iter().all(|v| v.is_finite())
            && h.sh.iter().all(|v| v.is_finite())
            && self.planes.iter().all(|p| p.plane.is_finite())
    }
}

/// One held-out view's PSNR (see `Trainer::heldout_psnr_split`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HeldoutPsnr {
    pub view: usize,
    pub all_db: f64,
    /// None when the view has no plane pixel.
    pub plane_db: Option<f64>,
    /// Share of the view's pixels with a plane label.
    pub plane_share: f64,
}

/// How far the active planes moved (see `Trainer::plane_motion`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlaneMotion {
    pub planes: usize,
    pub mean_turn_deg: f64,
    pub max_turn_deg: f64,
    pub mean_shift_m: f64,
    pub max_shift_m: f64,
}
