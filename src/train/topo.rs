//! L_topo (paper Eq. 4-5): for one view's adjacency observation of planes i and j, mu_ij and
//! sigma2_ij of the shared boundary pixels B_ij against the image l_ij of the planes'
//! intersection line (`model::residual`, the one definition that assembly and the app use
//! too), the weight w_ij = exp(-(mu + sigma2) / tau), and the gradient of mu_ij with respect
//! to both planes' (n, d). w_ij is held constant in the gradient.

use glam::DVec3;

use crate::model::geometry::{LineImage, Plane};
use crate::model::residual::residual_of;
use crate::scene::Camera;

/// dL/dn and dL/dd of one plane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlaneGrad {
    pub n: DVec3,
    pub d: f64,
}

impl std::ops::AddAssign for PlaneGrad {
    fn add_assign(&mut self, o: Self) {
        self.n += o.n;
        self.d += o.d;
    }
}

/// One observation's statistics (pixels) and gradients of mu_ij.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TopoTerm {
    pub mu: f64,
    pub sigma2: f64,
    pub w: f64,
    pub dmu_di: PlaneGrad,
    pub dmu_dj: PlaneGrad,
}

/// The statistics of B_ij (`boundary`, integer pixels, centres at +0.5) against the projected
/// intersection of `pi` and `pj`; None when the planes are (nearly) parallel or the line's
/// image is degenerate (it passes through the camera centre).
pub fn topo_term(
    cam: &Camera,
    pi: Plane,
    pj: Plane,
    boundary: &[[u32; 2]],
    tau: f64,
) -> Option<TopoTerm> {
    let li = LineImage::of_planes(cam, &pi, &pj)?;
    let res = residual_of(&li, boundary)?;
    let (l, norm) = (li.l, li.norm);
    let mut dmu_dl = DVec3::ZERO;
    for &p in boundary {
        let (s, x) = li.signed_distance(p);
        // d|s|/dl = sign(s) (x / |l01| - s (l0, l1, 0) / |l01|^2)
        let ds = x / norm - s * DVec3::new(l.x, l.y, 0.0) / (norm * norm);
        dmu_dl += s.signum() * ds;
    }
    dmu_dl /= boundary.len() as f64;
    // l = K^-T m, so dL/dm = K^-1 dL/dl.
    let g_m = li.k_inv_t.transpose() * dmu_dl;
    let ([nci, ncj], [dci, dcj]) = (li.n_cam, li.d_cam);
    let (g_nci, g_ncj) = (-dcj * g_m, dci * g_m);
    let (g_dci, g_dcj) = (ncj.dot(g_m), -nci.dot(g_m));
    // n_c = R n and d_c = n . C + d.
    let rt = cam.rotation.transpose();
    let c = cam.center();
    Some(TopoTerm {
        mu: res.mu,
        sigma2: res.sigma2,
        w: res.weight(tau),
        dmu_di: PlaneGrad {
            n: rt * g_nci + c * g_dci,
            d: g_dci,
        },
        dmu_dj: PlaneGrad {
            n: rt * g_ncj + c * g_dcj,
            d: g_dcj,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    fn camera() -> Camera {
        let k = Intrinsics::from_fov(96, 72, 70.0);
        Camera::look_at(
            k,
            DVec3::new(2.0, 0.5, 1.4),
            DVec3::new(4.0, 3.5, 1.0),
            DVec3::Z,
        )
    }

    /// Wall x = 5 (normal -x, facing the camera) and wall y = 4 (normal -y).
    fn planes() -> (Plane, Plane) {
        (
            Plane {
                normal: DVec3::new(-1.0, 0.0, 0.0),
                d: 5.0,
            },
            Plane {
                normal: DVec3::new(0.0, -1.0, 0.0),
                d: 4.0,
            },
        )
    }

    /// Pixels along the projection of the true corner line x = 5, y = 4, shifted by `off` px.
    fn boundary(cam: &Camera, off: f64) -> Vec<[u32; 2]> {
        (0..30)
            .filter_map(|k| {
                let (p, _) = cam.project(DVec3::new(5.0, 4.0, 0.2 + 0.08 * k as f64))?;
                let (x, y) = (p.x - 0.5 + off, p.y - 0.5);
                (x >= 0.0 && y >= 0.0 && x < 96.0 && y < 72.0)
                    .then(|| [x.round() as u32, y.round() as u32])
            })
            .collect()
    }

    #[test]
    fn boundary_on_the_projected_line_has_sub_pixel_mean_distance() {
        let cam = camera();
        let (a, b) = planes();
        let b_px = boundary(&cam, 0.0);
        assert!(b_px.len() > 10);
        let t = topo_term(&cam, a, b, &b_px, 50.0).unwrap();
        assert!(t.mu < 0.8, "mu {}", t.mu);
        assert!(t.w > 0.95);
        let far = topo_term(&cam, a, b, &boundary(&cam, 12.0), 50.0).unwrap();
        assert!(
            far.mu > 8.0 && far.w < t.w,
            "shifted boundary: mu {}",
            far.mu
        );
    }

    #[test]
    fn training_assembly_and_the_app_see_the_same_mu() {
        let cam = camera();
        let (a, b) = planes();
        let obs = crate::init::AdjacencyObservation {
            boundary: boundary(&cam, 3.0),
            ..Default::default()
        };
        let t = topo_term(&cam, a, b, &obs.boundary, 50.0).unwrap();
        let asm = crate::assemble::verify::observation_mu(&cam, &a, &b, &obs);
        let app = crate::app::topology::edge_stats(&cam, &a, &b, &obs).unwrap();
        assert!(t.mu > 2.0, "mu {}", t.mu);
        assert_eq!(asm, Some(t.mu));
        assert_eq!((app.mu, app.sigma2, app.w), (t.mu, t.sigma2, t.w));
    }

    #[test]
    fn parallel_planes_have_no_line() {
        let cam = camera();
        let a = Plane {
            normal: DVec3::X,
            d: -1.0,
        };
        let b = Plane {
            normal: DVec3::X,
            d: -2.0,
        };
        assert!(topo_term(&cam, a, b, &[[10, 10]], 50.0).is_none());
    }

    #[test]
    fn mu_gradient_matches_finite_differences() {
        let cam = camera();
        let (a, b) = planes();
        // A boundary off the line, so mu is smooth around the planes.
        let b_px = boundary(&cam, 5.0);
        let a = Plane {
            normal: (a.normal + DVec3::new(0.0, 0.05, 0.02)).normalize(),
            d: 5.1,
        };
        let t = topo_term(&cam, a, b, &b_px, 50.0).unwrap();
        let mu = |a: Plane, b: Plane| topo_term(&cam, a, b, &b_px, 50.0).unwrap().mu;
        let eps = 1e-6;
        let check = |an: f64, fd: f64, what: &str| {
            assert!(
                (an - fd).abs() < 1e-4 * an.abs().max(1.0),
                "{what}: analytic {an}, fd {fd}"
            );
        };
        for k in 0..3 {
            let mut e = DVec3::ZERO;
            e[k] = eps;
            let tilt = |p: Plane, e: DVec3| Plane::new(p.normal + e, p.d);
            let fd = (mu(tilt(a, e), b) - mu(tilt(a, -e), b)) / (2.0 * eps);
            check(t.dmu_di.n[k], fd, "dmu/dn_i");
            let fd = (mu(a, tilt(b, e)) - mu(a, tilt(b, -e))) / (2.0 * eps);
            check(t.dmu_dj.n[k], fd, "dmu/dn_j");
        }
        let fd =
            (mu(Plane { d: a.d + eps, ..a }, b) - mu(Plane { d: a.d - eps, ..a }, b)) / (2.0 * eps);
        check(t.dmu_di.d, fd, "dmu/dd_i");
        let fd =
            (mu(a, Plane { d: b.d + eps, ..b }) - mu(a, Plane { d: b.d - eps, ..b })) / (2.0 * eps);
        check(t.dmu_dj.d, fd, "dmu/dd_j");
    }
}
