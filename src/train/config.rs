//! Every weight, rate and count of the joint optimization, as one serde struct with the
//! defaults documented next to each field. Counts are fractions of `iters`, so a quick run keeps
//! the paper's shape (stage 2 starts at two thirds, plane control every third).

use serde::{Deserialize, Serialize};

use super::AnchorParams;

/// Which processor computes a loss (see `TrainConfig::geo_device`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LossDevice {
    #[default]
    Auto,
    Gpu,
    Cpu,
}

/// Which backend a training step runs on (see `TrainConfig::device`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    /// The GPU backend on a real GPU; the CPU backend on a CPU adapter or without one.
    #[default]
    Auto,
    /// wgpu compute kernels (on whatever adapter opened, a CPU one included).
    Gpu,
    /// The native CPU rasterizer and losses.
    Cpu,
}

impl Device {
    pub fn name(self) -> &'static str {
        match self {
            Device::Auto => "auto",
            Device::Gpu => "gpu",
            Device::Cpu => "cpu",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Where the step's pixel work runs (`--device`). `Auto` by default: a CPU adapter
    /// (lavapipe) runs compute shaders written for thousands of GPU threads, whose sorts,
    /// float atomics and barriers make it many times slower than the native CPU rasterizer
    /// (`topogs bench --speed` prints both).
    pub device: Device,
    /// Total iterations (the paper: 6000).
    pub iters: u32,
    pub seed: u64,
    /// Every K-th view (index % K == 0) is held out of training; 0 keeps all.
    pub holdout: usize,
    /// L_topo in stage 2 (off: the paper's "w/o Topo").
    pub topo: bool,
    /// L_geo (off: "w/o Geom").
    pub geo: bool,
    /// Share of the run in stage 1 (paper: 4k of 6k).
    pub stage1_fraction: f64,
    /// Whether the planes learn in stage 1 too (the paper's stage 1 optimizes L_geo, which
    /// reaches them). On by default since rendered depth is plane depth (`plane_depth`): with
    /// the splat centres' depth, biased toward the camera by front-to-back compositing on a
    /// slanted plane, L_geo carried that bias into the planes in stage 1 (demo room: their
    /// depth error rose from 0.83 to 1.04 cm over 200 steps), and planes learned in stage 2
    /// only. With the rates below, learning over the whole run is what lets a plane move by
    /// the degrees and centimetres a monocular prior leaves (see `lr_plane_normal`).
    pub planes_in_stage1: bool,
    /// Render depth as PGSR's unbiased depth (`splat::DepthMode::Plane`: each splat's depth at
    /// a pixel is where the pixel's ray meets the splat's plane) for L_geo and the metrics,
    /// instead of the splat centres' depth, which front-to-back compositing biases toward the
    /// camera on slanted surfaces. On by default: on the demo room at 1500 iterations the
    /// held-out rendered depth error is 0.84 cm with it and 1.00 cm without (the initial
    /// planes: 0.83 cm), PSNR 32.52 against 32.40 dB, the planes' depth 0.66 against 0.68 cm;
    /// at the default 6000 iterations the rendered depth error is 0.66 cm (initial planes:
    /// 0.82 cm) and the plane normal error 2.4 degrees (5.4 after init, and after 6000
    /// iterations with centre depth).
    pub plane_depth: bool,
    /// Where L_geo runs. L_rgb always runs on the GPU; L_geo needs a per-plane median, which
    /// the GPU takes by a radix select. `Auto` puts it on the GPU unless the adapter is a CPU
    /// (lavapipe), where the f64 CPU code on the read-back image is faster: on the demo room
    /// at 320x240 on two cores, the step's losses take 37 ms that way and 43 ms on the
    /// "GPU". On a real GPU the read-back and the CPU pass are what the GPU path saves.
    pub geo_device: LossDevice,
    /// D-SSIM share of L_rgb (3DGS: 0.2).
    pub ssim_weight: f32,
    /// L_rgb only on the pixels the initialization labelled with a plane (a per-pixel weight),
    /// so that clutter no plane explains pulls no Gaussian. Off by default: on the SUN3D study
    /// room (300 iterations) it gave 15.35 dB held-out PSNR on all pixels and 19.21 dB on the
    /// plane pixels, against 18.35 / 19.39 dB without it and 19.25 / 19.57 dB with free
    /// Gaussians on the pixels no plane holds (`AnchorParams::free_below_coverage`), and it
    /// moved the planes no differently.
    pub rgb_plane_pixels_only: bool,
    /// lambda_2 of the total: PGSR's 100 on the mean smallest scale (metres).
    pub scale_weight: f32,
    /// Weight of |D - D_pi| (metres) in L_geo: 1, so a centimetre costs about what a 1% colour
    /// error does.
    pub geo_depth_weight: f32,
    /// Weight of |N - N_pi|_1 in L_geo.
    pub geo_normal_weight: f32,
    /// L_geo's outlier rule (see `geo::GeoParams`): 3 times the plane's median residual in
    /// the view, and never under 1% of the depth, so a plane that starts centimetres off
    /// still sees all its own pixels.
    pub geo_outlier_factor: f64,
    pub geo_outlier_floor: f64,
    /// Huber joints of L_geo (see `geo::GeoParams`): 2 mm of depth and 0.01 of a normal
    /// component, well under the init planes' errors (about 1 cm and 1 degree) yet far above
    /// float32 rounding.
    pub geo_huber_depth: f64,
    pub geo_huber_normal: f64,
    /// lambda_4: L_topo is in pixels; 0.02 per pixel makes a 5 px misalignment weigh about a
    /// tenth of the photometric loss at its start.
    pub topo_weight: f32,
    /// tau of w_ij (paper: 50).
    pub topo_tau: f64,
    /// 3DGS learning rates; positions and plane offsets are multiplied by the scene extent.
    pub lr_position: f32,
    pub lr_position_final: f32,
    pub lr_sh_dc: f32,
    /// 3DGS: the DC rate / 20.
    pub lr_sh_rest: f32,
    pub lr_opacity: f32,
    pub lr_scale: f32,
    pub lr_rotation: f32,
    /// Plane normal (per component, renormalised; radians a step at most) and offset (times
    /// extent), decayed tenfold. Adam moves a parameter by up to its rate every step whatever
    /// the gradient's size, so these bound how far a plane can go: the earlier 5e-5 and 2e-5,
    /// from stage 2 on, let a 1500-step run turn a normal by 1.4 degrees at most, under the
    /// 5-7 degrees a monocular prior leaves, and training moved the planes by millimetres
    /// (mono_room: 0.18 degrees mean). 5e-4 and 1e-4 over the whole run turned them 3.6
    /// degrees mean on mono_room, the planes' depth error fell from 6.8 to 5.2 cm (6.6 before),
    /// and the full row of `bench --ablate` at 1500 iterations rose on every vertex and edge
    /// F-score of the four built-in rooms (README, "The paper's ablation").
    pub lr_plane_normal: f64,
    pub lr_plane_offset: f64,
    /// Densification window and period as shares of `iters` (3DGS: 500 to 15k every 100 of 30k).
    pub densify_from: f64,
    pub densify_until: f64,
    pub densify_every: f64,
    /// Threshold on the mean NDC gradient of the 2D mean. 3DGS uses 0.0002 for L_rgb alone;
    /// here the 2D means also carry L_geo's depth and normal gradients (about four times
    /// L_rgb's on the demo room at the start), and measured medians were 4e-4 (L_rgb only) and
    /// 1.5e-3 (with L_geo) right after initialization, so 3DGS's value splits nearly every
    /// Gaussian; 0.008 (about the 90th percentile then) densifies about a tenth.
    pub densify_grad: f32,
    /// Clone below / split above this share of the extent (3DGS: 0.01).
    pub percent_dense: f32,
    pub prune_opacity: f32,
    pub max_gaussians: usize,
    /// Plane control: merge two planes closer than this angle (degrees) and offset (share of
    /// the extent) whose Gaussians overlap; prune planes holding fewer Gaussians than this.
    pub merge_angle_deg: f64,
    pub merge_offset: f64,
    pub prune_min_gaussians: usize,
    /// Per-view pose corrections learned from L_rgb and L_geo (`poses`, `--pose-refine`;
    /// CPU backend only). Off by default: see `poses` and README for what it measured.
    pub pose_refine: bool,
    /// Adam rates of the corrections per visit of a view, radians and metres, decayed tenfold
    /// over the run: a view visited 150 times can move about a degree and 3 cm, a few times
    /// what initialization's refinement leaves.
    pub lr_pose_rotation: f64,
    pub lr_pose_translation: f64,
    /// Shares of the run between which the poses learn. From half way by default: while the
    /// anchored Gaussians still leave gaps, moving a camera toward the scene enlarges their
    /// footprints and covers them, and the poses follow that: on tracked_room's scene with
    /// its true poses and every Gaussian rate at zero, each camera moved 15-47 mm forward
    /// along its axis (median 31 mm) in 300 steps at ten times the rates; from half way, on
    /// the trained scene, the true poses moved 5 mm at those rates.
    pub pose_refine_from: f64,
    pub pose_refine_until: f64,
    /// A view whose correction would pass these stops there and is reported.
    pub pose_max_deg: f64,
    pub pose_max_m: f64,
    pub anchor: AnchorParams,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            device: Device::Auto,
            iters: 6000,
            seed: 0,
            holdout: 8,
            topo: true,
            geo: true,
            stage1_fraction: 2.0 / 3.0,
            planes_in_stage1: true,
            plane_depth: true,
            geo_device: LossDevice::Auto,
            ssim_weight: 0.2,
            rgb_plane_pixels_only: false,
            scale_weight: 100.0,
            geo_depth_weight: 1.0,
            geo_normal_weight: 0.1,
            geo_outlier_factor: 3.0,
            geo_outlier_floor: 0.01,
            geo_huber_depth: 0.002,
            geo_huber_normal: 0.01,
            topo_weight: 0.02,
            topo_tau: 50.0,
            lr_position: 1.6e-4,
            lr_position_final: 1.6e-6,
            lr_sh_dc: 2.5e-3,
            lr_sh_rest: 2.5e-3 / 20.0,
            lr_opacity: 0.05,
            lr_scale: 5e-3,
            lr_rotation: 1e-3,
            lr_plane_normal: 5e-4,
            lr_plane_offset: 1e-4,
            densify_from: 0.05,
            densify_until: 0.5,
            densify_every: 1.0 / 60.0,
            densify_grad: 8e-3,
            percent_dense: 0.01,
            prune_opacity: 0.005,
            max_gaussians: 300_000,
            merge_angle_deg: 5.0,
            merge_offset: 0.02,
            prune_min_gaussians: 8,
            pose_refine: false,
            lr_pose_rotation: 2e-4,
            lr_pose_translation: 4e-4,
            pose_refine_from: 0.5,
            pose_refine_until: 1.0,
            pose_max_deg: 3.0,
            pose_max_m: 0.15,
            anchor: AnchorParams::default(),
        }
    }
}

impl TrainConfig {
    /// L_geo's weights and outlier rule.
    pub fn geo_params(&self) -> super::geo::GeoParams {
        super::geo::GeoParams {
            depth_weight: self.geo_depth_weight,
            normal_weight: self.geo_normal_weight,
            outlier_factor: self.geo_outlier_factor,
            outlier_floor: self.geo_outlier_floor,
            huber_depth: self.geo_huber_depth,
            huber_normal: self.geo_huber_normal,
        }
    }

    /// First iteration of stage 2 (L_topo on).
    pub fn stage2_start(&self) -> u32 {
        (self.iters as f64 * self.stage1_fraction).round() as u32
    }

    /// First iteration at which the planes learn (see `planes_in_stage1`).
    pub fn planes_from(&self) -> u32 {
        if self.planes_in_stage1 {
            0
        } else {
            self.stage2_start()
        }
    }

    /// Whether adaptive plane control runs after iteration `it` (every third of the run).
    pub fn plane_control_at(&self, it: u32) -> bool {
        let third = (self.iters / 3).max(1);
        it > 0 && it.is_multiple_of(third) && it < self.iters
    }

    /// Whether densification and pruning run after iteration `it`.
    pub fn densify_at(&self, it: u32) -> bool {
        let n = self.iters as f64;
        // At least 10 steps of statistics per decision, so short runs do not split on noise.
        let every = ((n * self.densify_every).round() as u32).max(10);
        (it as f64) >= n * self.densify_from
            && (it as f64) <= n * self.densify_until
            && it.is_multiple_of(every)
            && it > 0
    }

    /// Active SH degree at `it`: one more band every tenth of the run (3DGS: every 1000 of 30k).
    pub fn sh_degree_at(&self, it: u32) -> u32 {
        let step = (self.iters / 10).max(1);
        (it / step).min(self.anchor.sh_degree)
    }

    /// Exponential decay from 1 to `final_ratio` over the run.
    pub fn decay(&self, it: u32, final_ratio: f64) -> f64 {
        let t = (it as f64 / self.iters.max(1) as f64).clamp(0.0, 1.0);
        final_ratio.powf(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_follows_iters() {
        let c = TrainConfig {
            iters: 60,
            ..Default::default()
        };
        assert_eq!(c.stage2_start(), 40);
        assert!(c.plane_control_at(20) && c.plane_control_at(40) && !c.plane_control_at(60));
        assert!(c.densify_at(10) && c.densify_at(30) && !c.densify_at(31) && !c.densify_at(3));
        assert_eq!(c.sh_degree_at(0), 0);
        assert_eq!(c.sh_degree_at(59), 3);
        assert!((c.decay(60, 0.01) - 0.01).abs() < 1e-12);
    }
}
