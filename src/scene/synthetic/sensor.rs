//! The structured-light RGB-D sensor model (`priors.depth_model: "sensor"`, a Kinect v1
//! stand-in): from a view's exact render, the depth such a camera returns. Noise lives in
//! disparity (inverse depth), where the sensor measures: a constant disparity noise, correlated
//! over small blobs as block matching correlates neighbours, then disparity quantization, so
//! depth sits on levels whose step grows as z^2 (terraces on tilted planes); together they give
//! Khoshelham & Elberink's axial sigma(z) = 1.425e-3 z^2. Holes where the pattern does not come back:
//! grazing angles, dark materials, out of range, and the projector's shadow beside foreground
//! edges. Flying pixels mix foreground and background depth at discontinuities, and the whole
//! map is shifted against the colour image, as an imperfect calibration leaves it.
//!
//! Why Khoshelham's model and not Nguyen et al.'s: its noise is constant in disparity, the
//! space where quantization happens, so noise and quantization share one formulation, and it
//! is the Kinect figure plane-extraction code (CAPE) uses; Nguyen's grazing-angle term matters
//! only beyond about 60 degrees, where this model drops pixels with a growing probability
//! anyway.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::noise::normal;
use super::render::Render;
use super::spec::SensorSpec;
use crate::model::geometry::pixel_centre;
use crate::scene::Camera;

/// A relative depth jump between neighbours above this is a discontinuity (not a steep plane:
/// a plane at 80 degrees changes depth by about 2% a pixel at Kinect resolution).
const EDGE_JUMP: f64 = 0.05;

/// Radius (px) of the blobs in which dark surfaces lose their depth: real dropouts on black
/// objects are patches, not salt and pepper.
const DARK_BLOB_PX: usize = 3;

/// Margin (1/m) on the shadow test, far above f32 depth rounding, so that a plane does not
/// shadow itself through rounding.
const SHADOW_EPS: f64 = 1e-5;

/// The sensor's depth (m, 0 = no depth) for one view, in the colour image's pixel grid;
/// deterministic in `seed`.
pub fn depth(r: &Render, camera: &Camera, s: &SensorSpec, seed: u64) -> Vec<f32> {
    let k = camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0b1e_d0c7_a3e1);
    let noise = correlated_normal(w, h, s.noise_blob_px as usize, &mut rng);
    let blobs = correlated_normal(w, h, DARK_BLOB_PX, &mut rng);
    let shadow = shadowed(&r.depth, w, h, s.baseline_m * k.fx);
    let [g0, g1] = s.grazing_deg.map(f64::to_radians);
    let q = s.step_1m_m;
    // Khoshelham's sigma is the error of the sensor's output, which is quantized; over a
    // surface the offset to the nearest level is uniform, so quantizing adds q^2 / 12 of
    // variance, and the noise before it is what remains of the measured figure.
    let sigma = (s.noise_1m_m.powi(2) - q * q / 12.0).max(0.0).sqrt();
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let z0 = r.depth[i] as f64;
            if z0 <= 0.0 || shadow[i] {
                continue;
            }
            let mut z = z0;
            if let Some(other) = edge_partner(&r.depth, w, h, x, y) {
                if rng.random::<f64>() < s.flying_pixels {
                    z += rng.random::<f64>() * (other - z0);
                }
            }
            let mut disparity = 1.0 / z + sigma * noise[i];
            if q > 0.0 {
                // Depth steps of q z^2 are disparity steps of q.
                disparity = (disparity / q).round() * q;
            }
            if disparity <= 0.0 {
                continue;
            }
            let zm = 1.0 / disparity;
            if zm < s.min_range_m || zm > s.max_range_m {
                continue;
            }
            let (_, dir) = camera.ray_world(pixel_centre(x, y));
            let cos = (r.normal[i].dot(dir).abs() / dir.length()).min(1.0);
            let p_grazing = if g1 > g0 {
                ((cos.acos() - g0) / (g1 - g0)).clamp(0.0, 1.0)
            } else {
                (cos.acos() >= g0) as u8 as f64
            };
            if p_grazing > 0.0 && rng.random::<f64>() < p_grazing {
                continue;
            }
            if (r.albedo[i] as f64) < s.dark_albedo && std_normal_cdf(blobs[i]) < s.dark_dropout {
                continue;
            }
            out[i] = zm as f32;
        }
    }
    shift(&out, w, h, s.misregistration_px)
}

/// Unit-variance normal noise, correlated over a (2r+1)^2 square: a box sum of white noise
/// divided by the square root of its sample count (smaller at the border).
fn correlated_normal(w: usize, h: usize, r: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let white: Vec<f64> = (0..w * h).map(|_| normal(rng)).collect();
    if r == 0 {
        return white;
    }
    let span = |c: usize, n: usize| (c.saturating_sub(r), (c + r).min(n - 1));
    let mut rows = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = span(x, w);
            rows[y * w + x] = white[y * w + a..=y * w + b].iter().sum();
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        let (a, b) = span(y, h);
        for x in 0..w {
            let (c, d) = span(x, w);
            let sum: f64 = (a..=b).map(|yy| rows[yy * w + x]).sum();
            out[y * w + x] = sum / (((b - a + 1) * (d - c + 1)) as f64).sqrt();
        }
    }
    out
}

/// The depth across the largest discontinuity within 1 px, if there is one.
fn edge_partner(depth: &[f32], w: usize, h: usize, x: usize, y: usize) -> Option<f64> {
    let z = depth[y * w + x] as f64;
    let mut best: Option<(f64, f64)> = None;
    for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
        for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
            let v = depth[yy * w + xx] as f64;
            let jump = (v - z).abs();
            if v > 0.0 && jump > EDGE_JUMP * z.min(v) && best.is_none_or(|(j, _)| jump > j) {
                best = Some((jump, v));
            }
        }
    }
    best.map(|(_, v)| v)
}

/// Pixels the projector does not light, with the projector `bf` = baseline * fx pixel-metres
/// to the camera's right. The projector's ray to a pixel at column x and depth z crosses the
/// image row at columns c > x with inverse depth 1/z + (c - x)/bf; a surface seen nearer than
/// the ray at any such column blocks it. With g(c) = 1/z(c) - c/bf that is max_{c>x} g(c) >
/// g(x): one sweep from the right per row.
fn shadowed(depth: &[f32], w: usize, h: usize, bf: f64) -> Vec<bool> {
    let mut out = vec![false; w * h];
    if bf <= 0.0 {
        return out;
    }
    for y in 0..h {
        let mut best = f64::NEG_INFINITY;
        for x in (0..w).rev() {
            let z = depth[y * w + x] as f64;
            let inv = if z > 0.0 { 1.0 / z } else { 0.0 };
            let g = inv - pixel_centre(x, y).x / bf;
            out[y * w + x] = best > g + SHADOW_EPS;
            best = best.max(g);
        }
    }
    out
}

/// The map moved by `[dx, dy]` pixels (content at (x, y) lands at (x + dx, y + dy)); what
/// comes in from outside has no depth.
fn shift(depth: &[f32], w: usize, h: usize, [dx, dy]: [i32; 2]) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        let sy = y as i64 - dy as i64;
        if sy < 0 || sy >= h as i64 {
            continue;
        }
        for x in 0..w {
            let sx = x as i64 - dx as i64;
            if sx >= 0 && sx < w as i64 {
                out[y * w + x] = depth[sy as usize * w + sx as usize];
            }
        }
    }
    out
}

/// The standard normal distribution function (Abramowitz & Stegun 7.1.26, error < 1.5e-7),
/// to turn correlated normal noise into a blob mask covering an exact share of pixels.
fn std_normal_cdf(x: f64) -> f64 {
    let u = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * u);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-u * u).exp();
    0.5 * (1.0 + erf.copysign(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_matches_known_values() {
        for (x, p) in [
            (0.0, 0.5),
            (1.0, 0.841_344_7),
            (-1.96, 0.024_997_9),
            (3.0, 0.998_650_1),
        ] {
            assert!((std_normal_cdf(x) - p).abs() < 1e-6, "{x}");
        }
    }

    #[test]
    fn correlated_noise_has_unit_variance() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for r in [0, 1, 3] {
            let v = correlated_normal(200, 150, r, &mut rng);
            let var = v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64;
            assert!(
                (var - 1.0).abs() < 0.05 * (2 * r + 1) as f64,
                "radius {r}: {var}"
            );
        }
    }

    /// A step from 3 m to 1.5 m at column 30 of a row seen with bf = 40 px m: the projector
    /// misses bf (1/1.5 - 1/3) = 13.3 px of background left of it, and nothing right of it.
    #[test]
    fn shadow_band_left_of_a_step_has_the_baseline_width() {
        let row: Vec<f32> = (0..40)
            .map(|x| if (30..35).contains(&x) { 1.5 } else { 3.0 })
            .collect();
        let s = shadowed(&row, 40, 1, 40.0);
        let band: Vec<usize> = (0..40).filter(|&x| s[x]).collect();
        assert_eq!(band, (17..30).collect::<Vec<_>>());
    }

    #[test]
    fn shift_moves_content_and_leaves_no_depth_behind() {
        let d: Vec<f32> = (0..12).map(|i| i as f32 + 1.0).collect();
        let s = shift(&d, 4, 3, [1, 1]);
        assert_eq!(s, [0., 0., 0., 0., 0., 1., 2., 3., 0., 5., 6., 7.]);
    }
}
