//! Per-view pose refinement in training (`TrainConfig::pose_refine`), as the camera
//! optimizers of nerfstudio and gsplat do it: each training view carries a 6-DoF correction of
//! the pose initialization gave it, learned from the gradient of L_rgb and L_geo with respect
//! to the camera (the CPU rasterizer's `camera_grad`), with
//! its own Adam, rates and start. L_geo's depth residual (rendered depth against the plane's
//! depth D_pi) is left out of it: for Gaussians on their plane the two depths move together
//! with the camera, but the rasterizer holds the plane-depth ratio constant, so its share and
//! D_pi's do not cancel and the pair biased the poses (tracked_room, 1500 iterations: 11.9 to
//! 13.8 mm median error); what L_geo says through coverage and normals stays.
//! Initialization's planar bundle adjustment fixes what the
//! planes see; what they leave free (a view's position along the only edge it sees, a group
//! of views and the one wall they alone see) only the images can tie.
//!
//! The planes hold the world in place (they learn in stage 2 only and slowly; the Gaussians
//! are anchored to them), so no view is fixed. Held-out views keep their poses: they have no
//! gradient, and evaluating on them measures the scene, not a pose fitted to the test image.
//! A view whose correction would pass `pose_max_deg` / `pose_max_m` stops where it is and is
//! reported with the reason, as initialization's refinement reports it.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

use super::adam::Adam64;
use crate::scene::camera::rotation_from_axis_angle as rotation;
use crate::scene::Camera;
use crate::splat::CameraGrad;

/// One view's learned correction: x_cam -> turn x_cam + shift on the camera it started with.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ViewPose {
    pub view: usize,
    /// Axis times angle (radians), in the camera's axes.
    pub turn: [f64; 3],
    /// Metres, in the camera's axes (its centre moves by as much).
    pub shift: [f64; 3],
    /// Steps this view has learned in (its Adam's step count).
    pub visits: u32,
    pub adam: Adam64,
    /// Why the view stopped learning, if it did (a bound reached).
    pub held: Option<String>,
}

impl ViewPose {
    pub fn new(view: usize) -> Self {
        ViewPose {
            view,
            adam: Adam64::new(6),
            ..Default::default()
        }
    }

    fn turn_matrix(&self) -> DMat3 {
        rotation(DVec3::from_array(self.turn))
    }

    /// `base` with this correction.
    pub fn apply(&self, base: &Camera) -> Camera {
        base.perturbed(DVec3::from_array(self.turn), DVec3::from_array(self.shift))
    }

    pub fn degrees(&self) -> f64 {
        DVec3::from_array(self.turn).length().to_degrees()
    }

    pub fn metres(&self) -> f64 {
        DVec3::from_array(self.shift).length()
    }

    /// One Adam step on `g` at rates `lr_rot` (radians) and `lr_trans` (metres); a step that
    /// would take the correction past the bounds is not taken, and the view is held.
    pub fn step(&mut self, g: CameraGrad, lr_rot: f64, lr_trans: f64, bounds: (f64, f64)) {
        if self.held.is_some() {
            return;
        }
        let grads = [g.trans.x, g.trans.y, g.trans.z, g.rot.x, g.rot.y, g.rot.z];
        if !grads.iter().all(|x| x.is_finite()) {
            return;
        }
        self.visits += 1;
        let mut delta = [0.0; 6];
        self.adam.step(&mut delta, &grads, self.visits, |i| {
            if i < 3 {
                lr_trans
            } else {
                lr_rot
            }
        });
        let dv = DVec3::new(delta[0], delta[1], delta[2]);
        let dw = rotation(DVec3::new(delta[3], delta[4], delta[5]));
        // exp(dw) (Q x + u) + dv: the step is a perturbation of the current camera.
        let q = dw * self.turn_matrix();
        let u = dw * DVec3::from_array(self.shift) + dv;
        let turn = axis_angle(q);
        let (deg, m) = (turn.length().to_degrees(), u.length());
        if deg > bounds.0 || m > bounds.1 {
            self.held = Some(format!(
                "its correction would reach {deg:.2} deg / {:.1} cm, past the limits of \
                 {:.1} deg / {:.1} cm",
                100.0 * m,
                bounds.0,
                100.0 * bounds.1
            ));
            return;
        }
        self.turn = turn.to_array();
        self.shift = u.to_array();
    }
}

fn axis_angle(r: DMat3) -> DVec3 {
    let (axis, angle) = DQuat::from_mat3(&r).normalize().to_axis_angle();
    axis * angle
}

/// What training's pose refinement did, for reports: per training view its correction.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseReport {
    pub views: Vec<PoseReportView>,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseReportView {
    pub view: usize,
    pub rotation_deg: f64,
    pub translation_m: f64,
    pub held: Option<String>,
}

impl PoseReport {
    pub fn new(poses: &[ViewPose]) -> Self {
        PoseReport {
            views: poses
                .iter()
                .filter(|p| p.visits > 0 || p.held.is_some())
                .map(|p| PoseReportView {
                    view: p.view,
                    rotation_deg: p.degrees(),
                    translation_m: p.metres(),
                    held: p.held.clone(),
                })
                .collect(),
        }
    }

    /// The median correction (degrees, metres) over the views that learned.
    pub fn median(&self) -> (f64, f64) {
        let mut d: Vec<f64> = self.views.iter().map(|v| v.rotation_deg).collect();
        let mut m: Vec<f64> = self.views.iter().map(|v| v.translation_m).collect();
        (crate::init::median(&mut d), crate::init::median(&mut m))
    }
}

impl std::fmt::Display for PoseReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (deg, m) = self.median();
        let max = self.views.iter().max_by(|a, b| {
            (a.rotation_deg * 0.035 + a.translation_m)
                .total_cmp(&(b.rotation_deg * 0.035 + b.translation_m))
        });
        write!(
            f,
            "poses refined in training: {} views, median correction {deg:.3} deg / {:.1} mm",
            self.views.len(),
            1000.0 * m
        )?;
        if let Some(v) = max {
            write!(
                f,
                ", largest view {} ({:.3} deg / {:.1} mm)",
                v.view,
                v.rotation_deg,
                1000.0 * v.translation_m
            )?;
        }
        for v in self.views.iter().filter(|v| v.held.is_some()) {
            write!(
                f,
                "; view {} held: {}",
                v.view,
                v.held.as_deref().unwrap_or("")
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    fn camera() -> Camera {
        Camera::look_at(
            Intrinsics::from_fov(64, 48, 60.0),
            DVec3::new(0.5, -2.0, 1.2),
            DVec3::new(0.0, 1.0, 1.0),
            DVec3::Z,
        )
    }

    /// The correction is a perturbation of the camera as `Camera::perturbed` makes it, so a
    /// gradient taken against that perturbation is followed downhill.
    #[test]
    fn a_step_composes_as_camera_perturbed_does() {
        let base = camera();
        let mut p = ViewPose::new(0);
        p.turn = [0.01, -0.02, 0.005];
        p.shift = [0.03, 0.0, -0.01];
        let cam = p.apply(&base);
        let (w, v) = (
            DVec3::new(-0.002, 0.001, 0.003),
            DVec3::new(0.001, -0.002, 0.0),
        );
        let want = cam.perturbed(w, v);
        let q = rotation(w) * p.turn_matrix();
        p.turn = axis_angle(q).to_array();
        p.shift = (rotation(w) * DVec3::from_array(p.shift) + v).to_array();
        let got = p.apply(&base);
        assert!((got.rotation - want.rotation).abs_diff_eq(DMat3::ZERO, 1e-12));
        assert!((got.translation - want.translation).length() < 1e-12);
    }

    /// A quadratic pull toward a target pose: Adam's steps bring the camera there.
    #[test]
    fn steps_follow_the_gradient_to_the_target_pose() {
        let base = camera();
        let target = base.perturbed(
            DVec3::new(0.01, -0.008, 0.004),
            DVec3::new(0.02, 0.01, -0.03),
        );
        let mut p = ViewPose::new(0);
        for k in 0..600 {
            let cam = p.apply(&base);
            // Linearised residual in the camera's axes: d(turn), d(shift) toward the target.
            let rel = target.rotation * cam.rotation.transpose();
            let dw = axis_angle(rel);
            let dv = target.translation - rel * cam.translation;
            let decay = 0.1f64.powf(k as f64 / 600.0);
            p.step(
                CameraGrad {
                    trans: -dv,
                    rot: -dw,
                },
                1e-3 * decay,
                1e-3 * decay,
                (5.0, 0.5),
            );
        }
        let (deg, m) = crate::init::planes::pose_refine::pose_difference(&p.apply(&base), &target);
        assert!(deg < 0.01 && m < 1e-3, "{deg} deg, {m} m from the target");
    }

    #[test]
    fn a_view_that_would_pass_the_bounds_is_held() {
        let mut p = ViewPose::new(3);
        for _ in 0..200 {
            p.step(
                CameraGrad {
                    trans: DVec3::new(-1.0, 0.0, 0.0),
                    rot: DVec3::ZERO,
                },
                1e-3,
                1e-3,
                (1.0, 0.05),
            );
        }
        assert!(
            p.held.is_some(),
            "a steady pull of 20 cm must reach the 5 cm bound"
        );
        assert!(p.metres() <= 0.05 && p.metres() > 0.04, "{} m", p.metres());
    }
}
