//! World-space plane fitting of one region (paper 3.1, Eq. 1): back-projection of its pixels
//! with the depth prior, RANSAC with an inlier threshold that grows with depth, least-squares
//! refit on the inliers, and the inlier share that decides whether the region is planar.
//! Also the point moments that let association refit planes over many regions (and apply a
//! per-view depth scale) without keeping every point.

use glam::{DMat3, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::init::params::{DepthNoise, InitParams};
use crate::model::geometry::{pixel_centre, Plane};
use crate::scene::Camera;

/// Eq. 1: X = R_k (D(p) K^-1 u_p) + t_k, with R_k, t_k camera-to-world; here the camera stores
/// world-to-camera, so X = R^T (D K^-1 u - t).
pub fn back_project(camera: &Camera, x: u32, y: u32, depth: f64) -> DVec3 {
    let ray = camera.ray_camera(pixel_centre(x as usize, y as usize));
    camera.rotation.transpose() * (ray * depth - camera.translation)
}

/// First and second moments of a weighted point set: enough for a least-squares plane and
/// for the mean squared distance of the points to any plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    pub weight: f64,
    pub sum: DVec3,
    /// Sum of w x x^T.
    pub outer: DMat3,
}

impl Default for Moments {
    // Not derived: glam's default matrix is the identity, not zero.
    fn default() -> Self {
        Moments {
            weight: 0.0,
            sum: DVec3::ZERO,
            outer: DMat3::ZERO,
        }
    }
}

impl Moments {
    pub fn add(&mut self, p: DVec3, w: f64) {
        self.weight += w;
        self.sum += p * w;
        self.outer += outer(p, p) * w;
    }

    pub fn merge(&mut self, other: &Moments) {
        self.weight += other.weight;
        self.sum += other.sum;
        self.outer += other.outer;
    }

    pub fn scaled(&self, w: f64) -> Moments {
        Moments {
            weight: self.weight * w,
            sum: self.sum * w,
            outer: self.outer * w,
        }
    }

    /// Moments of the points mapped by x -> a x + b.
    pub fn affine(&self, a: f64, b: DVec3) -> Moments {
        let cross = outer(self.sum, b);
        Moments {
            weight: self.weight,
            sum: self.sum * a + b * self.weight,
            outer: self.outer * (a * a)
                + (cross + cross.transpose()) * a
                + outer(b, b) * self.weight,
        }
    }

    pub fn mean(&self) -> DVec3 {
        self.sum / self.weight
    }

    /// The least-squares plane (normal = smallest principal axis) and its RMS residual.
    pub fn plane(&self) -> Option<(DVec3, f64, f64)> {
        if self.weight <= 0.0 {
            return None;
        }
        let mu = self.mean();
        let cov = self.outer * (1.0 / self.weight) - outer(mu, mu);
        let (values, vectors) = symmetric_eigen(cov);
        let i = (0..3).min_by(|&a, &b| values[a].total_cmp(&values[b]))?;
        let n = vectors.col(i).normalize_or_zero();
        if n == DVec3::ZERO {
            return None;
        }
        Some((n, -n.dot(mu), values[i].max(0.0).sqrt()))
    }

    /// The same plane as `plane` by the closed-form eigen solution: about twenty times
    /// faster, for the per-pixel and per-cell fits of the depth-only segmentation, where the
    /// smallest eigenvalue of a planar patch is well separated from the other two.
    pub fn plane_fast(&self) -> Option<(DVec3, f64, f64)> {
        if self.weight <= 0.0 {
            return None;
        }
        let mu = self.mean();
        let cov = self.outer * (1.0 / self.weight) - outer(mu, mu);
        let (value, n) = smallest_eigen(cov)?;
        Some((n, -n.dot(mu), value.max(0.0).sqrt()))
    }

    /// Mean of (n . x + d)^2 over the points.
    pub fn mean_sq_distance(&self, n: DVec3, d: f64) -> f64 {
        if self.weight <= 0.0 {
            return 0.0;
        }
        let m2 = n.dot(self.outer * n) / self.weight;
        (m2 + 2.0 * d * n.dot(self.mean()) + d * d).max(0.0)
    }
}

pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The smallest eigenvalue of a symmetric 3x3 matrix and its unit eigenvector, in closed
/// form (the trigonometric solution of the characteristic cubic; the vector as the longest
/// cross product of two rows of A - lambda I). None for a matrix with a repeated smallest
/// eigenvalue (no unique direction) or non-finite entries.
pub fn smallest_eigen(a: DMat3) -> Option<(f64, DVec3)> {
    let m = a.to_cols_array_2d();
    let p1 = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let p2 = (m[0][0] - q).powi(2) + (m[1][1] - q).powi(2) + (m[2][2] - q).powi(2) + 2.0 * p1;
    if !p2.is_finite() {
        return None;
    }
    let p = (p2 / 6.0).sqrt();
    if p <= 1e-300 {
        return None;
    }
    let b = (a - DMat3::IDENTITY * q) * (1.0 / p);
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let s = a - DMat3::IDENTITY * lambda;
    let (r0, r1, r2) = (s.row(0), s.row(1), s.row(2));
    let candidates = [r0.cross(r1), r0.cross(r2), r1.cross(r2)];
    let best = candidates
        .into_iter()
        .max_by(|x, y| x.length_squared().total_cmp(&y.length_squared()))?;
    let len = best.length();
    // A near-zero cross product means two eigenvalues coincide with lambda.
    if len.is_nan() || len <= 1e-12 * (p * p).max(1e-300) {
        return None;
    }
    Some((lambda, best / len))
}

/// Eigenvalues and eigenvectors (columns) of a symmetric 3x3 matrix, by cyclic Jacobi.
pub fn symmetric_eigen(m: DMat3) -> ([f64; 3], DMat3) {
    let mut a = m.to_cols_array_2d();
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..32 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        if off < 1e-18 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // a <- J^T a J with the rotation in the (p, q) plane; a is stored by columns, and
            // symmetric, so rows and columns are interchangeable.
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (ap, aq) = (a[p], a[q]);
            for k in 0..3 {
                a[p][k] = c * ap[k] - s * aq[k];
                a[q][k] = s * ap[k] + c * aq[k];
            }
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    // v holds rows of the eigenvector matrix as built; its columns are the eigenvectors.
    let vm = DMat3::from_cols_array_2d(&v).transpose();
    ([a[0][0], a[1][1], a[2][2]], vm)
}

/// The plane of one region, from its back-projected points.
#[derive(Clone, Debug)]
pub struct RegionFit {
    /// Facing the camera: n . C + d > 0.
    pub plane: Plane,
    /// Indices (into the points given) of the inliers of the refit plane.
    pub inliers: Vec<u32>,
    pub inlier_ratio: f64,
    pub rms_m: f64,
}

/// RANSAC + least-squares refit. `depths[i]` is the camera depth of `points[i]`, which sets
/// its inlier threshold: the larger of the linear rule and `ransac_max_sigmas` times the
/// view's depth noise. Returns None only when there are fewer than three points.
pub fn fit_region(
    points: &[DVec3],
    depths: &[f64],
    center: DVec3,
    params: &InitParams,
    noise: &DepthNoise,
    rng: &mut ChaCha8Rng,
) -> Option<RegionFit> {
    if points.len() < 3 {
        return None;
    }
    let threshold = |i: usize| {
        (params.ransac_threshold_m + params.ransac_threshold_per_m * depths[i])
            .max(params.ransac_max_sigmas * noise.sigma(depths[i]))
    };
    let sample: Vec<usize> = if points.len() <= params.ransac_max_points {
        (0..points.len()).collect()
    } else {
        (0..params.ransac_max_points)
            .map(|_| rng.random_range(0..points.len()))
            .collect()
    };
    let mut best: Option<(usize, DVec3, f64)> = None;
    for _ in 0..params.ransac_iters.max(1) {
        let (a, b, c) = (
            sample[rng.random_range(0..sample.len())],
            sample[rng.random_range(0..sample.len())],
            sample[rng.random_range(0..sample.len())],
        );
        let n = (points[b] - points[a]).cross(points[c] - points[a]);
        if n.length_squared() < 1e-16 {
            continue;
        }
        let n = n.normalize();
        let d = -n.dot(points[a]);
        let score = sample
            .iter()
            .filter(|&&i| (n.dot(points[i]) + d).abs() <= threshold(i))
            .count();
        if best.is_none_or(|(s, _, _)| score > s) {
            best = Some((score, n, d));
        }
    }
    let (_, mut n, mut d) = best?;
    let mut inliers = Vec::new();
    let mut rms = 0.0;
    // Two refits: the first moves the RANSAC plane to the least-squares one, the second
    // re-collects inliers around it.
    for _ in 0..2 {
        inliers = (0..points.len())
            .filter(|&i| (n.dot(points[i]) + d).abs() <= threshold(i))
            .map(|i| i as u32)
            .collect();
        let mut m = Moments::default();
        for &i in &inliers {
            m.add(points[i as usize], 1.0);
        }
        if let Some((n2, d2, r)) = m.plane() {
            (n, d, rms) = (n2, d2, r);
        }
    }
    if n.dot(center) + d < 0.0 {
        (n, d) = (-n, -d);
    }
    let inlier_ratio = inliers.len() as f64 / points.len() as f64;
    Some(RegionFit {
        plane: Plane::new(n, d),
        inliers,
        inlier_ratio,
        rms_m: rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;
    use rand::SeedableRng;

    #[test]
    fn ransac_recovers_a_plane_under_forty_percent_outliers() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let n_true = DVec3::new(0.3, -0.4, 0.866).normalize();
        let d_true = -1.5;
        let frame = crate::model::geometry::PlaneFrame::new(n_true, d_true);
        let mut points = Vec::new();
        for i in 0..1000 {
            if i % 5 < 2 {
                // 40% outliers anywhere in a 4 m cube.
                points.push(DVec3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                ));
            } else {
                let q = DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let noise = rng.random_range(-0.005..0.005);
                points.push(frame.to_3d(q) + n_true * noise);
            }
        }
        let depths = vec![2.0; points.len()];
        let center = n_true * 5.0;
        let fit = fit_region(
            &points,
            &depths,
            center,
            &InitParams::default(),
            &DepthNoise::default(),
            &mut rng,
        )
        .unwrap();
        let angle = fit
            .plane
            .normal
            .dot(n_true)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(angle < 0.5, "normal off by {angle} deg");
        assert!((fit.plane.d - d_true).abs() < 0.01, "d = {}", fit.plane.d);
        assert!(
            (fit.inlier_ratio - 0.6).abs() < 0.05,
            "inlier ratio {}",
            fit.inlier_ratio
        );
    }

    #[test]
    fn the_fitted_normal_faces_the_camera() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let points: Vec<DVec3> = (0..100)
            .map(|i| DVec3::new((i % 10) as f64, (i / 10) as f64, 0.0))
            .collect();
        let depths = vec![1.0; 100];
        let below = fit_region(
            &points,
            &depths,
            DVec3::new(0.0, 0.0, -3.0),
            &InitParams::default(),
            &DepthNoise::default(),
            &mut rng,
        );
        let fit = below.unwrap();
        assert!(fit.plane.normal.z < -0.99 && fit.plane.d.abs() < 1e-9);
    }

    #[test]
    fn a_sphere_patch_has_a_low_inlier_share() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut points = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                let (a, b) = (i as f64 / 40.0 * 2.0 - 1.0, j as f64 / 40.0 * 2.0 - 1.0);
                points.push(DVec3::new(a, b, 3.0 - (a * a + b * b)));
            }
        }
        let depths = vec![1.0; points.len()];
        let fit = fit_region(
            &points,
            &depths,
            DVec3::new(0.0, 0.0, 10.0),
            &InitParams::default(),
            &DepthNoise::default(),
            &mut rng,
        )
        .unwrap();
        assert!(fit.inlier_ratio < InitParams::default().min_inlier_ratio);
    }

    #[test]
    fn moments_give_the_same_plane_after_an_affine_map_as_the_mapped_points() {
        let pts = [
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(1.0, 0.0, 1.1),
            DVec3::new(0.0, 1.0, 0.9),
            DVec3::ONE,
        ];
        let (a, b) = (1.1, DVec3::new(0.2, -0.3, 0.5));
        let mut m = Moments::default();
        let mut mapped = Moments::default();
        for p in pts {
            m.add(p, 1.0);
            mapped.add(p * a + b, 1.0);
        }
        let x = m.affine(a, b);
        assert!((x.sum - mapped.sum).length() < 1e-12);
        let diff = (x.outer - mapped.outer)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |s, v| s.max(v.abs()));
        assert!(diff < 1e-12, "outer moments differ by {diff}");
    }

    #[test]
    fn the_closed_form_smallest_eigenpair_matches_jacobi() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let v = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let u = DVec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            // A flat covariance like a plane patch's: two large axes, one small.
            let m = outer(v, v) + outer(u, u) + DMat3::IDENTITY * 1e-4;
            let (vals, vecs) = symmetric_eigen(m);
            let i = (0..3).min_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap();
            let (l, n) = smallest_eigen(m).unwrap();
            assert!((l - vals[i]).abs() < 1e-9, "{l} vs {}", vals[i]);
            assert!(n.dot(vecs.col(i)).abs() > 1.0 - 1e-6);
        }
        assert!(smallest_eigen(DMat3::IDENTITY).is_none());
    }

    #[test]
    fn symmetric_eigen_diagonalizes() {
        let m = DMat3::from_cols_array(&[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 1.0]);
        let (vals, vecs) = symmetric_eigen(m);
        for (i, value) in vals.iter().enumerate() {
            let v = vecs.col(i);
            assert!((m * v - v * *value).length() < 1e-9);
        }
    }
}
