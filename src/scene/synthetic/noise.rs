//! Priors that imitate what a monocular depth/normal network and a SAM-like segmenter give,
//! made from the exact render (depth from an RGB-D sensor instead is `sensor`'s): depth with a per-view scale error, a smooth low-frequency warp,
//! per-pixel noise and blurred depth edges; normals with angular noise; instance masks from the
//! true plane ids with jittered boundaries and per-view arbitrary labels (optionally all walls in
//! one label, so that init must split them by normal).

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
pub(super) use rand_distr_lite::normal;

use super::render::Render;
use super::sensor;
use super::spec::PriorSpec;
use super::texture::value_noise;
use super::truth::PlaneKind;
use crate::scene::Camera;

/// Standard normal samples by Box-Muller (kept local: one function does not justify a crate).
mod rand_distr_lite {
    use rand::Rng;
    pub fn normal(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

pub struct Priors {
    pub depth: Vec<f32>,
    /// None when the spec asks for no normal prior (`priors.normals: false`).
    pub normals: Option<Vec<[f32; 3]>>,
    /// None when the spec asks for no masks (`priors.masks: false`).
    pub mask: Option<Vec<u16>>,
}

pub fn make(
    render: &Render,
    camera: &Camera,
    spec: &PriorSpec,
    plane_kind: &[PlaneKind],
    seed: u64,
) -> Priors {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    // The metric path draws depth, normals and masks from one stream in this order, which
    // keeps the built-in rooms' priors bit-identical to earlier versions.
    let depth = if spec.depth_model == "sensor" {
        sensor::depth(render, camera, &spec.sensor, seed)
    } else {
        depth_prior(render, w, h, spec, &mut rng)
    };
    Priors {
        depth,
        normals: spec
            .normals
            .then(|| normal_prior(render, camera, spec, &mut rng)),
        mask: spec
            .masks
            .then(|| mask_prior(render, w, h, spec, plane_kind, &mut rng)),
    }
}

fn depth_prior(r: &Render, w: usize, h: usize, spec: &PriorSpec, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let scale = 1.0 + spec.depth_scale_jitter * normal(rng).clamp(-2.5, 2.5);
    let seed: i64 = rng.random_range(0..1 << 30);
    let blurred = blur_edges(&r.depth, w, h, spec.depth_edge_blur_px as usize);
    (0..w * h)
        .map(|i| {
            let z = blurred[i] as f64;
            if z <= 0.0 {
                return 0.0;
            }
            let (x, y) = ((i % w) as f64 / w as f64, (i / w) as f64 / h as f64);
            // Two octaves over the image: a warp that bends planes without breaking them.
            let warp = (value_noise(glam::DVec2::new(x, y) * 1.5, seed) - 0.5) * 2.0
                + 0.5 * (value_noise(glam::DVec2::new(x, y) * 3.0, seed + 1) - 0.5);
            let noisy =
                z * scale * (1.0 + spec.depth_warp * warp) * (1.0 + spec.depth_noise * normal(rng));
            noisy.max(0.0) as f32
        })
        .collect()
}

/// Averages depth over a window where it jumps, as networks smear object boundaries.
fn blur_edges(depth: &[f32], w: usize, h: usize, radius: usize) -> Vec<f32> {
    if radius == 0 {
        return depth.to_vec();
    }
    let at = |x: usize, y: usize| depth[y * w + x];
    let mut out = depth.to_vec();
    for y in 0..h {
        for x in 0..w {
            let z = at(x, y);
            let (x0, x1, y0, y1) = (
                x.saturating_sub(radius),
                (x + radius).min(w - 1),
                y.saturating_sub(radius),
                (y + radius).min(h - 1),
            );
            let mut jump = false;
            let (mut sum, mut n) = (0.0f64, 0usize);
            for yy in y0..=y1 {
                for xx in x0..=x1 {
                    let v = at(xx, yy);
                    if v > 0.0 {
                        jump |= (v - z).abs() > 0.05 * z.max(v);
                        sum += v as f64;
                        n += 1;
                    }
                }
            }
            if jump && n > 0 {
                out[y * w + x] = (sum / n as f64) as f32;
            }
        }
    }
    out
}

fn normal_prior(
    r: &Render,
    camera: &Camera,
    spec: &PriorSpec,
    rng: &mut ChaCha8Rng,
) -> Vec<[f32; 3]> {
    let sigma = spec.normal_noise_deg.to_radians();
    let rot: DMat3 = camera.rotation;
    r.normal
        .iter()
        .map(|n| {
            if *n == DVec3::ZERO {
                return [0.0; 3];
            }
            let c = rot * *n;
            // Isotropic angular noise: a tangent perturbation of std sigma per axis / sqrt 2.
            let noise = DVec3::new(normal(rng), normal(rng), normal(rng))
                * (sigma / std::f64::consts::SQRT_2);
            let t = noise - c * noise.dot(c);
            let m = (c + t).normalize();
            [m.x as f32, m.y as f32, m.z as f32]
        })
        .collect()
}

fn mask_prior(
    r: &Render,
    w: usize,
    h: usize,
    spec: &PriorSpec,
    plane_kind: &[PlaneKind],
    rng: &mut ChaCha8Rng,
) -> Vec<u16> {
    let amp = spec.mask_boundary_jitter_px;
    let (sx, sy): (i64, i64) = (rng.random_range(0..1 << 30), rng.random_range(0..1 << 30));
    let kind = |p: i32| {
        plane_kind
            .get(p as usize)
            .copied()
            .unwrap_or(PlaneKind::Other)
    };
    let cuts = if spec.split_boxes_in_masks {
        box_cuts(r, w, plane_kind, sx)
    } else {
        Vec::new()
    };
    let merged = |p: i32, x: f64, y: f64| -> i64 {
        if p < 0 {
            -1
        } else if spec.merge_walls_in_masks && kind(p) == PlaneKind::Wall {
            // One shared label for every wall, kept apart from real plane ids.
            i64::MAX
        } else if let Some(Some(cut)) = cuts.get(p as usize) {
            // The far side of a box face's cut is a label of its own, kept apart from the
            // plane ids and the walls' shared label.
            p as i64 + if cut.far_side(x, y) { 1 << 40 } else { 0 }
        } else {
            p as i64
        }
    };
    let mut labels: Vec<i64> = Vec::new();
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            // A smooth displacement field moves boundaries by up to `amp` pixels, coherently
            // along them, as a segmenter's mask edge wobbles.
            let q = glam::DVec2::new(x, y) / 6.0;
            let dx = (value_noise(q, sx) - 0.5) * 2.0 * amp;
            let dy = (value_noise(q, sy) - 0.5) * 2.0 * amp;
            let (xs, ys) = (
                (x + dx).round().clamp(0.0, w as f64 - 1.0) as usize,
                (y + dy).round().clamp(0.0, h as f64 - 1.0) as usize,
            );
            let l = merged(r.plane[ys * w + xs], xs as f64, ys as f64);
            if l < 0 {
                return 0;
            }
            // Labels are numbered per view in order of appearance: a segmenter knows nothing of
            // plane identity across views.
            let k = labels.iter().position(|&v| v == l).unwrap_or_else(|| {
                labels.push(l);
                labels.len() - 1
            });
            (k + 1) as u16
        })
        .collect()
}

/// A straight cut through one box face's pixels in one view: a segmenter that splits an
/// object along a texture or shading change.
struct Cut {
    origin: (f64, f64),
    dir: (f64, f64),
}

impl Cut {
    fn far_side(&self, x: f64, y: f64) -> bool {
        (x - self.origin.0) * self.dir.0 + (y - self.origin.1) * self.dir.1 > 0.0
    }
}

/// For each box plane seen in this view by more than a few pixels, a cut through the centroid
/// of its pixels at an angle drawn from the view's mask seed (no draw from the priors' stream,
/// so rooms without split boxes keep their bits).
fn box_cuts(r: &Render, w: usize, plane_kind: &[PlaneKind], seed: i64) -> Vec<Option<Cut>> {
    let mut sums = vec![(0.0f64, 0.0f64, 0usize); plane_kind.len()];
    for (i, &p) in r.plane.iter().enumerate() {
        if p >= 0 && plane_kind.get(p as usize) == Some(&PlaneKind::Box) {
            let s = &mut sums[p as usize];
            s.0 += (i % w) as f64;
            s.1 += (i / w) as f64;
            s.2 += 1;
        }
    }
    sums.iter()
        .enumerate()
        .map(|(p, &(sx, sy, n))| {
            (n >= 64).then(|| {
                let a = std::f64::consts::PI * super::texture::hash2(p as i64, 7, seed);
                Cut {
                    origin: (sx / n as f64, sy / n as f64),
                    dir: (a.cos(), a.sin()),
                }
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use crate::scene::synthetic::{generate_full, SceneSpec};

    /// FNV-1a over the bits of every generated prior and image, so that a change anywhere in
    /// the metric path shows up as a different number.
    fn fingerprint(name: &str) -> u64 {
        let mut spec = SceneSpec::builtin(name).unwrap();
        spec.cameras.count = 3;
        spec.cameras.width = 64;
        spec.cameras.height = 48;
        let s = generate_full(&spec).unwrap();
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |bytes: &[u8]| {
            for b in bytes {
                h = (h ^ *b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for v in &s.dataset.views {
            eat(v.image.as_raw());
            for z in v.depth.as_ref().unwrap() {
                eat(&z.to_bits().to_le_bytes());
            }
            for n in v.normals.as_ref().unwrap() {
                for c in n {
                    eat(&c.to_bits().to_le_bytes());
                }
            }
            for m in v.mask.as_ref().unwrap() {
                eat(&m.to_le_bytes());
            }
        }
        h
    }

    /// The metric (monocular-network) priors of the built-in rooms are bit-identical to what
    /// the generator made before the sensor model existed: the numbers were taken at that
    /// commit (eb16222), so tests and snapshots downstream keep their inputs.
    #[test]
    fn metric_priors_of_builtin_rooms_are_unchanged() {
        for (name, want) in [
            ("demo_room", 0xca2e_adc5_05e9_283e),
            ("l_room", 0xd542_358c_4677_8b42),
            ("cluttered", 0x69e0_c683_0751_98d9),
        ] {
            assert_eq!(fingerprint(name), want, "{name}: generated views changed");
        }
    }
}
