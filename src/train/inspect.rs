//! What a trainer reports about its state without changing it: per-adjacency mu / sigma2 / w,
//! the viewer's snapshot, held-out PSNR, plane depth and the finiteness check.

use super::image_loss::psnr;
use super::topo::Plane;
use super::trainer::{AdjacencyStats, Snapshot, Trainer};
use super::TrainError;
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
        let mut out = Vec::new();
        for v in self.eval_views.clone() {
            let img = self.render(v)?;
            out.push(psnr(&img.rgb, &self.views[v].target));
        }
        Ok(out)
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
            && self
                .planes
                .iter()
                .all(|p| p.normal.iter().all(|v| v.is_finite()) && p.d.is_finite())
    }
}
