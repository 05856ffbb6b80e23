//! The differentiable rasterizer on the CPU: the same rules as the WGSL kernels (gsplat's
//! classic rules, DESIGN section 3), in f32, laid out for a few CPU cores instead of thousands
//! of GPU threads. Where the GPU path radix-sorts every (tile, Gaussian) key, this one sorts
//! the visible Gaussians by depth once and bins them into tiles in that order; where the GPU
//! sums gradients with float atomics, each worker here sums into its own buffer and the
//! per-intersection gradients are added per Gaussian in tile order, so the sums come out the
//! same, bit for bit, whatever the thread count and timing.
//!
//! A forward pass: projection per Gaussian in parallel (rayon), the depth sort, the binning,
//! then compositing per band of tile rows in parallel, each tile's splats copied into a
//! contiguous list first (kept: the backward reads the same lists). It keeps, per pixel, the
//! final transmittance and the length of the contributing run for the backward. A backward
//! pass: the tiles, in parallel, walk each pixel's run back to front into the tile's own
//! stretch of a per-intersection gradient list;
//! then each Gaussian, in parallel, adds its intersections' gradients in tile order (the
//! binning records where they are) and the projection's chain rule runs on the sum. The
//! camera gradient is summed over fixed chunks of Gaussians, the chunks added in order, and
//! only when asked for (`set_camera_grad`: a trainer whose poses do not learn skips it).
//! Every buffer is kept between calls, so a trainer's steps allocate nothing once the sizes
//! settle.
//!
//! The pixel loops come in two kernels (`Kernel`): a group of lanes at once (`lanes`, the
//! default: sixteen, a whole tile row, run compiled for AVX-512 where the CPU has it, through
//! `simd::avx512`; eight compiled for AVX2 where it has that, through `simd::avx2`; four
//! otherwise) and one pixel at a time (`composite`, the reference the tests hold the lanes
//! to).
//!
//! ```no_run
//! # use topogs::{splat::*, scene::Camera};
//! # fn demo(host: &HostGaussians, cam: &Camera, upstream: &[f32]) -> Result<(), RasterError> {
//! let mut raster = CpuRasterizer::new();
//! let mut grads = HostGrads::default();
//! let out = raster.forward(host, cam, &RenderOptions::default())?;
//! // `out.image` is [H*W][8] f32 (r g b depth nx ny nz alpha), as the GPU path's buffer.
//! raster.backward(host, upstream, &mut grads)?;
//! # Ok(()) }
//! ```

mod backward;
mod bin;
mod composite;
mod depth_sort;
mod lanes;
mod project;

use glam::{Vec3, Vec4};
use rayon::prelude::*;

use self::composite::{Contrib, PixelState, RowSpans, TileSplat};
use self::lanes::F4;
use self::project::{project, Grad2d, Params, Shape, Splat, View};
use super::{
    CameraGrad, DisplayChannel, HostGaussians, RasterError, RenderImages, RenderOptions,
    IMAGE_CHANNELS,
};
use crate::gpu::TILE_SIZE;
use crate::scene::Camera;
use crate::simd::on_kernel_lanes;

/// A forward pass's result, borrowed from the rasterizer until its next call.
#[derive(Clone, Copy, Debug)]
pub struct CpuOutput<'a> {
    pub width: u32,
    pub height: u32,
    /// [H*W][8] f32: r g b, expected depth, normal, alpha (see [`IMAGE_CHANNELS`]).
    pub image: &'a [f32],
    /// (tile, Gaussian) pairs this view produced.
    pub num_intersections: u32,
}

impl CpuOutput<'_> {
    pub fn images(&self) -> RenderImages {
        RenderImages::from_interleaved(self.width, self.height, self.image)
    }
}

/// Gaussians per chunk of the camera gradient's sum: a fixed partition, so that its rounding
/// does not depend on how rayon split the work.
const CAMERA_GRAD_CHUNK: usize = 1024;

/// How the pixel loops run: a group of pixels at once (the forward records each group's
/// contributing splats for the backward), or one pixel at a time, the reference the lanes are
/// tested against (it keeps each pixel's contributors).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Kernel {
    /// The default: the widest of `Lanes16`, `Lanes8` and `Lanes4` that the CPU runs, or
    /// the one `TOPOGS_LANES` names.
    #[default]
    Lanes,
    /// Four lanes (SSE2 or NEON, or AVX where the build assumes it).
    Lanes4,
    /// Eight lanes, run compiled for AVX2; `Lanes4` where the CPU has no AVX2.
    Lanes8,
    /// Sixteen lanes, a whole tile row, run compiled for AVX-512; `Lanes8` where the CPU
    /// has no AVX-512 (and `Lanes4` where it has no AVX2 either).
    Lanes16,
    Scalar,
}

impl Kernel {
    /// The kernel that runs on this CPU: `Lanes` is the widest it runs
    /// (`simd::widest_lanes`, which `TOPOGS_LANES` can narrow); `Lanes16` is `Lanes16` where
    /// it has AVX-512 and like `Lanes8` elsewhere, which is `Lanes8` where it has AVX2 and
    /// `Lanes4` elsewhere.
    pub fn resolve(self) -> Kernel {
        match self {
            Kernel::Lanes => match crate::simd::widest_lanes() {
                16 => Kernel::Lanes16,
                8 => Kernel::Lanes8,
                _ => Kernel::Lanes4,
            },
            Kernel::Lanes16 if crate::simd::has_avx512() => Kernel::Lanes16,
            Kernel::Lanes16 | Kernel::Lanes8 if crate::simd::has_avx2() => Kernel::Lanes8,
            Kernel::Lanes16 | Kernel::Lanes8 => Kernel::Lanes4,
            k => k,
        }
    }

    /// Pixels a resolved kernel composites at once (1 for `Scalar`).
    pub fn width(self) -> usize {
        match self {
            Kernel::Lanes16 => 16,
            Kernel::Lanes8 => 8,
            Kernel::Lanes4 => 4,
            Kernel::Scalar => 1,
            Kernel::Lanes => self.resolve().width(),
        }
    }
}

/// See the module documentation.
pub struct CpuRasterizer {
    kernel: Kernel,
    /// Whether a backward sums the camera's pose gradient.
    camera_grads: bool,
    view: Option<View>,
    count: usize,
    feature_normals: Vec<[f32; 3]>,
    splats: Vec<Splat>,
    /// What the chain rule reads again of each visible Gaussian's projection.
    shapes: Vec<Shape>,
    /// Each Gaussian's tile rectangle [x0, y0, x1, y1) (empty when culled), and its splat's
    /// depth bits where it is visible, 0 where not (a visible depth is over the near plane,
    /// which is positive): the binning's keys without a read of the 80-byte splats.
    rects: Vec<[u32; 4]>,
    visible: Vec<u32>,
    /// (depth bits << 32 | Gaussian id) of the visible Gaussians, sorted.
    depth_order: Vec<u64>,
    /// The depth sort's other buffer.
    depth_scratch: Vec<u64>,
    /// Tile t's splats are `isect[tile_start[t]..tile_start[t + 1]]`, front to back.
    tile_start: Vec<u32>,
    isect: Vec<u32>,
    /// The binning's next free slot per tile, a row of tiles for each part of the depth order.
    cursor: Vec<u32>,
    /// Gaussian i's intersections are `isect` slots `isect_of[gauss_start[i]..gauss_start[i + 1]]`,
    /// in tile order: the backward sums them in that order.
    gauss_start: Vec<u32>,
    isect_of: Vec<u32>,
    /// Each intersection's splat as the pixel loops read it (the `isect` layout): written by
    /// the forward, read again by the backward.
    tile_splats: Vec<TileSplat>,
    /// The backward's gradient per intersection (the `isect` layout).
    isect_grads: Vec<Grad2d>,
    image: Vec<f32>,
    /// The last display render's (channel, alpha) per pixel.
    display: Vec<[f32; 4]>,
    state: Vec<PixelState>,
    /// The row spans of the tile being composited, one per band of tile rows.
    band_scratch: Vec<RowSpans>,
    /// Each band's pixels' contributors, in pixel order (`PixelState::first`, `count`;
    /// the scalar kernel), or its groups' events (the lanes kernels, four or eight).
    band_contribs: Vec<Vec<Contrib>>,
    band_events: Vec<lanes::BandEvents>,
    grad2d: Vec<Grad2d>,
    /// Seconds the last forward and backward spent in each phase (`phase_times`).
    phases: PhaseTimes,
    /// The last backward's gradient with respect to the camera's pose, and the part of it
    /// that came through the splats' own depths.
    camera_grad: CameraGrad,
    camera_grad_depth: CameraGrad,
}

/// Seconds the last forward and backward spent in each of their phases: what `bench
/// --speed` reports of the kernels beside their whole time.
#[derive(Clone, Copy, Debug, Default)]
pub struct PhaseTimes {
    /// Forward: the projection of every Gaussian, the depth sort and tile binning, the tile
    /// passes.
    pub project: f64,
    pub bin: f64,
    pub tiles: f64,
    /// Backward: the tile passes, each Gaussian's sum of its intersections, the projection's
    /// chain rule.
    pub back_tiles: f64,
    pub back_sums: f64,
    pub back_project: f64,
}

/// The seconds `f` took (a phase of `PhaseTimes`).
fn seconds(f: impl FnOnce()) -> f64 {
    let clock = std::time::Instant::now();
    f();
    clock.elapsed().as_secs_f64()
}

/// The tile lists of one band of tile rows (see `CpuRasterizer::for_each_band`).
struct BandTiles<'a> {
    ty: u32,
    /// Where the band's first tile starts in the `isect` layout.
    base: usize,
    /// `tile_start` of the band's tiles and the next band's first.
    starts: &'a [u32],
    splats: &'a [TileSplat],
}

impl BandTiles<'_> {
    /// Each tile's column and splats, front to back.
    fn tiles(&self) -> impl Iterator<Item = (u32, &[TileSplat])> {
        self.starts.windows(2).enumerate().map(|(tx, s)| {
            let (a, b) = (s[0] as usize - self.base, s[1] as usize - self.base);
            (tx as u32, &self.splats[a..b])
        })
    }
}

impl Default for CpuRasterizer {
    fn default() -> Self {
        Self::with_kernel(Kernel::default())
    }
}

impl CpuRasterizer {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn with_kernel(kernel: Kernel) -> Self {
        CpuRasterizer {
            kernel: kernel.resolve(),
            camera_grads: true,
            view: None,
            count: 0,
            feature_normals: Vec::new(),
            splats: Vec::new(),
            shapes: Vec::new(),
            rects: Vec::new(),
            visible: Vec::new(),
            depth_order: Vec::new(),
            depth_scratch: Vec::new(),
            tile_start: Vec::new(),
            isect: Vec::new(),
            cursor: Vec::new(),
            gauss_start: Vec::new(),
            isect_of: Vec::new(),
            tile_splats: Vec::new(),
            isect_grads: Vec::new(),
            image: Vec::new(),
            display: Vec::new(),
            state: Vec::new(),
            band_scratch: Vec::new(),
            band_contribs: Vec::new(),
            band_events: Vec::new(),
            grad2d: Vec::new(),
            phases: PhaseTimes::default(),
            camera_grad: CameraGrad::default(),
            camera_grad_depth: CameraGrad::default(),
        }
    }

    /// Whether backwards sum the gradient with respect to the camera's pose (on by default;
    /// off, `camera_grad` reads zero).
    pub fn set_camera_grad(&mut self, on: bool) {
        self.camera_grads = on;
    }

    /// Sets the per-Gaussian normals that [`super::NormalMode::Feature`] composites.
    pub fn set_feature_normals(&mut self, normals: &[[f32; 3]]) {
        self.feature_normals = normals.to_vec();
    }

    fn params<'a>(&self, g: &'a HostGaussians, i: usize) -> Params<'a> {
        let k = 3 * g.coeffs();
        let [qw, qx, qy, qz] = g.quats[i];
        Params {
            mean: Vec3::from_array(g.means[i]),
            quat: Vec4::new(qw, qx, qy, qz),
            log_scale: Vec3::from_array(g.log_scales[i]),
            logit_opacity: g.logit_opacities[i],
            sh: &g.sh[i * k..(i + 1) * k],
            feature_normal: self
                .feature_normals
                .get(i)
                .map_or(Vec3::ZERO, |n| Vec3::from_array(*n)),
        }
    }

    /// Renders `g` from `camera`.
    pub fn forward(
        &mut self,
        g: &HostGaussians,
        camera: &Camera,
        opts: &RenderOptions,
    ) -> Result<CpuOutput<'_>, RasterError> {
        self.check(g, camera)?;
        let view = View::new(camera, opts, g.sh_degree);
        self.view = Some(view);
        self.count = g.len();
        self.phases.project = seconds(|| self.project_all(g, &view, true));
        self.phases.bin = seconds(|| self.sort_and_bin(&view));
        self.phases.tiles = seconds(|| self.composite(&view));
        Ok(CpuOutput {
            width: view.width,
            height: view.height,
            image: &self.image,
            num_intersections: self.isect.len() as u32,
        })
    }

    /// One channel of `g` seen from `camera`, and alpha, `[H*W]` row-major, for display:
    /// what the viewport shows, without the other channels or what a backward would need
    /// (a backward after it is refused until the next `forward`).
    pub fn forward_display(
        &mut self,
        g: &HostGaussians,
        camera: &Camera,
        opts: &RenderOptions,
        channel: DisplayChannel,
    ) -> Result<&[[f32; 4]], RasterError> {
        self.check(g, camera)?;
        let view = View::new(camera, opts, g.sh_degree);
        self.view = None;
        self.count = g.len();
        // No backward follows a display render: the chain rule's shapes are not written.
        self.project_all(g, &view, false);
        self.sort_and_bin(&view);
        let (w, h) = (view.width as usize, view.height as usize);
        let mut image = std::mem::take(&mut self.display);
        image.resize(w * h, [0.0; 4]);
        let kernel = self.kernel;
        let bands = image.par_chunks_mut(w * TILE_SIZE as usize);
        self.for_each_band(&view, bands, |band, rows, img| {
            let (ty, y0) = (band.ty, band.ty * TILE_SIZE);
            for (tx, tile) in band.tiles() {
                match kernel {
                    Kernel::Scalar => {
                        composite::display_tile(&view, tile, tx, ty, y0, channel, img, rows)
                    }
                    k => on_kernel_lanes!(
                        k.width(),
                        F4,
                        lanes::display_tile(&view, tile, tx, ty, y0, channel, img, rows)
                    ),
                }
            }
        });
        self.display = image;
        Ok(&self.display)
    }

    fn check(&self, g: &HostGaussians, camera: &Camera) -> Result<(), RasterError> {
        super::rasterizer::check_camera(camera)?;
        if g.sh.len() != g.len() * 3 * g.coeffs() {
            return Err(RasterError::Camera(format!(
                "{} SH values for {} Gaussians of degree {}",
                g.sh.len(),
                g.len(),
                g.sh_degree
            )));
        }
        Ok(())
    }

    /// Seconds the last forward and backward spent in each phase.
    pub fn phase_times(&self) -> PhaseTimes {
        self.phases
    }

    /// (pixel, Gaussian) pairs the last forward walked: each pixel's run up to its last
    /// contributor, skipped splats included.
    pub fn last_pairs(&self) -> u64 {
        self.state.iter().map(|s| s.end as u64).sum()
    }

    /// The last forward's image ([H*W][8]).
    pub fn image(&self) -> &[f32] {
        &self.image
    }

    /// Per pixel of the last forward (row-major), the Gaussian with the largest blending
    /// weight alpha T there, or `u32::MAX` where none shaded it: which primitive a pixel
    /// shows, for images of what the Gaussians render (a plane id per pixel).
    pub fn dominant(&self) -> Vec<u32> {
        let Some(view) = self.view else {
            return Vec::new();
        };
        let (w, h) = (view.width as usize, view.height as usize);
        let band = w * TILE_SIZE as usize;
        let mut ids = vec![u32::MAX; w * h];
        ids.par_chunks_mut(band).enumerate().for_each(|(ty, out)| {
            let mut rows = RowSpans::default();
            for tx in 0..view.tiles_x {
                let t = ty * view.tiles_x as usize + tx as usize;
                let (a, b) = (self.tile_start[t] as usize, self.tile_start[t + 1] as usize);
                let tile = &self.tile_splats[a..b];
                lanes::dominant_tile::<F4>(&view, tile, tx, ty as u32, &mut rows, |i, j| {
                    if j != u32::MAX {
                        out[i - ty * band] = self.isect[a + j as usize];
                    }
                });
            }
        });
        ids
    }

    /// Every Gaussian's splat, and beside it (for the binning and the backward, which walk
    /// them without the rest of the splat) its tile rectangle and whether it is visible; with
    /// `keep_shapes`, each visible one's `Shape` for the backward.
    fn project_all(&mut self, g: &HostGaussians, view: &View, keep_shapes: bool) {
        let n = g.len();
        let mut splats = std::mem::take(&mut self.splats);
        let mut shapes = std::mem::take(&mut self.shapes);
        let mut rects = std::mem::take(&mut self.rects);
        let mut visible = std::mem::take(&mut self.visible);
        splats.resize(n, Splat::default());
        shapes.resize(n, Shape::default());
        rects.resize(n, [0; 4]);
        visible.resize(n, 0);
        let this = &*self;
        splats
            .par_iter_mut()
            .zip(shapes.par_iter_mut())
            .zip(rects.par_iter_mut())
            .zip(visible.par_iter_mut())
            .enumerate()
            .for_each(|(i, (((s, shape), rect), vis))| {
                // A culled Gaussian's shape is left as it was, and every one after a display
                // render: nothing reads them.
                *s = match project(view, &this.params(g, i)) {
                    Some((splat, sh)) => {
                        if keep_shapes {
                            *shape = sh;
                        }
                        splat
                    }
                    None => Splat::default(),
                };
                (*vis, *rect) = if s.visible() {
                    // At least 1: a depth of +0 (a near plane at 0) is still visible.
                    (s.depth.to_bits().max(1), view.tile_rect(s))
                } else {
                    (0, [0; 4])
                };
            });
        self.splats = splats;
        self.shapes = shapes;
        self.rects = rects;
        self.visible = visible;
    }

    /// Runs `f` on every band of tile rows in parallel, with the band's tile lists (copied
    /// into `tile_splats` first, where the backward finds them), its scratch of row spans
    /// and its item of `bands` (one per band).
    fn for_each_band<B: Send>(
        &mut self,
        view: &View,
        bands: impl IndexedParallelIterator<Item = B>,
        f: impl Fn(&BandTiles, &mut RowSpans, B) + Sync + Send,
    ) {
        let tiles_x = view.tiles_x as usize;
        let num_bands = view.tiles_y as usize;
        let mut lists = std::mem::take(&mut self.tile_splats);
        if lists.len() < self.isect.len() {
            lists.resize(self.isect.len(), TileSplat::default());
        }
        let mut scratch = std::mem::take(&mut self.band_scratch);
        scratch.resize_with(num_bands, Default::default);
        let mut chunks = Vec::with_capacity(num_bands);
        let mut rest = &mut lists[..self.isect.len()];
        for ty in 0..num_bands {
            let len =
                (self.tile_start[(ty + 1) * tiles_x] - self.tile_start[ty * tiles_x]) as usize;
            let (head, tail) = rest.split_at_mut(len);
            chunks.push(head);
            rest = tail;
        }
        let this = &*self;
        chunks
            .into_par_iter()
            .zip(scratch.par_iter_mut())
            .zip(bands)
            .enumerate()
            .for_each(|(ty, ((chunk, rows), item))| {
                let base = this.tile_start[ty * tiles_x] as usize;
                for (slot, &id) in chunk.iter_mut().zip(&this.isect[base..]) {
                    *slot = TileSplat::of(&this.splats[id as usize]);
                }
                let band = BandTiles {
                    ty: ty as u32,
                    base,
                    starts: &this.tile_start[ty * tiles_x..=(ty + 1) * tiles_x],
                    splats: chunk,
                };
                f(&band, rows, item);
            });
        self.tile_splats = lists;
        self.band_scratch = scratch;
    }

    fn composite(&mut self, view: &View) {
        let (w, h) = (view.width as usize, view.height as usize);
        let band_rows = TILE_SIZE as usize;
        let mut image = std::mem::take(&mut self.image);
        let mut state = std::mem::take(&mut self.state);
        let mut contribs = std::mem::take(&mut self.band_contribs);
        let mut events = std::mem::take(&mut self.band_events);
        image.resize(IMAGE_CHANNELS * w * h, 0.0);
        state.resize(w * h, PixelState::default());
        contribs.resize_with(view.tiles_y as usize, Vec::new);
        events.resize_with(view.tiles_y as usize, Default::default);
        let kernel = self.kernel;
        let bands = image
            .par_chunks_mut(IMAGE_CHANNELS * w * band_rows)
            .zip(state.par_chunks_mut(w * band_rows))
            .zip(contribs.par_iter_mut().zip(events.par_iter_mut()));
        self.for_each_band(view, bands, |band, rows, ((img, st), (list, ev))| {
            list.clear();
            ev.clear();
            let (ty, y0) = (band.ty, band.ty * TILE_SIZE);
            for (tx, tile) in band.tiles() {
                match kernel {
                    Kernel::Scalar => {
                        composite::forward_tile(view, tile, tx, ty, y0, img, st, list, rows)
                    }
                    k => on_kernel_lanes!(
                        k.width(),
                        F4,
                        lanes::forward_tile(view, tile, tx, ty, y0, img, st, ev, rows)
                    ),
                }
            }
        });
        self.image = image;
        self.state = state;
        self.band_contribs = contribs;
        self.band_events = events;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;
    use glam::DVec3;

    /// An opaque Gaussian in front, another off to the side behind: each pixel names the one it
    /// shows, and pixels that nothing shades name none.
    #[test]
    fn dominant_names_the_gaussian_each_pixel_shows() {
        let k = Intrinsics::from_fov(64, 48, 60.0);
        let cam = Camera::look_at(k, DVec3::new(0.0, -3.0, 0.0), DVec3::ZERO, DVec3::Z);
        let (front, side) = (DVec3::new(0.0, -1.0, 0.0), DVec3::new(1.2, 0.0, 0.0));
        let g = HostGaussians {
            means: vec![side.as_vec3().to_array(), front.as_vec3().to_array()],
            quats: vec![[1.0, 0.0, 0.0, 0.0]; 2],
            log_scales: vec![[0.2f32.ln(); 3]; 2],
            logit_opacities: vec![5.0; 2],
            sh: vec![0.0; 6],
            sh_degree: 0,
        };
        let mut r = CpuRasterizer::new();
        r.forward(&g, &cam, &RenderOptions::default()).unwrap();
        let ids = r.dominant();
        assert_eq!(ids.len(), 64 * 48);
        let at = |p: DVec3| {
            let (px, _) = cam.project(p).unwrap();
            ids[px.y as usize * 64 + px.x as usize]
        };
        assert_eq!(at(front), 1);
        assert_eq!(at(side), 0);
        assert_eq!(ids[0], u32::MAX);
    }
}
