//! Pinhole cameras in OpenCV convention (x right, y down, z forward; pixel centres at +0.5),
//! stored as world-to-camera. Conversions from other conventions happen in the loaders.

use glam::{DMat3, DMat4, DVec2, DVec3};
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// A centred camera with the given horizontal field of view.
    pub fn from_fov(width: u32, height: u32, fov_x_deg: f64) -> Self {
        let fx = 0.5 * width as f64 / (0.5 * fov_x_deg.to_radians()).tan();
        Intrinsics {
            width,
            height,
            fx,
            fy: fx,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        }
    }

    pub fn pixel_count(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    /// Rotation part of world-to-camera.
    pub rotation: DMat3,
    /// Translation part of world-to-camera: x_cam = R x_world + t.
    pub translation: DVec3,
}

/// The rotation by `axis_angle` (axis times angle in radians; zero is the identity).
pub fn rotation_from_axis_angle(axis_angle: DVec3) -> DMat3 {
    let a = axis_angle.length();
    if a > 0.0 {
        DMat3::from_axis_angle(axis_angle / a, a)
    } else {
        DMat3::IDENTITY
    }
}

impl Camera {
    pub fn new(intrinsics: Intrinsics, world_to_camera: DMat4) -> Self {
        Camera {
            intrinsics,
            rotation: DMat3::from_mat4(world_to_camera),
            translation: world_to_camera.w_axis.truncate(),
        }
    }

    /// A camera at `eye` looking at `target` with world `up` roughly up in the image.
    pub fn look_at(intrinsics: Intrinsics, eye: DVec3, target: DVec3, up: DVec3) -> Self {
        let z = (target - eye).normalize();
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        // Rows of R are the camera axes in world coordinates.
        let rotation = DMat3::from_cols(x, y, z).transpose();
        Camera {
            intrinsics,
            rotation,
            translation: -(rotation * eye),
        }
    }

    pub fn world_to_camera(&self) -> DMat4 {
        DMat4::from_cols(
            self.rotation.x_axis.extend(0.0),
            self.rotation.y_axis.extend(0.0),
            self.rotation.z_axis.extend(0.0),
            self.translation.extend(1.0),
        )
    }

    /// The camera turned by `rot` (axis times angle, in its own axes) and then shifted by
    /// `trans` (its own axes): x_cam -> exp(rot) x_cam + trans. `splat::CameraGrad` is the
    /// gradient against this perturbation.
    pub fn perturbed(&self, rot: DVec3, trans: DVec3) -> Camera {
        let turn = rotation_from_axis_angle(rot);
        Camera {
            intrinsics: self.intrinsics,
            rotation: turn * self.rotation,
            translation: turn * self.translation + trans,
        }
    }

    pub fn camera_to_world(&self) -> DMat4 {
        self.world_to_camera().inverse()
    }

    pub fn center(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    pub fn to_camera(&self, world: DVec3) -> DVec3 {
        self.rotation * world + self.translation
    }

    /// Pixel coordinates (continuous, centres at +0.5) and camera z, or None behind the camera.
    pub fn project(&self, world: DVec3) -> Option<(DVec2, f64)> {
        let c = self.to_camera(world);
        if c.z <= 1e-9 {
            return None;
        }
        let k = &self.intrinsics;
        Some((
            DVec2::new(k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy),
            c.z,
        ))
    }

    /// Camera-frame direction through a pixel position, with z = 1.
    pub fn ray_camera(&self, pixel: DVec2) -> DVec3 {
        let k = &self.intrinsics;
        DVec3::new((pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy, 1.0)
    }

    /// World-space ray (origin, direction with camera z = 1) through a pixel position.
    pub fn ray_world(&self, pixel: DVec2) -> (DVec3, DVec3) {
        (
            self.center(),
            self.rotation.transpose() * self.ray_camera(pixel),
        )
    }

    /// Checks that the pose is finite and its rotation orthonormal with determinant +1.
    pub fn validate(&self) -> Result<(), String> {
        let r = self.rotation;
        if !(r.is_finite() && self.translation.is_finite()) {
            return Err("pose has a NaN or infinite entry".into());
        }
        let err = (r * r.transpose() - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, b| a.max(b.abs()));
        if err > 1e-4 || (r.determinant() - 1.0).abs() > 1e-4 {
            return Err(format!(
                "pose rotation is not a rotation (|R R^T - I| = {err:.2e}, det = {:.4})",
                r.determinant()
            ));
        }
        let k = &self.intrinsics;
        if ![k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) || k.fx <= 0.0 || k.fy <= 0.0 {
            return Err("intrinsics must be finite with positive focal lengths".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_projects_the_target_to_the_principal_point() {
        let k = Intrinsics::from_fov(320, 240, 70.0);
        let cam = Camera::look_at(
            k,
            DVec3::new(1.0, 2.0, 1.5),
            DVec3::new(4.0, 3.0, 1.0),
            DVec3::Z,
        );
        let (px, z) = cam.project(DVec3::new(4.0, 3.0, 1.0)).unwrap();
        assert!((px - DVec2::new(160.0, 120.0)).length() < 1e-9);
        assert!(z > 0.0);
        assert!(cam.validate().is_ok());
        assert!((cam.center() - DVec3::new(1.0, 2.0, 1.5)).length() < 1e-12);
        // World up appears as image up (negative y).
        let (up, _) = cam.project(DVec3::new(4.0, 3.0, 1.5)).unwrap();
        assert!(up.y < 120.0);
    }
}
