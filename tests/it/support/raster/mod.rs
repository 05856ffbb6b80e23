//! Shared by the rasterizer tests: the GPU context (failing, never skipping, without an
//! adapter), gsplat's oracle files, random scenes, and tolerance checks.
#![allow(dead_code)]

pub mod reference;

use glam::{DMat4, DVec3};
use rand::{Rng, SeedableRng};
use topogs::gpu::{GpuContext, GpuOptions};
use topogs::scene::{Camera, Intrinsics};
use topogs::splat::{HostGaussians, IMAGE_CHANNELS, SH_C0};
use wgpu::util::DeviceExt;

/// The GPU for tests. CI installs lavapipe, so a missing adapter is a failure with the fix.
pub fn gpu() -> GpuContext {
    gpu_with(GpuOptions::default())
}

pub fn gpu_with(opts: GpuOptions) -> GpuContext {
    match GpuContext::headless(opts) {
        Ok(ctx) => ctx,
        Err(e) => panic!("GPU tests need a Vulkan adapter (CI uses Mesa's lavapipe): {e}"),
    }
}

#[derive(serde::Deserialize)]
pub struct Oracle {
    pub width: u32,
    pub height: u32,
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    pub viewmat: [[f64; 4]; 4],
    pub means: Vec<[f64; 3]>,
    pub quats_wxyz: Vec<[f64; 4]>,
    pub log_scales: Vec<[f64; 3]>,
    pub logit_opacities: Vec<f64>,
    pub colors: Vec<[f64; 3]>,
    pub normals_world: Vec<[f64; 3]>,
    pub render_rgb: Vec<Vec<[f64; 3]>>,
    pub render_normal: Vec<Vec<[f64; 3]>>,
    pub render_expected_depth: Vec<Vec<[f64; 1]>>,
    pub render_alpha: Vec<Vec<[f64; 1]>>,
    pub radii: Vec<[f64; 2]>,
    pub w_rgb: Vec<Vec<[f64; 3]>>,
    pub w_normal: Vec<Vec<[f64; 3]>>,
    pub w_ed: Vec<Vec<[f64; 1]>>,
    pub w_alpha: Vec<Vec<[f64; 1]>>,
    pub grad_means: Vec<[f64; 3]>,
    pub grad_quats: Vec<[f64; 4]>,
    pub grad_log_scales: Vec<[f64; 3]>,
    pub grad_logit_opacities: Vec<f64>,
    pub grad_colors: Vec<[f64; 3]>,
    pub grad_normals: Vec<[f64; 3]>,
}

pub fn oracle(name: &str) -> Oracle {
    let path = format!("{}/tests/data/gsplat/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn flat<const C: usize>(img: &[Vec<[f64; C]>]) -> Vec<f64> {
    img.iter().flatten().flatten().copied().collect()
}

impl Oracle {
    pub fn camera(&self) -> Camera {
        let k = Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.k[0][0],
            fy: self.k[1][1],
            cx: self.k[0][2],
            cy: self.k[1][2],
        };
        // The file is row-major; glam takes columns.
        Camera::new(k, DMat4::from_cols_array_2d(&self.viewmat).transpose())
    }

    /// Colours become degree-0 SH with 0.5 + C0 * dc = colour (all oracle colours are in
    /// [0, 1], so the clamp at 0 never acts).
    pub fn gaussians(&self) -> HostGaussians {
        let f = |v: &[f64]| -> Vec<f32> { v.iter().map(|&x| x as f32).collect() };
        HostGaussians {
            means: self
                .means
                .iter()
                .map(|m| f(m).try_into().unwrap())
                .collect(),
            quats: self
                .quats_wxyz
                .iter()
                .map(|m| f(m).try_into().unwrap())
                .collect(),
            log_scales: self
                .log_scales
                .iter()
                .map(|m| f(m).try_into().unwrap())
                .collect(),
            logit_opacities: f(&self.logit_opacities),
            sh: self
                .colors
                .iter()
                .flatten()
                .map(|&c| ((c - 0.5) / SH_C0 as f64) as f32)
                .collect(),
            sh_degree: 0,
        }
    }

    pub fn feature_normals(&self) -> Vec<[f32; 3]> {
        self.normals_world
            .iter()
            .map(|n| [n[0] as f32, n[1] as f32, n[2] as f32])
            .collect()
    }

    pub fn rgb(&self) -> Vec<f64> {
        flat(&self.render_rgb)
    }
    pub fn normal(&self) -> Vec<f64> {
        flat(&self.render_normal)
    }
    pub fn depth(&self) -> Vec<f64> {
        flat(&self.render_expected_depth)
    }
    pub fn alpha(&self) -> Vec<f64> {
        flat(&self.render_alpha)
    }

    /// The loss weights in the rasterizer's [H*W][8] upstream layout.
    pub fn upstream(&self) -> Vec<f64> {
        let (rgb, n, d, a) = (
            flat(&self.w_rgb),
            flat(&self.w_normal),
            flat(&self.w_ed),
            flat(&self.w_alpha),
        );
        let mut u = Vec::new();
        for p in 0..d.len() {
            u.extend_from_slice(&rgb[3 * p..3 * p + 3]);
            u.push(d[p]);
            u.extend_from_slice(&n[3 * p..3 * p + 3]);
            u.push(a[p]);
        }
        u
    }
}

pub fn upload_upstream(ctx: &GpuContext, u: &[f64]) -> wgpu::Buffer {
    let f: Vec<f32> = u.iter().map(|&v| v as f32).collect();
    ctx.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("upstream"),
            contents: bytemuck::cast_slice(&f),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        })
}

/// Random upstream weights for every channel of a `pixels`-pixel image.
pub fn random_upstream(pixels: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..pixels * IMAGE_CHANNELS)
        .map(|_| rng.random_range(-0.5..0.5))
        .collect()
}

/// Asserts |a - b| <= abs + rel * |b| elementwise, naming the worst element.
pub fn assert_close(what: &str, got: &[f64], want: &[f64], rel: f64, abs: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let mut worst = (0usize, 0.0f64);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let excess = (g - w).abs() - (abs + rel * w.abs());
        // NaN counts as the worst possible miss.
        let excess = if excess.is_nan() {
            f64::INFINITY
        } else {
            excess
        };
        if excess > worst.1 {
            worst = (i, excess);
        }
    }
    if std::env::var("RASTER_DEBUG").is_ok() {
        let bad: Vec<usize> = (0..got.len())
            .filter(|&i| (got[i] - want[i]).abs() > abs + rel * want[i].abs())
            .collect();
        eprintln!(
            "{what}: {} bad of {}: {:?}",
            bad.len(),
            got.len(),
            &bad[..bad.len().min(20)]
        );
    }
    assert!(
        worst.1 <= 0.0,
        "{what}: element {} is {} but should be {} (tolerance {rel} rel + {abs} abs)",
        worst.0,
        got[worst.0],
        want[worst.0]
    );
}

pub fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// The floats of fixed-size rows (means, quaternions), flattened, as f64.
pub fn f64s_flat<const N: usize>(v: &[[f32; N]]) -> Vec<f64> {
    v.iter().flatten().map(|&x| x as f64).collect()
}

/// A random scene in front of a camera looking down +y: `n` Gaussians spread over the view
/// and beyond it (so some straddle the border and tile edges), some near or behind the near
/// plane, flat and round ones, SH of degree `sh_degree`.
pub fn random_scene(
    n: usize,
    width: u32,
    height: u32,
    sh_degree: u32,
    seed: u64,
) -> (HostGaussians, Camera) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let k = Intrinsics::from_fov(width, height, 60.0);
    let cam = Camera::look_at(
        k,
        // Near the origin: f32 world coordinates of splats next to the lens then keep their
        // precision (3 m away, camera-space z of a splat 1 cm from the lens would cancel to
        // 1e-4 relative error in any f32 rasterizer).
        DVec3::new(0.01, -0.02, 0.015),
        DVec3::new(0.0, 3.0, 0.0),
        DVec3::Z,
    );
    let coeffs = ((sh_degree + 1) * (sh_degree + 1)) as usize;
    let mut g = HostGaussians {
        sh_degree,
        ..Default::default()
    };
    for i in 0..n {
        // Mostly in a box around the target. Every 37th sits on the near plane (camera z
        // 0.005 to 0.015, near = 0.01): small enough (a few mm) that its footprint stays tens
        // of pixels, because a centimetre splat 2 cm from the lens is so ill-conditioned in
        // f32 (conic determinant cancelling to 1e-3) that no f32 rasterizer, gsplat's CUDA one
        // included, reproduces its f64 gradient to 1e-3.
        let near = i % 37 == 0;
        let mean = if near {
            let eye = cam.center();
            let forward = (DVec3::new(0.0, 3.0, 0.0) - eye).normalize();
            let p = eye
                + forward * rng.random_range(0.005..0.015)
                + DVec3::new(
                    rng.random_range(-0.004..0.004),
                    0.0,
                    rng.random_range(-0.003..0.003),
                );
            [p.x as f32, p.y as f32, p.z as f32]
        } else {
            [
                rng.random_range(-2.2..2.2),
                rng.random_range(1.5..4.5),
                rng.random_range(-1.6..1.6),
            ]
        };
        g.means.push(mean);
        g.quats.push([
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ]);
        let base: f32 = if near {
            -6.5
        } else {
            rng.random_range(-3.5..-1.8)
        };
        let flat = if i % 3 == 0 { -4.0 } else { 0.0 };
        g.log_scales.push([
            base + rng.random_range(-0.4..0.4),
            base + rng.random_range(-0.4..0.4),
            base + flat + rng.random_range(-0.4..0.4),
        ]);
        g.logit_opacities.push(rng.random_range(-2.0..3.0));
        for c in 0..coeffs * 3 {
            let scale = if c < 3 { 1.0 } else { 0.3 };
            g.sh.push(scale * rng.random_range(-1.0..1.0));
        }
    }
    (g, cam)
}

/// Like [`assert_close`] for gradients stored `dim` per Gaussian, with the relative part taken
/// against the norm of each Gaussian's `dim`-vector: a component that is small only because
/// its vector points elsewhere carries the f32 rounding of the whole vector (camera-space
/// depth gradients, for one, cancel in world axes).
pub fn assert_close_vec(what: &str, got: &[f64], want: &[f64], dim: usize, rel: f64, abs: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.chunks(dim).zip(want.chunks(dim)).enumerate() {
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        for c in 0..g.len() {
            let ok = (g[c] - w[c]).abs() <= abs + rel * norm;
            assert!(
                ok,
                "{what}: Gaussian {i} component {c} is {} but should be {} (tolerance {rel} x |{norm:.3e}| + {abs})",
                g[c], w[c]
            );
        }
    }
}
