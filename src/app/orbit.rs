//! The viewport's orbit camera (drag to orbit, right- or middle-drag to pan, scroll to zoom,
//! snap to any training camera) around a world "up" direction, and how that direction is found
//! for a dataset: the synthetic rooms are z-up, but a real capture's world is whatever frame
//! its first camera had (3DMatch / 7-Scenes, SUN3D: y down), so orbiting about z would roll
//! and tilt the room on its side.

use glam::DVec3;

use crate::init::InitResult;
use crate::scene::{Camera, Dataset, Intrinsics};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    pub target: DVec3,
    pub yaw: f64,
    pub pitch: f64,
    pub distance: f64,
    pub fov_y_deg: f64,
    /// World up (unit): yaw turns about it and pitch is the elevation above its horizon.
    pub up: DVec3,
}

/// Cameras whose mean up is within this angle of +z are taken to live in a z-up world, which
/// keeps the synthetic rooms' views exactly as they were.
const Z_UP_TOLERANCE_DEG: f64 = 30.0;
/// A plane whose normal is within this angle of the cameras' mean up is a floor, ceiling or
/// table top candidate for the exact up.
const LEVEL_PLANE_DEG: f64 = 25.0;

/// The world's up direction for a dataset: +z when the cameras agree with it; otherwise the
/// normal of the largest level plane (floor, ceiling, table) near the cameras' mean up (people
/// hold cameras roughly upright, but tilted up or down, so the mean alone is a few degrees
/// off); the mean itself when there is no such plane; +z without cameras.
pub fn world_up(dataset: &Dataset, init: &InitResult) -> DVec3 {
    // The image's up (-y) in world coordinates, per camera.
    let sum: DVec3 = dataset
        .views
        .iter()
        .map(|v| v.camera.rotation.transpose() * DVec3::NEG_Y)
        .sum();
    let Some(mean) = sum.try_normalize() else {
        return DVec3::Z;
    };
    if mean.dot(DVec3::Z) >= Z_UP_TOLERANCE_DEG.to_radians().cos() {
        return DVec3::Z;
    }
    let level = LEVEL_PLANE_DEG.to_radians().cos();
    init.planes
        .iter()
        .filter_map(|p| {
            let n = p.plane.normal.try_normalize()?;
            let n = if n.dot(mean) < 0.0 { -n } else { n };
            (n.dot(mean) >= level).then_some((p.pixels, n))
        })
        .max_by_key(|(pixels, _)| *pixels)
        .map_or(mean, |(_, n)| n)
}

/// What the views see: the per-axis median of their depth points, and the box from the 5th to
/// the 95th percentile around it. A capture's bounds reach through windows and into far
/// sensor noise, so their middle is off to one side of the room; these are not. None without
/// depth.
pub fn seen_extent(dataset: &Dataset) -> Option<(DVec3, DVec3, DVec3)> {
    let mut axes: [Vec<f64>; 3] = Default::default();
    // Every 53rd pixel: some 6000 points of a 640x480 view, enough for percentiles.
    for p in dataset.depth_points(53) {
        for (a, x) in axes.iter_mut().zip(p.to_array()) {
            a.push(x);
        }
    }
    if axes[0].is_empty() {
        return None;
    }
    let mut at = |q: f64| {
        let v: Vec<f64> = axes
            .iter_mut()
            .map(|a| {
                let i = ((a.len() - 1) as f64 * q).round() as usize;
                *a.select_nth_unstable_by(i, f64::total_cmp).1
            })
            .collect();
        DVec3::new(v[0], v[1], v[2])
    };
    Some((at(0.5), at(0.05), at(0.95)))
}

impl OrbitCamera {
    /// Frames the box `lo`..`hi` about `centre` from the current direction: the pivot at the
    /// centre, far enough back for the box to fill the view (the "Fit view" action).
    pub fn fit(&mut self, centre: DVec3, lo: DVec3, hi: DVec3) {
        let radius = 0.5 * (hi - lo).length().max(0.5);
        self.target = centre;
        self.distance = 1.1 * radius / (0.5 * self.fov_y_deg.to_radians()).tan();
    }

    /// Keeps the eye and the viewing direction but moves the pivot along the view to the depth
    /// of `point`, so that orbiting and zooming turn about the middle of the room, not a point
    /// 1.5 m in front of the camera.
    pub fn pivot_at_depth_of(&mut self, point: DVec3) {
        let eye = self.eye();
        let forward = (self.target - eye).normalize_or_zero();
        let depth = (point - eye).dot(forward).max(0.5);
        self.target = eye + forward * depth;
        self.distance = depth;
    }

    /// Looks at the middle of a bounding box from outside and above it (z up).
    pub fn framing(lo: DVec3, hi: DVec3) -> Self {
        Self::framing_up(lo, hi, DVec3::Z)
    }

    /// Looks at the middle of a bounding box from outside and above it, `up` being up.
    pub fn framing_up(lo: DVec3, hi: DVec3, up: DVec3) -> Self {
        let size = (hi - lo).length().max(1.0);
        OrbitCamera {
            target: (lo + hi) * 0.5,
            yaw: -2.2,
            pitch: 0.75,
            distance: 0.9 * size,
            fov_y_deg: 55.0,
            up: up.try_normalize().unwrap_or(DVec3::Z),
        }
    }

    /// Two horizontal axes that, with `up`, make a right-handed frame; for z up they are x and
    /// y, so yaw means what it always did there.
    fn horizon(&self) -> (DVec3, DVec3) {
        let up = self.up;
        let x = DVec3::X - up * up.x;
        let e1 = x
            .try_normalize()
            .unwrap_or_else(|| (DVec3::Y - up * up.y).normalize());
        (e1, up.cross(e1))
    }

    pub fn eye(&self) -> DVec3 {
        let (e1, e2) = self.horizon();
        let dir = e1 * (self.pitch.cos() * self.yaw.cos())
            + e2 * (self.pitch.cos() * self.yaw.sin())
            + self.up * self.pitch.sin();
        self.target + dir * self.distance
    }

    pub fn camera(&self, width: u32, height: u32) -> Camera {
        let fy = 0.5 * height as f64 / (0.5 * self.fov_y_deg.to_radians()).tan();
        let k = Intrinsics {
            width,
            height,
            fx: fy,
            fy,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        };
        Camera::look_at(k, self.eye(), self.target, self.up)
    }

    /// Places the orbit at a training camera: same eye, looking the same way (the orbit has no
    /// roll, so a camera held askew shows level).
    pub fn snap_to(&mut self, cam: &Camera) {
        let eye = cam.center();
        let forward = cam.rotation.transpose() * DVec3::Z;
        self.distance = 1.5;
        self.target = eye + forward * self.distance;
        let back = -forward;
        let (e1, e2) = self.horizon();
        self.pitch = back.dot(self.up).clamp(-0.999, 0.999).asin();
        self.yaw = back.dot(e2).atan2(back.dot(e1));
        let k = cam.intrinsics;
        self.fov_y_deg = (2.0 * (0.5 * k.height as f64 / k.fy).atan()).to_degrees();
    }

    pub(super) fn handle_input(&mut self, response: &egui::Response, ui: &egui::Ui) -> bool {
        let mut changed = false;
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.yaw -= d.x as f64 * 0.01;
            self.pitch = (self.pitch + d.y as f64 * 0.01).clamp(-1.5, 1.5);
            changed = true;
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
        {
            let d = response.drag_delta();
            let cam = self.camera(100, 100);
            let right = cam.rotation.transpose() * DVec3::X;
            let down = cam.rotation.transpose() * DVec3::Y;
            let scale = self.distance * 0.002;
            self.target += (-right * d.x as f64 - down * d.y as f64) * scale;
            changed = true;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.distance = (self.distance * (-scroll as f64 * 0.002).exp()).clamp(0.05, 200.0);
                changed = true;
            }
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::geometry::Plane;

    fn k() -> Intrinsics {
        Intrinsics::from_fov(640, 480, 60.0)
    }

    #[test]
    fn snapping_to_a_level_camera_reproduces_it_for_any_up() {
        for up in [
            DVec3::Z,
            DVec3::NEG_Y,
            DVec3::new(0.1, -1.0, 0.2).normalize(),
        ] {
            let eye = DVec3::new(0.5, -0.3, 1.2);
            // Looking along a horizontal direction of this world.
            let side = up.any_orthonormal_vector();
            let cam = Camera::look_at(k(), eye, eye + side * 2.0, up);
            let mut o = OrbitCamera::framing_up(DVec3::ZERO, DVec3::ONE, up);
            o.snap_to(&cam);
            let back = o.camera(640, 480);
            assert!((back.center() - eye).length() < 1e-9, "up {up}");
            assert!(
                (back.rotation - cam.rotation)
                    .abs()
                    .to_cols_array()
                    .iter()
                    .all(|v| *v < 1e-9),
                "up {up}: {:?} vs {:?}",
                back.rotation,
                cam.rotation
            );
        }
    }

    #[test]
    fn z_up_keeps_the_old_yaw_axes() {
        let o = OrbitCamera::framing(DVec3::ZERO, DVec3::ONE);
        let (e1, e2) = o.horizon();
        assert_eq!((e1, e2), (DVec3::X, DVec3::Y));
    }

    #[test]
    fn opencv_world_cameras_give_minus_y_up_and_a_level_plane_refines_it() {
        use crate::init::GlobalPlane;
        use crate::scene::View;
        // Cameras tilted 20 degrees down in a y-down world (the first camera's frame).
        let tilt = 20f64.to_radians();
        let views: Vec<View> = (0..4)
            .map(|i| {
                let yaw = i as f64 * 1.5;
                let fwd = DVec3::new(yaw.sin() * tilt.cos(), tilt.sin(), yaw.cos() * tilt.cos());
                let cam = Camera::look_at(k(), DVec3::ZERO, fwd, DVec3::NEG_Y);
                View {
                    name: format!("v{i}"),
                    image_path: None,
                    camera: cam,
                    image: image::RgbImage::new(1, 1),
                    depth: None,
                    normals: None,
                    mask: None,
                }
            })
            .collect();
        let dataset = Dataset {
            name: "t".into(),
            root: None,
            views,
            gt: None,
            notes: Vec::new(),
        };
        let mean = world_up(&dataset, &InitResult::default());
        assert!(mean.dot(DVec3::NEG_Y) > 0.99, "{mean}");
        let floor = DVec3::new(0.02, -1.0, 0.01).normalize();
        let init = InitResult {
            planes: vec![
                GlobalPlane {
                    plane: Plane::new(DVec3::X, 0.0),
                    pixels: 9000,
                    ..Default::default()
                },
                GlobalPlane {
                    plane: Plane::new(-floor, 0.0),
                    pixels: 5000,
                    ..Default::default()
                },
            ],
            ..Default::default()
        };
        assert!((world_up(&dataset, &init) - floor).length() < 1e-12);
    }
}
