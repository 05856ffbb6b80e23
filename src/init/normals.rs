//! A normal prior estimated from the depth prior, for views that come without one: the cross
//! product of central differences of back-projected neighbours, in the camera frame, facing
//! the camera. Pixels whose neighbourhood crosses a depth jump get no normal (zero).

use glam::{DVec2, DVec3};

use crate::scene::Camera;

/// Half-width of the difference stencil: wider than 1 px so that depth noise averages out.
const STEP: usize = 2;
const JUMP_REL: f32 = 0.05;

pub fn from_depth(camera: &Camera, depth: &[f32]) -> Vec<DVec3> {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let point = |x: usize, y: usize| {
        let z = depth[y * w + x] as f64;
        camera.ray_camera(DVec2::new(x as f64 + 0.5, y as f64 + 0.5)) * z
    };
    let ok = |a: f32, b: f32| a > 0.0 && b > 0.0 && (a - b).abs() <= JUMP_REL * a.min(b);
    (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            if x < STEP || y < STEP || x + STEP >= w || y + STEP >= h {
                return DVec3::ZERO;
            }
            let c = depth[p];
            let (l, r, u, d) = (p - STEP, p + STEP, p - STEP * w, p + STEP * w);
            if !(ok(c, depth[l]) && ok(c, depth[r]) && ok(c, depth[u]) && ok(c, depth[d])) {
                return DVec3::ZERO;
            }
            let dx = point(x + STEP, y) - point(x - STEP, y);
            let dy = point(x, y + STEP) - point(x, y - STEP);
            let n = dx.cross(dy).normalize_or_zero();
            if n.dot(point(x, y)) > 0.0 {
                -n
            } else {
                n
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    #[test]
    fn a_fronto_parallel_wall_gets_normals_toward_the_camera() {
        let camera = Camera::new(Intrinsics::from_fov(40, 30, 70.0), glam::DMat4::IDENTITY);
        let n = from_depth(&camera, &vec![2.0; 1200]);
        let centre = n[15 * 40 + 20];
        assert!((centre - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-9);
        assert_eq!(n[0], DVec3::ZERO);
    }
}
