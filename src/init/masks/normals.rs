//! A normal prior estimated from the depth prior, for views that come without one: the
//! least-squares plane of the back-projected points in a square window of fixed metric
//! half-size around each pixel (so its pixel size shrinks with depth), read from summed-area
//! tables, in the camera frame, facing the camera. Sensor depth is noisy (a 2 px central
//! difference at 2 m spans 7 mm against 6 mm of noise and 12 mm quantization steps), so only a
//! fit over tens of pixels gives normals to a few degrees. A window whose points do not lie on
//! one plane within the noise model (it straddles a depth discontinuity or a crease) is halved
//! until they do; a pixel whose smallest window still fails gets no normal (zero).

use glam::DVec3;
use rayon::prelude::*;

use crate::init::integral::view_table;
use crate::init::params::DepthNoise;
use crate::scene::Camera;

const MIN_HALF_PX: usize = 2;
const MAX_HALF_PX: usize = 12;
/// A window's plane must explain its points within this many sigmas (RMS).
const MAX_SIGMAS: f64 = 2.5;

pub fn from_depth(camera: &Camera, depth: &[f32], noise: &DepthNoise, window_m: f64) -> Vec<DVec3> {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let (points, table) = view_table(camera, depth);
    let f = camera.intrinsics.fx.max(camera.intrinsics.fy);
    (0..w * h)
        .into_par_iter()
        .with_min_len(4096)
        .map(|p| {
            let z = depth[p] as f64;
            if z <= 0.0 {
                return DVec3::ZERO;
            }
            let (x, y) = (p % w, p / w);
            let mut r = ((window_m * f / z).round() as usize).clamp(MIN_HALF_PX, MAX_HALF_PX);
            loop {
                let m = table.window(x, y, r);
                let side = (2 * r + 1) as f64;
                if m.weight >= 0.5 * side * side {
                    if let Some((n, _, rms)) = m.plane_fast() {
                        if rms <= MAX_SIGMAS * noise.sigma(z) {
                            return if n.dot(points[p]) > 0.0 { -n } else { n };
                        }
                    }
                }
                if r <= MIN_HALF_PX {
                    return DVec3::ZERO;
                }
                r = (r / 2).max(MIN_HALF_PX);
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_fronto_parallel_wall_gets_normals_toward_the_camera() {
        let camera = Camera::new(Intrinsics::from_fov(40, 30, 70.0), glam::DMat4::IDENTITY);
        let n = from_depth(&camera, &vec![2.0; 1200], &DepthNoise::default(), 0.05);
        let centre = n[15 * 40 + 20];
        assert!((centre - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-9);
    }

    #[test]
    fn a_noisy_quantized_slanted_wall_gets_normals_within_a_few_degrees() {
        // A wall 2.5 m away turned 40 degrees, with Kinect-like noise and 1 cm depth steps: a
        // 2 px central difference is off by tens of degrees here.
        let k = Intrinsics::from_fov(160, 120, 60.0);
        let camera = Camera::new(k, glam::DMat4::IDENTITY);
        let truth = DVec3::new(40f64.to_radians().sin(), 0.0, -40f64.to_radians().cos());
        let d = 2.5;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let depth: Vec<f32> = (0..160 * 120)
            .map(|p| {
                let ray = camera.ray_camera(crate::model::geometry::pixel_centre_at(p, 160));
                let z = d / -truth.dot(ray);
                let noisy = z + 1.425e-3 * z * z * (rng.random::<f64>() * 2.0 - 1.0) * 1.7;
                ((noisy / 0.01).round() * 0.01) as f32
            })
            .collect();
        let n = from_depth(&camera, &depth, &DepthNoise::default(), 0.05);
        let mut errors: Vec<f64> = n
            .iter()
            .filter(|v| **v != DVec3::ZERO)
            .map(|v| v.dot(truth).clamp(-1.0, 1.0).acos().to_degrees())
            .collect();
        assert!(
            errors.len() > 160 * 120 * 9 / 10,
            "{} normals",
            errors.len()
        );
        errors.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        assert!(median < 6.0, "median normal error {median} deg");
    }
}
