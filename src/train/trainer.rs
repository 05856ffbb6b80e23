//! `Trainer`: the state of one joint optimization (Gaussians with their plane ids, planes,
//! Adam moments, schedule position) and `step`, one iteration on one training view: render,
//! losses, backward, Adam, and at their times densification and plane control. No global
//! state: the app owns one on a worker thread and shares the `GpuContext`.
//!
//! Parameters live on the CPU as the master copy and are written to the GPU each step; the
//! rendered image and the gradients are read back once per step. The losses that touch
//! pixels run on the CPU (see `image_loss`); on lavapipe the GPU is the CPU anyway.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::adam::{Adam, Adam64};
use super::config::TrainConfig;
use super::geo::{geo_loss, GeoLoss};
use super::image_loss::{psnr, rgb_loss};
use super::planes::{control, resolve, ControlReport, PlaneState};
use super::topo::{topo_term, Plane, PlaneGrad, TopoTerm};
use super::{anchored_gaussians, TrainError};
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::scene::{Camera, Dataset};
use crate::splat::{
    GaussianBuffers, GaussianGrads, HostGaussians, HostGrads, Rasterizer, RenderImages,
    RenderOptions, IMAGE_CHANNELS,
};

/// Loss values of one step (each unweighted; `total` is the weighted sum).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    pub rgb: f32,
    pub l1: f32,
    pub ssim: f32,
    pub scale: f32,
    pub geo: f32,
    pub geo_depth_m: f32,
    pub geo_normal: f32,
    pub topo: f32,
    pub total: f32,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepStats {
    /// The iteration just done (0-based).
    pub iteration: u32,
    pub stage: u8,
    pub view: usize,
    pub losses: Losses,
    pub gaussians: usize,
    /// Set on the steps where plane control ran.
    pub plane_control: Option<ControlReport>,
    pub densified: Option<(usize, usize)>,
}

/// One adjacency's statistics, averaged over its observations in the training views.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AdjacencyStats {
    pub id: usize,
    /// Init plane ids as resolved now.
    pub planes: [usize; 2],
    pub mu: f64,
    pub sigma2: f64,
    pub w: f64,
    pub observations: usize,
}

/// What a viewer needs, cheap to clone and send to the UI thread.
#[derive(Clone, Debug, Default)]
pub struct Snapshot {
    pub iteration: u32,
    pub stage: u8,
    pub losses: Losses,
    pub adjacencies: Vec<AdjacencyStats>,
    pub gaussians: HostGaussians,
    pub plane_ids: Vec<i32>,
    pub planes: Vec<PlaneState>,
}

pub(super) struct Observation {
    pub planes: [usize; 2],
    pub adjacency: usize,
    pub boundary: Vec<[u32; 2]>,
}

pub(super) struct ViewData {
    pub camera: Camera,
    pub target: Vec<f32>,
    /// Init global plane per pixel (-1 none); resolved through plane control when used.
    pub plane_of_pixel: Vec<i32>,
    pub observations: Vec<Observation>,
}

pub(super) struct GaussAdam {
    pub means: Adam,
    pub quats: Adam,
    pub scales: Adam,
    pub opacity: Adam,
    pub sh: Adam,
}

impl GaussAdam {
    pub fn new(n: usize, coeffs: usize) -> Self {
        GaussAdam {
            means: Adam::new(3, n),
            quats: Adam::new(4, n),
            scales: Adam::new(3, n),
            opacity: Adam::new(1, n),
            sh: Adam::new(3 * coeffs, n),
        }
    }

    pub fn select(&self, old_from_new: &[usize]) -> Self {
        GaussAdam {
            means: self.means.select(old_from_new),
            quats: self.quats.select(old_from_new),
            scales: self.scales.select(old_from_new),
            opacity: self.opacity.select(old_from_new),
            sh: self.sh.select(old_from_new),
        }
    }
}

pub struct Trainer {
    pub(super) ctx: GpuContext,
    pub(super) raster: Rasterizer,
    pub(super) config: TrainConfig,
    pub(super) views: Vec<ViewData>,
    pub(super) train_views: Vec<usize>,
    pub(super) eval_views: Vec<usize>,
    pub(super) host: HostGaussians,
    pub(super) plane_ids: Vec<i32>,
    pub(super) buffers: GaussianBuffers,
    pub(super) grads: GaussianGrads,
    pub(super) adam: GaussAdam,
    pub(super) planes: Vec<PlaneState>,
    pub(super) plane_adam: Adam64,
    pub(super) iteration: u32,
    pub(super) extent: f64,
    pub(super) last: StepStats,
    pub(super) upstream: wgpu::Buffer,
}

fn split_views(n: usize, holdout: usize) -> (Vec<usize>, Vec<usize>) {
    let eval: Vec<usize> = if holdout > 0 && n > 1 {
        (0..n).filter(|i| i % holdout == 0).collect()
    } else {
        Vec::new()
    };
    let train: Vec<usize> = (0..n).filter(|i| !eval.contains(i)).collect();
    if train.is_empty() {
        // Holding out every view leaves nothing to learn from: train on all, evaluate none.
        return ((0..n).collect(), Vec::new());
    }
    (train, eval)
}

/// 3DGS's scene extent: 1.1 times the largest distance of a camera from their mean (at least
/// 1 m, so one view or a tight cluster still gets sensible rates).
fn scene_extent(ds: &Dataset) -> f64 {
    let n = ds.views.len().max(1) as f64;
    let mean = ds.views.iter().map(|v| v.camera.center()).sum::<DVec3>() / n;
    let r = ds
        .views
        .iter()
        .map(|v| (v.camera.center() - mean).length())
        .fold(0.0, f64::max);
    (1.1 * r).max(1.0)
}

impl Trainer {
    pub fn new(
        ctx: GpuContext,
        dataset: &Dataset,
        init: &InitResult,
        config: TrainConfig,
    ) -> Result<Self, TrainError> {
        if dataset.views.is_empty() {
            return Err(TrainError::NoViews(dataset.name.clone()));
        }
        let (train_views, eval_views) = split_views(dataset.views.len(), config.holdout);
        // Held-out views contribute no Gaussians (their colours would leak into the test).
        let mut anchor_init = init.clone();
        for v in &mut anchor_init.views {
            if eval_views.contains(&v.view) {
                v.skipped = Some("held out".into());
            }
        }
        let anchored = anchored_gaussians(dataset, &anchor_init, &config.anchor);
        let views = dataset
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let vi = init.views.iter().find(|x| x.view == i);
                let n = (v.image.width() * v.image.height()) as usize;
                let plane_of_pixel = match vi {
                    Some(vi) if vi.skipped.is_none() && vi.labels.len() == n => vi.plane_labels(),
                    _ => vec![-1; n],
                };
                let observations = vi
                    .map(|vi| {
                        vi.observations
                            .iter()
                            .map(|o| Observation {
                                planes: o.planes,
                                adjacency: o.adjacency,
                                boundary: o.boundary.clone(),
                            })
                            .collect()
                    })
                    .unwrap_or_default();
                ViewData {
                    camera: v.camera,
                    target: v.image.as_raw().iter().map(|&c| c as f32 / 255.0).collect(),
                    plane_of_pixel,
                    observations,
                }
            })
            .collect();
        let planes: Vec<PlaneState> = init
            .planes
            .iter()
            .map(|p| PlaneState {
                id: p.id,
                normal: DVec3::from_array(p.normal).normalize().to_array(),
                d: p.d,
                active: true,
                merged_into: None,
            })
            .collect();
        let max_px = dataset
            .views
            .iter()
            .map(|v| (v.image.width() * v.image.height()) as u64)
            .max()
            .unwrap_or(1);
        let upstream = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("train upstream"),
            size: (4 * IMAGE_CHANNELS as u64 * max_px).max(16),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let buffers = GaussianBuffers::upload(&ctx, &anchored.gaussians);
        let grads = GaussianGrads::new(&ctx, &buffers);
        let n = anchored.gaussians.len();
        let coeffs = anchored.gaussians.coeffs();
        Ok(Trainer {
            raster: Rasterizer::new(&ctx),
            ctx,
            extent: scene_extent(dataset),
            views,
            train_views,
            eval_views,
            adam: GaussAdam::new(n, coeffs),
            plane_adam: Adam64::new(4 * planes.len()),
            planes,
            host: anchored.gaussians,
            plane_ids: anchored.plane_ids,
            buffers,
            grads,
            iteration: 0,
            last: StepStats::default(),
            upstream,
            config,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }
    pub fn iteration(&self) -> u32 {
        self.iteration
    }
    pub fn done(&self) -> bool {
        self.iteration >= self.config.iters
    }
    pub fn extent(&self) -> f64 {
        self.extent
    }
    pub fn eval_views(&self) -> &[usize] {
        &self.eval_views
    }
    pub fn train_views(&self) -> &[usize] {
        &self.train_views
    }
    pub fn gaussians(&self) -> &HostGaussians {
        &self.host
    }
    pub fn plane_ids(&self) -> &[i32] {
        &self.plane_ids
    }
    pub fn planes(&self) -> &[PlaneState] {
        &self.planes
    }

    /// 1 before `stage2_start` (or always, without L_topo), 2 after.
    pub fn stage(&self) -> u8 {
        if self.config.topo && self.iteration >= self.config.stage2_start() {
            2
        } else {
            1
        }
    }

    /// The training view of iteration `it`: a seeded shuffle per pass over the views.
    fn view_at(&self, it: u32) -> usize {
        let n = self.train_views.len();
        let epoch = it as usize / n;
        let mut order: Vec<usize> = self.train_views.clone();
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.config.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9));
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        order[it as usize % n]
    }

    /// Current planes as `Plane`s, indexed by init id (inactive ones included, unused).
    fn current_planes(&self) -> Vec<Plane> {
        self.planes.iter().map(|p| p.plane()).collect()
    }

    /// A view's plane per pixel after plane control.
    pub fn resolved_labels(&self, v: usize) -> Vec<i32> {
        self.views[v]
            .plane_of_pixel
            .iter()
            .map(|&p| {
                if p < 0 {
                    -1
                } else {
                    resolve(&self.planes, p as usize).map_or(-1, |q| q as i32)
                }
            })
            .collect()
    }

    fn render_opts(&self) -> RenderOptions {
        RenderOptions {
            sh_degree: self.config.sh_degree_at(self.iteration),
            ..Default::default()
        }
    }

    /// Renders view `v` with the current state.
    pub fn render(&mut self, v: usize) -> Result<RenderImages, TrainError> {
        let opts = self.render_opts();
        let out = self
            .raster
            .forward(&self.buffers, &self.views[v].camera, &opts)?;
        Ok(out.read(&self.ctx)?)
    }

    /// One iteration (see the module documentation).
    pub fn step(&mut self) -> Result<StepStats, TrainError> {
        let it = self.iteration;
        let stage = self.stage();
        let v = self.view_at(it);
        let opts = self.render_opts();
        let cam = self.views[v].camera;
        let (w, h) = (
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
        let mut losses = Losses::default();
        let mut plane_grads = vec![PlaneGrad::default(); self.planes.len()];
        let mut host_grads = None;
        if !self.host.is_empty() {
            let out = self.raster.forward(&self.buffers, &cam, &opts)?;
            let image: Vec<f32> = bytemuck::pod_collect_to_vec(&crate::gpu::read_buffer(
                &self.ctx,
                &out.image,
                0,
                (4 * IMAGE_CHANNELS * w * h) as u64,
            )?);
            let mut upstream = vec![0.0f32; image.len()];
            let rgb: Vec<f32> = image
                .chunks_exact(IMAGE_CHANNELS)
                .flat_map(|p| [p[0], p[1], p[2]])
                .collect();
            let mut g_rgb = vec![0.0f32; rgb.len()];
            let l = rgb_loss(
                &rgb,
                &self.views[v].target,
                w,
                h,
                self.config.ssim_weight,
                Some((&mut g_rgb, 1.0)),
            );
            losses.rgb = l.loss;
            losses.l1 = l.l1;
            losses.ssim = l.ssim;
            for (p, g) in g_rgb.chunks_exact(3).enumerate() {
                upstream[p * IMAGE_CHANNELS..p * IMAGE_CHANNELS + 3].copy_from_slice(g);
            }
            if self.config.geo {
                let labels = self.resolved_labels(v);
                let planes = self.current_planes();
                let g: GeoLoss = geo_loss(
                    &cam,
                    &labels,
                    &planes,
                    &image,
                    self.config.geo_depth_weight,
                    self.config.geo_normal_weight,
                    1.0,
                    &mut upstream,
                    &mut plane_grads,
                );
                losses.geo = g.loss;
                losses.geo_depth_m = g.depth;
                losses.geo_normal = g.normal;
            }
            self.ctx
                .queue
                .write_buffer(&self.upstream, 0, bytemuck::cast_slice(&upstream));
            self.raster
                .backward(&self.buffers, &self.upstream, &self.grads)?;
            host_grads = Some(self.grads.read(&self.ctx)?);
        }
        if stage == 2 {
            losses.topo = self.topo_into(v, &mut plane_grads) as f32;
        }
        let t = it + 1;
        if let Some(g) = &host_grads {
            losses.scale = self.gaussian_update(g, t);
        }
        self.plane_update(&plane_grads, t);
        losses.total = losses.rgb
            + self.config.scale_weight * losses.scale
            + if self.config.geo { losses.geo } else { 0.0 }
            + self.config.topo_weight * losses.topo;
        self.iteration += 1;
        let mut stats = StepStats {
            iteration: it,
            stage,
            view: v,
            losses,
            gaussians: self.host.len(),
            plane_control: None,
            densified: None,
        };
        let mut changed = false;
        if let (Some(g), true) = (&host_grads, self.config.densify_at(self.iteration)) {
            stats.densified = Some(self.densify(g, w.max(h)));
            changed = true;
        }
        if self.config.plane_control_at(self.iteration) {
            stats.plane_control = Some(control(
                &mut self.planes,
                &self.host.means,
                &mut self.plane_ids,
                self.config.merge_angle_deg,
                self.config.merge_offset * self.extent,
                self.config.prune_min_gaussians,
            ));
        }
        if changed {
            self.rebuild_buffers();
        } else {
            self.write_params();
        }
        stats.gaussians = self.host.len();
        self.last = stats.clone();
        Ok(stats)
    }

    /// The topology term of each observation of view `v` whose two planes still exist and are
    /// distinct (plane control may have merged them), with the planes' current indices.
    fn view_topo_terms<'a>(
        &'a self,
        v: usize,
        planes: &'a [Plane],
    ) -> impl Iterator<Item = (&'a Observation, usize, usize, TopoTerm)> + 'a {
        self.views[v].observations.iter().filter_map(move |o| {
            let i = resolve(&self.planes, o.planes[0])?;
            let j = resolve(&self.planes, o.planes[1])?;
            if i == j {
                return None;
            }
            let t = topo_term(
                &self.views[v].camera,
                planes[i],
                planes[j],
                &o.boundary,
                self.config.topo_tau,
            )?;
            Some((o, i, j, t))
        })
    }

    /// Adds lambda_4 dL_topo/d(plane) of view `v` into `grads`; returns L_topo (pixels).
    fn topo_into(&self, v: usize, grads: &mut [PlaneGrad]) -> f64 {
        let planes = self.current_planes();
        let mut loss = 0.0;
        let lam = self.config.topo_weight as f64;
        for (_, i, j, term) in self.view_topo_terms(v, &planes) {
            loss += term.w * term.mu;
            let s = lam * term.w;
            grads[i] += PlaneGrad {
                n: term.dmu_di.n * s,
                d: term.dmu_di.d * s,
            };
            grads[j] += PlaneGrad {
                n: term.dmu_dj.n * s,
                d: term.dmu_dj.d * s,
            };
        }
        loss
    }

    /// Adam on every Gaussian group, with L_scale's gradient added; returns L_scale.
    fn gaussian_update(&mut self, g: &HostGrads, t: u32) -> f32 {
        let c = &self.config;
        let n = self.host.len();
        let pos_lr = (c.lr_position as f64
            * self.extent
            * c.decay(self.iteration, (c.lr_position_final / c.lr_position) as f64))
            as f32;
        let mut scale_grads: Vec<f32> = g.log_scales.iter().flatten().copied().collect();
        let mut scale_sum = 0.0f64;
        for (k, s) in self.host.log_scales.iter().enumerate() {
            let (m, &v) = s
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .expect("three scales");
            scale_sum += v.exp() as f64;
            scale_grads[3 * k + m] += c.scale_weight * v.exp() / n as f32;
        }
        self.adam.means.step(
            bytemuck::cast_slice_mut(&mut self.host.means),
            bytemuck::cast_slice(&g.means),
            t,
            |_| pos_lr,
        );
        self.adam.quats.step(
            bytemuck::cast_slice_mut(&mut self.host.quats),
            bytemuck::cast_slice(&g.quats),
            t,
            |_| c.lr_rotation,
        );
        self.adam.scales.step(
            bytemuck::cast_slice_mut(&mut self.host.log_scales),
            &scale_grads,
            t,
            |_| c.lr_scale,
        );
        self.adam.opacity.step(
            &mut self.host.logit_opacities,
            &g.logit_opacities,
            t,
            |_| c.lr_opacity,
        );
        let per = 3 * self.host.coeffs();
        let (dc, rest) = (c.lr_sh_dc, c.lr_sh_rest);
        self.adam.sh.step(&mut self.host.sh, &g.sh, t, |i| {
            if i % per < 3 {
                dc
            } else {
                rest
            }
        });
        // Flat Gaussians must stay renderable: a floor on the log scales.
        for s in self.host.log_scales.iter_mut().flatten() {
            *s = s.max(-16.0);
        }
        (scale_sum / n.max(1) as f64) as f32
    }

    fn plane_update(&mut self, grads: &[PlaneGrad], t: u32) {
        let c = &self.config;
        let decay = c.decay(self.iteration, 0.1);
        let mut params: Vec<f64> = Vec::with_capacity(4 * self.planes.len());
        let mut g: Vec<f64> = Vec::with_capacity(4 * self.planes.len());
        for (p, gr) in self.planes.iter().zip(grads) {
            let n = DVec3::from_array(p.normal);
            // Only the tangential part moves a unit normal.
            let gn = gr.n - n * gr.n.dot(n);
            params.extend_from_slice(&[p.normal[0], p.normal[1], p.normal[2], p.d]);
            g.extend_from_slice(&[gn.x, gn.y, gn.z, gr.d]);
        }
        let (ln, ld) = (
            c.lr_plane_normal * decay,
            c.lr_plane_offset * self.extent * decay,
        );
        self.plane_adam
            .step(&mut params, &g, t, |i| if i % 4 == 3 { ld } else { ln });
        for (k, p) in self.planes.iter_mut().enumerate() {
            let a = &params[4 * k..4 * k + 4];
            let n = DVec3::new(a[0], a[1], a[2]);
            // Pruned and merged planes keep their last values; they take no part any more.
            if !p.active || n.length() <= 1e-6 || !n.is_finite() || !a[3].is_finite() {
                continue;
            }
            p.normal = n.normalize().to_array();
            p.d = a[3];
        }
    }

    fn write_params(&self) {
        let q = &self.ctx.queue;
        let b = &self.buffers;
        if self.host.is_empty() {
            return;
        }
        q.write_buffer(&b.means, 0, bytemuck::cast_slice(&self.host.means));
        q.write_buffer(&b.quats, 0, bytemuck::cast_slice(&self.host.quats));
        q.write_buffer(
            &b.log_scales,
            0,
            bytemuck::cast_slice(&self.host.log_scales),
        );
        q.write_buffer(
            &b.logit_opacities,
            0,
            bytemuck::cast_slice(&self.host.logit_opacities),
        );
        q.write_buffer(&b.sh, 0, bytemuck::cast_slice(&self.host.sh));
    }

    pub(super) fn rebuild_buffers(&mut self) {
        self.buffers = GaussianBuffers::upload(&self.ctx, &self.host);
        self.grads = GaussianGrads::new(&self.ctx, &self.buffers);
    }

    /// Per-adjacency mu / sigma2 / w over the training views with the current planes.
    pub fn adjacency_stats(&self) -> Vec<AdjacencyStats> {
        let planes = self.current_planes();
        let mut by_id: std::collections::BTreeMap<usize, AdjacencyStats> = Default::default();
        for &v in &self.train_views {
            for (o, i, j, t) in self.view_topo_terms(v, &planes) {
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

/// The pixel ray's depth to a plane, for metrics (None behind or parallel).
pub fn ray_plane_depth(cam: &Camera, x: usize, y: usize, n: DVec3, d: f64) -> Option<f64> {
    let (o, r) = cam.ray_world(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
    let den = n.dot(r);
    let t = -(n.dot(o) + d) / den;
    (den.abs() > 1e-9 && t.is_finite() && t > 1e-3).then_some(t)
}
