//! 3DGS densification and pruning on the host copy of the Gaussians: clone small and split
//! large Gaussians whose mean screen-space gradient is high, drop transparent and huge ones,
//! carry plane ids and Adam moments along (new Gaussians start with zero moments).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::Trainer;
use crate::splat::HostGrads;

impl Trainer {
    /// 3DGS densification (clone small, split large Gaussians with a high view-space gradient)
    /// and pruning (transparent or huge ones), keeping plane ids; returns (added, removed).
    pub(super) fn densify(&mut self, g: &HostGrads, image_side: usize) -> (usize, usize) {
        let c = self.config.clone();
        let n = self.host.len();
        let ndc = 0.5 * image_side as f32;
        let big = c.percent_dense * self.extent as f32;
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed ^ 0x5eed ^ self.iteration as u64);
        let mut clone = Vec::new();
        let mut split = Vec::new();
        for k in 0..n {
            let cnt = g.densify_count[k];
            if cnt <= 0.0 || g.densify_grad_norm[k] / cnt * ndc < c.densify_grad {
                continue;
            }
            let smax = self.host.log_scales[k]
                .iter()
                .fold(f32::MIN, |a, &b| a.max(b))
                .exp();
            if smax <= big {
                clone.push(k);
            } else {
                split.push(k);
            }
        }
        let budget = c.max_gaussians.saturating_sub(n);
        clone.truncate(budget);
        split.truncate(budget.saturating_sub(clone.len()));
        let mut is_split = vec![false; n];
        for &k in &split {
            is_split[k] = true;
        }
        let mut keep: Vec<usize> = (0..n)
            .into_par_iter()
            .filter(|&k| {
                let o = 1.0 / (1.0 + (-self.host.logit_opacities[k]).exp());
                let smax = self.host.log_scales[k]
                    .iter()
                    .fold(f32::MIN, |a, &b| a.max(b))
                    .exp();
                o >= c.prune_opacity
                    && smax < 0.1 * self.extent as f32
                    && !is_split[k]
                    && self.host.is_valid(k)
            })
            .collect();
        let kept = keep.len();
        // Most decisions late in the schedule change nothing: keep the Gaussians and their
        // moments where they are (copying them was 0.1 s a time at 140k Gaussians). A split
        // Gaussian is not kept, so all kept means none split and none pruned.
        if kept == n && clone.is_empty() {
            return (0, 0);
        }
        keep.extend(&clone);
        let first_split = keep.len();
        keep.extend(split.iter().flat_map(|&k| [k, k]));
        let mut host = self.host.select(&keep);
        let ids: Vec<i32> = keep.iter().map(|&k| self.plane_ids[k]).collect();
        for (s, &k) in split.iter().enumerate() {
            let q = self.host.quats[k];
            let rot = glam::Quat::from_xyzw(q[1], q[2], q[3], q[0]).normalize();
            let sc = self.host.log_scales[k].map(f32::exp);
            for j in 0..2 {
                let gi = first_split + 2 * s + j;
                let local = glam::Vec3::new(
                    sc[0] * rng.random_range(-1.0f32..1.0),
                    sc[1] * rng.random_range(-1.0f32..1.0),
                    sc[2] * rng.random_range(-1.0f32..1.0),
                );
                let m = glam::Vec3::from_array(host.means[gi]) + rot * local;
                host.means[gi] = m.to_array();
                for v in &mut host.log_scales[gi] {
                    *v -= 1.6f32.ln();
                }
            }
        }
        // New Gaussians start with zero moments (as 3DGS's concatenation does).
        let mut adam = self.adam.select(&keep);
        for a in [
            &mut adam.means,
            &mut adam.quats,
            &mut adam.scales,
            &mut adam.opacity,
            &mut adam.sh,
        ] {
            let wdt = a.width;
            a.m[kept * wdt..].fill(0.0);
            a.v[kept * wdt..].fill(0.0);
        }
        self.adam = adam;
        self.host = host;
        self.plane_ids = ids;
        (clone.len() + 2 * split.len(), n - kept)
    }
}
