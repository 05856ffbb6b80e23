//! The CPU ray caster (rayon, one ray per pixel centre): RGB under simple Lambertian lighting,
//! camera-z depth, world normals and the ground-truth plane id of every pixel.

use glam::DVec3;
use rayon::prelude::*;

use super::texture::Material;
use super::truth::Truth;
use super::world::{point_in_ring, World};
use crate::model::geometry::pixel_centre;
use crate::scene::Camera;

/// Exact per-pixel buffers of one view, row-major.
pub struct Render {
    pub rgb: Vec<[u8; 3]>,
    /// Camera z in metres; 0 where the ray hits nothing.
    pub depth: Vec<f32>,
    /// World-space unit normal of the surface hit (facing the camera).
    pub normal: Vec<DVec3>,
    /// Model plane id, -1 where nothing is hit.
    pub plane: Vec<i32>,
    /// Luminance of the surface's albedo (before lighting), 0 where nothing is hit: the
    /// sensor model drops depth on dark materials.
    pub albedo: Vec<f32>,
}

/// The model plane a hit on a face belongs to: one candidate is the usual case; a face split
/// into several regions is resolved by which region holds the point.
fn plane_of_hit(truth: &Truth, face: usize, point: DVec3) -> i32 {
    let cands = &truth.planes_from_face[face];
    match cands.len() {
        0 => -1,
        1 => cands[0] as i32,
        _ => cands
            .iter()
            .find(|&&p| {
                let plane = &truth.model.planes[p];
                let f = crate::model::geometry::PlaneFrame::of(&plane.plane);
                let q = f.to_2d(point);
                plane
                    .polygons
                    .iter()
                    .any(|poly| point_in_ring(q, &f.ring_to_2d(&poly.outer)))
            })
            .map_or(-1, |&p| p as i32),
    }
}

/// Colour, depth, normal and albedo luminance of one pixel's hit.
type Shaded = ([u8; 3], f32, DVec3, f32);

pub fn render(world: &World, truth: &Truth, camera: &Camera, light: DVec3) -> Render {
    let k = camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let rows: Vec<Vec<(Option<Shaded>, i32)>> = (0..h)
        .into_par_iter()
        .map(|y| {
            (0..w)
                .map(|x| {
                    let (o, dir) = camera.ray_world(pixel_centre(x, y));
                    let Some(hit) = world.intersect(o, dir) else {
                        return (None, -1);
                    };
                    let face = &world.faces[hit.face];
                    let n = face.frame.normal;
                    let albedo = face.material.albedo(face.frame.to_2d(hit.point));
                    let to_light = light - hit.point;
                    let dist2 = to_light.length_squared();
                    let lambert = n.dot(to_light.normalize()).max(0.0);
                    // Ambient keeps unlit faces readable; the falloff gives gentle gradients.
                    let shade = 0.38 + 0.75 * lambert * (6.0 / (6.0 + dist2));
                    let c = (albedo * shade).clamp(DVec3::ZERO, DVec3::ONE) * 255.0;
                    let rgb = [c.x.round() as u8, c.y.round() as u8, c.z.round() as u8];
                    // Camera z of the hit equals t, since the ray direction has camera z = 1.
                    (
                        Some((rgb, hit.t as f32, n, Material::luminance(albedo) as f32)),
                        plane_of_hit(truth, hit.face, hit.point),
                    )
                })
                .collect()
        })
        .collect();
    let mut out = Render {
        rgb: Vec::with_capacity(w * h),
        depth: Vec::with_capacity(w * h),
        normal: Vec::with_capacity(w * h),
        plane: Vec::with_capacity(w * h),
        albedo: Vec::with_capacity(w * h),
    };
    for (px, plane) in rows.into_iter().flatten() {
        let (rgb, depth, normal, albedo) = px.unwrap_or(([0, 0, 0], 0.0, DVec3::ZERO, 0.0));
        out.rgb.push(rgb);
        out.albedo.push(albedo);
        out.depth.push(depth);
        out.normal.push(normal);
        out.plane.push(plane);
    }
    out
}
