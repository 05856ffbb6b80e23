//! `Trainer`: the state of one joint optimization (Gaussians with their plane ids, planes,
//! Adam moments, schedule position) and `step`, one iteration on one training view: render,
//! losses, backward, Adam, and at their times densification and plane control. No global
//! state: the app owns one on a worker thread and shares the `GpuContext`.
//!
//! Parameters live on the CPU as the master copy. The pixel work (render, L_rgb, L_geo,
//! backward) runs on a `backend::Backend`: on the GPU backend the parameters are written to
//! the device each step, the losses run where the rendered image lies and the gradients are
//! read back once; on the CPU backend (`TrainConfig::device`, chosen by default where the only
//! adapter is a CPU one) the native rasterizer and the CPU losses work on the host copy.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::adam::{Adam, Adam64};
use super::backend::{Backend, LossInput};
use super::config::TrainConfig;
use super::planes::{control, resolve, ControlReport, PlaneState};
use super::poses::{PoseReport, ViewPose};
use super::topo::{topo_term, PlaneGrad, TopoTerm};
use super::{anchored_gaussians, TrainError};
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::model::geometry::Plane;
use crate::scene::{Camera, Dataset};
use crate::splat::{HostGaussians, RenderImages, RenderOptions};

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
    pub timings: StepTimings,
}

/// Wall-clock seconds of the parts of one step, for benchmarks and the progress line.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepTimings {
    /// Forward pass (queued; waited for only when profiling, else its GPU time shows up in
    /// the next stage that waits).
    pub render: f64,
    /// L_rgb and L_geo with their image gradients, on the GPU where they run there (their
    /// sums read back), else on the CPU after reading the image back (`pixel_losses`).
    pub losses: f64,
    /// Backward pass and reading the Gaussians' gradients back for Adam and densification.
    pub backward: f64,
    /// L_topo and Adam on Gaussians and planes.
    pub update: f64,
    /// Densification, pruning, plane control and the upload of the parameters.
    pub structure: f64,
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
    /// The photo as 8-bit RGB: a quarter of the f32 image the losses read, which is made
    /// for one view at a time (`target_into`); hundreds of views at 640x480 were a GB of f32.
    pub rgb: Vec<u8>,
    /// Init global plane per pixel (-1 none); resolved through plane control when used.
    pub plane_of_pixel: Vec<i32>,
    pub observations: Vec<Observation>,
}

impl ViewData {
    /// The photo as the losses read it, RGB in 0-1, into `out` (its buffer kept).
    pub fn target_into(&self, out: &mut Vec<f32>) {
        out.clear();
        out.par_extend(self.rgb.par_iter().map(|&c| c as f32 / 255.0));
    }

    pub fn target(&self) -> Vec<f32> {
        let mut t = Vec::new();
        self.target_into(&mut t);
        t
    }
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
    pub(super) backend: Backend,
    pub(super) config: TrainConfig,
    pub(super) views: Vec<ViewData>,
    pub(super) train_views: Vec<usize>,
    pub(super) eval_views: Vec<usize>,
    pub(super) host: HostGaussians,
    pub(super) plane_ids: Vec<i32>,
    pub(super) adam: GaussAdam,
    pub(super) planes: Vec<PlaneState>,
    pub(super) plane_adam: Adam64,
    pub(super) iteration: u32,
    pub(super) extent: f64,
    pub(super) last: StepStats,
    /// Wait for the GPU between the stages of a step so that `StepTimings` says where the
    /// time goes (`set_profiling`); off, a step waits only where it needs data back.
    pub(super) profiling: bool,
    /// (tile, Gaussian) pairs of the last step's forward.
    pub(super) last_intersections: u32,
    /// Each view's camera as the trainer was given it, and its learned correction
    /// (`poses`; empty without `TrainConfig::pose_refine`). `views[v].camera` is the two
    /// composed.
    pub(super) base_cameras: Vec<Camera>,
    pub(super) poses: Vec<ViewPose>,
    /// The f32 photo of the view the step trains on, kept between steps.
    pub(super) target: Vec<f32>,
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
    /// A trainer on the backend `config.device` picks: `gpu` is the GPU backend on `gpu` (an
    /// error without one), `cpu` the CPU backend, `auto` the GPU backend on a real GPU and
    /// the CPU backend on a CPU adapter or with none.
    pub fn new(
        gpu: impl Into<Option<GpuContext>>,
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
        // By view index, so that thousands of views are not searched once per view.
        let init_of_view: std::collections::HashMap<usize, &crate::init::ViewInit> =
            init.views.iter().rev().map(|x| (x.view, x)).collect();
        let views = dataset
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let vi = init_of_view.get(&i).copied();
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
                    rgb: v.image.as_raw().clone(),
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
                plane: Plane::new(p.plane.normal.normalize(), p.plane.d),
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
        let backend = Backend::new(gpu.into(), &config, &anchored.gaussians, max_px)?;
        if config.pose_refine && backend.kind() != "cpu" {
            return Err(TrainError::PoseRefineNeedsCpu);
        }
        let base_cameras: Vec<Camera> = dataset.views.iter().map(|v| v.camera).collect();
        let poses = if config.pose_refine {
            (0..base_cameras.len()).map(ViewPose::new).collect()
        } else {
            Vec::new()
        };
        let n = anchored.gaussians.len();
        let coeffs = anchored.gaussians.coeffs();
        Ok(Trainer {
            backend,
            extent: scene_extent(dataset),
            views,
            train_views,
            eval_views,
            adam: GaussAdam::new(n, coeffs),
            plane_adam: Adam64::new(4 * planes.len()),
            planes,
            host: anchored.gaussians,
            plane_ids: anchored.plane_ids,
            iteration: 0,
            last: StepStats::default(),
            config,
            profiling: false,
            target: Vec::new(),
            last_intersections: 0,
            base_cameras,
            poses,
        })
    }

    /// Replaces each view's adjacency observations (what L_topo fits the planes' lines to)
    /// with `structure`'s, whose plane ids must be this trainer's (`observe::reobserve` keeps
    /// them): stage 2 can then fit the planes to the boundaries the trained model renders
    /// instead of initialization's. Views `structure` does not have keep theirs.
    pub fn set_observations(&mut self, structure: &InitResult) {
        for vi in &structure.views {
            let Some(view) = self.views.get_mut(vi.view) else {
                continue;
            };
            if vi.skipped.is_some() {
                continue;
            }
            view.observations = vi
                .observations
                .iter()
                .filter(|o| o.planes.iter().all(|&p| p < self.planes.len()))
                .map(|o| Observation {
                    planes: o.planes,
                    adjacency: o.adjacency,
                    boundary: o.boundary.clone(),
                })
                .collect();
        }
    }

    /// Every view's camera as training uses it now (with its learned correction where
    /// `TrainConfig::pose_refine` is on; as given otherwise).
    pub fn cameras(&self) -> Vec<Camera> {
        self.views.iter().map(|v| v.camera).collect()
    }

    /// The learned pose corrections (None without `TrainConfig::pose_refine`).
    pub fn pose_report(&self) -> Option<PoseReport> {
        (!self.poses.is_empty()).then(|| PoseReport::new(&self.poses))
    }

    /// Puts `poses` (a checkpoint's) in place and the cameras they make.
    pub(super) fn set_poses(&mut self, poses: Vec<ViewPose>) {
        if poses.len() != self.base_cameras.len() {
            return;
        }
        for (v, p) in poses.iter().enumerate() {
            self.views[v].camera = p.apply(&self.base_cameras[v]);
        }
        self.poses = poses;
    }

    /// Whether this step corrects its view's pose (pose refinement on, inside its span).
    fn poses_learn(&self) -> bool {
        let c = &self.config;
        let from = (c.iters as f64 * c.pose_refine_from).round() as u32;
        let until = (c.iters as f64 * c.pose_refine_until).round() as u32;
        !self.poses.is_empty() && self.iteration >= from && self.iteration < until
    }

    /// One step of view `v`'s pose correction from the last backward's camera gradient.
    fn pose_update(&mut self, v: usize) {
        if !self.poses_learn() {
            return;
        }
        let c = &self.config;
        let Some(g) = self.backend.camera_grad() else {
            return;
        };
        let decay = c.decay(self.iteration, 0.1);
        let (lr_rot, lr_trans) = (c.lr_pose_rotation * decay, c.lr_pose_translation * decay);
        let bounds = (c.pose_max_deg, c.pose_max_m);
        self.poses[v].step(g, lr_rot, lr_trans, bounds);
        self.views[v].camera = self.poses[v].apply(&self.base_cameras[v]);
    }

    pub fn config(&self) -> &TrainConfig {
        &self.config
    }
    /// Splits the rasterizer's tile passes into chunks of about `budget` of GPU time, each
    /// waited for, so that a UI sharing the device's queue is not held up by a whole pass
    /// (the app's trainer thread sets this; None, the default, is fastest).
    pub fn set_time_slice(&mut self, budget: Option<std::time::Duration>) {
        if let Backend::Gpu(g) = &mut self.backend {
            g.raster.set_time_slice(budget);
        }
    }

    /// Per-stage waits (see `StepTimings`) and GPU timestamps (`stage_times`, where the
    /// adapter has them). Off by default: the waits cost time on every step.
    pub fn set_profiling(&mut self, on: bool) {
        self.profiling = on;
        if let Backend::Gpu(g) = &mut self.backend {
            g.raster.set_profiling(on);
        }
    }

    /// GPU time per rasterizer stage of the last step (None unless profiling on an adapter
    /// with timestamps). Blocks.
    pub fn stage_times(&self) -> Result<Option<crate::splat::StageTimes>, TrainError> {
        match &self.backend {
            Backend::Gpu(g) => Ok(g.raster.stage_times()?),
            Backend::Cpu(_) => Ok(None),
        }
    }

    /// (pixel, Gaussian) pairs the last step's forward walked (the CPU backend counts them).
    pub fn last_pairs(&self) -> Option<u64> {
        match &self.backend {
            Backend::Cpu(c) => Some(c.raster.last_pairs()),
            Backend::Gpu(_) => None,
        }
    }

    /// (tile, Gaussian) pairs the last step's forward produced.
    pub fn last_intersections(&self) -> u32 {
        self.last_intersections
    }

    /// The GPU context the trainer was given (None where none was; the CPU backend keeps
    /// one only for its name and memory counters).
    pub fn context(&self) -> Option<&GpuContext> {
        self.backend.context()
    }

    /// "cpu" or "gpu": the backend this trainer runs on.
    pub fn backend_kind(&self) -> &'static str {
        self.backend.kind()
    }

    /// The backend and what it runs on, for progress lines and reports.
    pub fn backend_description(&self) -> String {
        self.backend.describe()
    }

    /// The process's memory and, on the GPU backend, the device's buffer memory now.
    pub fn memory(&self) -> super::memory::MemorySample {
        match &self.backend {
            Backend::Gpu(g) => super::memory::sample(&g.ctx.device),
            Backend::Cpu(_) => super::memory::sample_process(),
        }
    }

    /// Waits for the trainer's queued device work (none on the CPU backend).
    pub fn wait(&self) -> Result<(), TrainError> {
        self.backend.wait()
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
    pub(super) fn current_planes(&self) -> Vec<Plane> {
        self.planes.iter().map(|p| p.plane).collect()
    }

    /// A view's plane per pixel after plane control.
    pub fn resolved_labels(&self, v: usize) -> Vec<i32> {
        // Each plane resolved once, not once a pixel (every step, 300k pixels at 640x480).
        let current: Vec<i32> = (0..self.planes.len())
            .map(|p| resolve(&self.planes, p).map_or(-1, |q| q as i32))
            .collect();
        self.views[v]
            .plane_of_pixel
            .par_iter()
            .map(|&p| {
                if p < 0 {
                    -1
                } else {
                    current.get(p as usize).copied().unwrap_or(-1)
                }
            })
            .collect()
    }

    pub(super) fn render_opts(&self) -> RenderOptions {
        RenderOptions {
            sh_degree: self.config.sh_degree_at(self.iteration),
            depth: if self.config.plane_depth {
                crate::splat::DepthMode::Plane
            } else {
                crate::splat::DepthMode::Centre
            },
            ..Default::default()
        }
    }

    /// Renders view `v` with the current state.
    pub fn render(&mut self, v: usize) -> Result<RenderImages, TrainError> {
        let opts = self.render_opts();
        self.backend
            .render(&self.host, &self.views[v].camera, &opts)
    }

    /// One iteration (see the module documentation), run on a thread of the rayon pool.
    ///
    /// Why on the pool: called from outside it, each of the step's parallel passes is a job
    /// injected into the pool while this thread sleeps until the job ends, two thread wakes a
    /// pass in which nothing computes; on a pool thread a pass is a fork the other threads
    /// steal from.
    pub fn step(&mut self) -> Result<StepStats, TrainError> {
        rayon::scope(|_| self.step_here())
    }

    fn step_here(&mut self) -> Result<StepStats, TrainError> {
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
        let mut timings = StepTimings::default();
        let mut clock = std::time::Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = std::time::Instant::now();
            *slot += (now - clock).as_secs_f64();
            clock = now;
        };
        if !self.host.is_empty() {
            self.last_intersections = self.backend.forward(&self.host, &cam, &opts)?;
            if self.profiling {
                self.backend.wait()?;
            }
            lap(&mut timings.render);
            self.pixel_losses(v, &mut losses, &mut plane_grads)?;
            lap(&mut timings.losses);
            // The camera's gradient costs a pass over the Gaussians: only when it is used.
            self.backend.set_camera_grad(self.poses_learn());
            host_grads = Some(self.backend.backward(&self.host)?);
            lap(&mut timings.backward);
            self.pose_update(v);
        }
        if stage == 2 {
            losses.topo = self.topo_into(v, &mut plane_grads) as f32;
        }
        let t = it + 1;
        if let Some(g) = &mut host_grads {
            losses.scale = self.gaussian_update(g, t);
        }
        if it >= self.config.planes_from() {
            self.plane_update(&plane_grads, t);
        }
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
            timings: StepTimings::default(),
        };
        lap(&mut timings.update);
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
        if let Some(g) = host_grads {
            self.backend.recycle(g);
        }
        self.backend.sync(&self.host, changed);
        lap(&mut timings.structure);
        stats.timings = timings;
        stats.gaussians = self.host.len();
        self.last = stats.clone();
        Ok(stats)
    }

    /// L_rgb and (when on) L_geo of view `v` on the last forward, on the backend.
    fn pixel_losses(
        &mut self,
        v: usize,
        losses: &mut Losses,
        plane_grads: &mut [PlaneGrad],
    ) -> Result<(), TrainError> {
        let labels = if self.config.geo {
            self.resolved_labels(v)
        } else {
            Vec::new()
        };
        let planes = self.current_planes();
        let view = &self.views[v];
        let mut target = std::mem::take(&mut self.target);
        view.target_into(&mut target);
        let weights: Option<Vec<f32>> = self.config.rgb_plane_pixels_only.then(|| {
            view.plane_of_pixel
                .iter()
                .map(|&p| if p >= 0 { 1.0 } else { 0.0 })
                .collect()
        });
        let input = LossInput {
            camera: &view.camera,
            target: &target,
            labels: &labels,
            planes: &planes,
            geo: self.config.geo.then(|| self.config.geo_params()),
            weights: weights.as_deref(),
            ssim_weight: self.config.ssim_weight,
        };
        let r = self.backend.pixel_losses(&input, losses, plane_grads);
        self.target = target;
        r
    }

    /// The topology term of each observation of view `v` whose two planes still exist and are
    /// distinct (plane control may have merged them), with the planes' current indices.
    pub(super) fn view_topo_terms<'a>(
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
}
