//! Plane-anchored Gaussian initialization (paper section 3.2, first paragraph): one Gaussian per
//! grid pixel of each planar region, placed where the pixel's ray meets the region's current
//! global plane (D_pi, not the noisy depth prior), flattened along the plane normal and
//! coloured from the image; optionally free Gaussians from the depth prior where no plane is.
//! It does not train anything.

use glam::{DMat3, DQuat, DVec3};

use crate::init::InitResult;
use crate::model::geometry::{pixel_centre, Plane};
use crate::scene::{Dataset, View};
use crate::splat::{sh_coeffs, HostGaussians, SH_C0};

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AnchorParams {
    /// Grid stride in pixels inside planar regions (the paper's "(H/4, W/4)" grid: 4).
    pub stride_px: u32,
    /// Grid stride for free Gaussians on pixels with no plane but a depth prior; 0: none.
    /// They belong to no plane (plane id -1): L_geo pulls them only where they render onto a
    /// plane's pixels, L_topo and plane control never see them.
    pub free_stride_px: u32,
    /// Free Gaussians are made only when the planes cover less than this share of the pixels
    /// with depth (`init::report::quality`, median over the views; above 1: always). Measured over
    /// 300 iterations on the SUN3D study room (5 real 640x480 frames, planes on 86% of the
    /// depth pixels, held-out frame 0): without free Gaussians the held-out PSNR is 18.35 dB
    /// on all pixels and 19.39 dB on the plane pixels (15.85 dB off them); with them at stride
    /// 4 (8.8k more, 51.1k in all, 16% slower steps) 19.25 and 19.57 dB (18.26 dB off the
    /// planes). Clutter drags no plane either way (L_rgb moves none): the trained planes of
    /// the two runs differ by 0.008 degrees and 0.4 mm on average, and both moved about 0.1
    /// degrees and 0.15 cm from init; without free Gaussians, clutter pixels get only what
    /// plane Gaussians reach by moving and densifying. L_rgb on the plane pixels only
    /// (`TrainConfig::rgb_plane_pixels_only`) is worse: 15.35 dB on all pixels (10.4 off the
    /// planes), 19.21 dB on the plane pixels. The synthetic rooms' planes cover 98-100% of
    /// their depth pixels, so they keep their behaviour; forced on sensor_room (10 views, 150
    /// iterations, 2.5k free Gaussians), PSNR and the plane errors against ground truth did
    /// not change (18.03 against 18.02 dB; 5.24 degrees and 0.445 m mean in both).
    pub free_below_coverage: f64,
    /// In-plane standard deviation as a share of the grid spacing on the plane: 0.6 overlaps
    /// neighbours enough that the initial render has few holes. Wider ones bias the rendered
    /// depth of a slanted plane toward the camera (front-to-back compositing lets the nearer
    /// neighbour win): measured on the demo room's held-out views at the start, the median
    /// depth error is 3.0 cm at 0.7 and 2.0 cm at 0.6, while 0.5 leaves holes (PSNR 20.7 dB).
    pub footprint: f64,
    /// Smallest (normal) scale as a share of the in-plane one: flat, but not degenerate.
    pub flat_ratio: f64,
    /// Initial opacity (3DGS starts at 0.1; anchored Gaussians sit on a known surface, so
    /// they start nearly opaque and the depth they render is that of the plane).
    pub opacity: f64,
    pub sh_degree: u32,
    /// Several views sample the same wall: a sample is left out when one from a view that
    /// samples the plane finer (its colour is sharper) lies within this share of its grid
    /// spacing. 0.6 keeps a view's own grid whole on a frontal plane and about a third of
    /// all views' samples on the demo room; 0 keeps every sample.
    pub cell: f64,
    /// Upper bound on the count; a regular thinning keeps every k-th one beyond it.
    pub max_gaussians: usize,
}

impl Default for AnchorParams {
    fn default() -> Self {
        AnchorParams {
            stride_px: 4,
            free_stride_px: 4,
            free_below_coverage: 0.95,
            footprint: 0.6,
            flat_ratio: 0.02,
            opacity: 0.9,
            sh_degree: 3,
            cell: 0.6,
            max_gaussians: 300_000,
        }
    }
}

impl AnchorParams {
    /// The free-Gaussian stride for this dataset and initialization: `free_stride_px`, or 0
    /// when the planes cover at least `free_below_coverage` of the pixels with depth.
    pub fn free_stride_for(&self, dataset: &Dataset, init: &InitResult) -> u32 {
        if self.free_stride_px == 0 || self.free_below_coverage > 1.0 {
            return self.free_stride_px;
        }
        let coverage = crate::init::report::quality::measure(init, dataset).median_coverage;
        if coverage < self.free_below_coverage {
            self.free_stride_px
        } else {
            0
        }
    }
}

/// Anchored Gaussians and the global plane of each (-1 for free Gaussians).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Anchored {
    pub gaussians: HostGaussians,
    pub plane_ids: Vec<i32>,
}

/// A rotation whose third column is `n`: the Gaussian's shortest axis is the plane normal.
fn frame_with_normal(n: DVec3) -> DQuat {
    let helper = if n.z.abs() < 0.9 { DVec3::Z } else { DVec3::X };
    let t1 = helper.cross(n).normalize();
    let t2 = n.cross(t1);
    DQuat::from_mat3(&DMat3::from_cols(t1, t2, n)).normalize()
}

/// A planar sample before the per-plane thinning: where, how far apart its view samples the
/// plane there, and what it shows.
struct Candidate {
    mean: DVec3,
    spacing: f64,
    rgb: [u8; 3],
    plane: usize,
    /// Position in the input (view, row, column) order, which the output keeps.
    order: usize,
}

/// The candidates left after the per-plane thinning (see `AnchorParams::cell`), in input
/// order.
fn thin_per_plane(cands: Vec<Candidate>, planes: &[DVec3], cell: f64) -> Vec<Candidate> {
    if cell <= 0.0 {
        return cands;
    }
    let mut by_plane: Vec<Vec<Candidate>> = (0..planes.len()).map(|_| Vec::new()).collect();
    for c in cands {
        by_plane[c.plane].push(c);
    }
    let mut out = Vec::new();
    for (p, mut list) in by_plane.into_iter().enumerate() {
        if list.is_empty() {
            continue;
        }
        let mut sp: Vec<f64> = list.iter().map(|c| c.spacing).collect();
        sp.sort_by(f64::total_cmp);
        let size = (cell * sp[sp.len() / 2]).max(1e-6);
        let frame = frame_with_normal(planes[p]);
        let (t1, t2) = (frame * DVec3::X, frame * DVec3::Y);
        // Stable sort: equal spacings keep the input (view, row, column) order.
        list.sort_by(|a, b| a.spacing.total_cmp(&b.spacing));
        // Finest first: a sample is dropped when a kept one lies within `cell` of its own
        // spacing (a view's grid neighbours are a whole spacing apart, so a view never thins
        // itself on a frontal plane; only other views' samples on the same spot go).
        let mut kept: std::collections::HashMap<(i64, i64), Vec<glam::DVec2>> = Default::default();
        for c in list {
            let q = glam::DVec2::new(c.mean.dot(t1), c.mean.dot(t2));
            let r = cell * c.spacing;
            let k = (r / size).ceil() as i64;
            let (cx, cy) = ((q.x / size).floor() as i64, (q.y / size).floor() as i64);
            let near = (-k..=k).any(|dx| {
                (-k..=k).any(|dy| {
                    kept.get(&(cx + dx, cy + dy))
                        .is_some_and(|v| v.iter().any(|o| o.distance(q) < r))
                })
            });
            if !near {
                kept.entry((cx, cy)).or_default().push(q);
                out.push(c);
            }
        }
    }
    out.sort_by_key(|c| c.order);
    out
}

struct Builder {
    g: HostGaussians,
    plane_ids: Vec<i32>,
    coeffs: usize,
}

impl Builder {
    fn push(
        &mut self,
        mean: DVec3,
        rot: DQuat,
        scales: DVec3,
        opacity: f64,
        rgb: [u8; 3],
        plane: i32,
    ) {
        self.g.means.push(mean.as_vec3().to_array());
        self.g
            .quats
            .push([rot.w as f32, rot.x as f32, rot.y as f32, rot.z as f32]);
        self.g.log_scales.push([
            scales.x.ln() as f32,
            scales.y.ln() as f32,
            scales.z.ln() as f32,
        ]);
        let o = opacity.clamp(1e-4, 1.0 - 1e-4);
        self.g.logit_opacities.push((o / (1.0 - o)).ln() as f32);
        for c in rgb {
            self.g.sh.push((c as f32 / 255.0 - 0.5) / SH_C0);
        }
        let rest = (self.coeffs - 1) * 3;
        self.g.sh.extend(std::iter::repeat_n(0.0, rest));
        self.plane_ids.push(plane);
    }
}

fn grid(view: &View, stride: u32) -> impl Iterator<Item = (u32, u32)> {
    let (w, h) = (view.image.width(), view.image.height());
    let s = stride.max(1);
    (s / 2..h)
        .step_by(s as usize)
        .flat_map(move |y| (s / 2..w).step_by(s as usize).map(move |x| (x, y)))
}

/// Builds the anchored Gaussians of every non-skipped view (see the module documentation).
pub fn anchored_gaussians(dataset: &Dataset, init: &InitResult, params: &AnchorParams) -> Anchored {
    let coeffs = sh_coeffs(params.sh_degree);
    let mut b = Builder {
        g: HostGaussians {
            sh_degree: params.sh_degree,
            ..Default::default()
        },
        plane_ids: Vec::new(),
        coeffs,
    };
    let free_stride = params.free_stride_for(dataset, init);
    let mut cands = Vec::new();
    // Free Gaussians go after the planar ones: (mean, scale, colour).
    let mut free: Vec<(DVec3, f64, [u8; 3])> = Vec::new();
    for vi in &init.views {
        let Some(view) = dataset.views.get(vi.view) else {
            continue;
        };
        let (w, h) = (view.image.width(), view.image.height());
        if vi.skipped.is_some() || vi.labels.len() != (w * h) as usize {
            continue;
        }
        let cam = &view.camera;
        let f = 0.5 * (cam.intrinsics.fx + cam.intrinsics.fy);
        let plane_of = vi.plane_labels();
        for (x, y) in grid(view, params.stride_px) {
            let p = plane_of[(y * w + x) as usize];
            let Some(plane) = (p >= 0).then(|| init.planes.get(p as usize)).flatten() else {
                continue;
            };
            let n = plane.plane.normal.normalize();
            let centre = pixel_centre(x as usize, y as usize);
            let Some((mean, depth)) = Plane::new(n, plane.plane.d).pixel_point(cam, centre) else {
                continue;
            };
            // The grid spacing on the plane grows with depth and with the obliqueness of the
            // view (1 / cos along the tilt; its square root as one isotropic compromise).
            let (_, dir) = cam.ray_world(centre);
            let cos = (n.dot(dir.normalize())).abs().max(0.2);
            cands.push(Candidate {
                mean,
                spacing: params.stride_px as f64 * depth / f / cos.sqrt(),
                rgb: view.image.get_pixel(x, y).0,
                plane: p as usize,
                order: cands.len(),
            });
        }
        if free_stride == 0 {
            continue;
        }
        let Some(depth) = view.depth.as_ref() else {
            continue;
        };
        let scale_fix = if vi.depth_scale > 0.0 {
            vi.depth_scale
        } else {
            1.0
        };
        for (x, y) in grid(view, free_stride) {
            let i = (y * w + x) as usize;
            let z = depth[i] as f64 / scale_fix;
            if plane_of[i] >= 0 || !(z.is_finite() && z > 1e-3) {
                continue;
            }
            let (origin, dir) = cam.ray_world(pixel_centre(x as usize, y as usize));
            let s = params.footprint * free_stride as f64 * z / f;
            let rgb = view.image.get_pixel(x, y).0;
            free.push((origin + dir * z, s, rgb));
        }
    }
    let normals: Vec<DVec3> = init
        .planes
        .iter()
        .map(|p| p.plane.normal.normalize())
        .collect();
    for c in thin_per_plane(cands, &normals, params.cell) {
        let s = params.footprint * c.spacing;
        let scales = DVec3::new(s, s, s * params.flat_ratio);
        let n = normals[c.plane];
        b.push(
            c.mean,
            frame_with_normal(n),
            scales,
            params.opacity,
            c.rgb,
            c.plane as i32,
        );
    }
    for (mean, s, rgb) in free {
        b.push(
            mean,
            DQuat::IDENTITY,
            DVec3::splat(s),
            params.opacity * 0.5,
            rgb,
            -1,
        );
    }
    let n = b.plane_ids.len();
    if n > params.max_gaussians && params.max_gaussians > 0 {
        let old_from_new: Vec<usize> = (0..params.max_gaussians)
            .map(|k| k * n / params.max_gaussians)
            .collect();
        b.plane_ids = old_from_new.iter().map(|&g| b.plane_ids[g]).collect();
        b.g = b.g.select(&old_from_new);
    }
    Anchored {
        gaussians: b.g,
        plane_ids: b.plane_ids,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::{GlobalPlane, Region, ViewInit};
    use crate::scene::{Camera, Intrinsics, View};
    use glam::Vec3;

    /// One 16x12 view looking down +y at a wall y = 3 (plane n = (0,-1,0), d = 3), every pixel
    /// on region 0 of plane 0 except the left half of row 0.
    fn wall_scene() -> (Dataset, InitResult) {
        let k = Intrinsics::from_fov(16, 12, 60.0);
        let cam = Camera::look_at(
            k,
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::new(0.0, 3.0, 1.0),
            DVec3::Z,
        );
        let mut image = image::RgbImage::new(16, 12);
        for (x, _, p) in image.enumerate_pixels_mut() {
            *p = image::Rgb([(x * 16) as u8, 128, 200]);
        }
        let view = View {
            name: "v0".into(),
            image_path: None,
            camera: cam,
            image,
            depth: None,
            normals: None,
            mask: None,
        };
        let mut labels = vec![0; 16 * 12];
        labels[..8].fill(-1);
        let init = InitResult {
            views: vec![ViewInit {
                view: 0,
                name: "v0".into(),
                width: 16,
                height: 12,
                labels,
                regions: vec![Region {
                    plane: Some(0),
                    ..Default::default()
                }],
                depth_scale: 1.0,
                ..Default::default()
            }],
            planes: vec![GlobalPlane {
                id: 0,
                plane: Plane::new(DVec3::NEG_Y, 3.0),
                ..Default::default()
            }],
            ..Default::default()
        };
        let ds = Dataset {
            name: "wall".into(),
            root: None,
            views: vec![view],
            gt: None,
            notes: Vec::new(),
        };
        (ds, init)
    }

    #[test]
    fn anchored_gaussians_lie_on_their_plane_flat_along_its_normal() {
        let (ds, init) = wall_scene();
        let a = anchored_gaussians(&ds, &init, &AnchorParams::default());
        // Grid x, y in {2, 6, 10, 14} x {2, 6, 10}: 12 pixels, all planar.
        assert_eq!(a.gaussians.len(), 12);
        assert!(a.plane_ids.iter().all(|&p| p == 0));
        for g in 0..a.gaussians.len() {
            let m = Vec3::from_array(a.gaussians.means[g]);
            assert!((m.y - 3.0).abs() < 1e-4, "mean {m} off the plane y = 3");
            let [w, x, y, z] = a.gaussians.quats[g];
            let q = glam::Quat::from_xyzw(x, y, z, w);
            let axis = q * Vec3::Z;
            assert!(
                axis.y.abs() > 0.999,
                "shortest axis {axis} is not the normal"
            );
            let s = a.gaussians.log_scales[g];
            assert!(s[2] < s[0] - 3.0 && (s[0] - s[1]).abs() < 1e-6);
            assert!(a.gaussians.is_valid(g));
        }
    }

    #[test]
    fn in_plane_scale_follows_the_pixel_footprint_times_the_stride() {
        let (ds, init) = wall_scene();
        let a = anchored_gaussians(&ds, &init, &AnchorParams::default());
        let f = ds.views[0].camera.intrinsics.fx;
        // The central ray is almost perpendicular to the wall at depth 3.
        let expect = 0.6 * 4.0 * 3.0 / f;
        let s = a.gaussians.log_scales[0][0].exp() as f64;
        assert!(
            (s / expect - 1.0).abs() < 0.15,
            "scale {s}, footprint {expect}"
        );
    }

    #[test]
    fn colour_and_opacity_come_from_the_image_and_the_parameters() {
        let (ds, init) = wall_scene();
        let p = AnchorParams {
            sh_degree: 1,
            ..Default::default()
        };
        let a = anchored_gaussians(&ds, &init, &p);
        assert_eq!(a.gaussians.sh.len(), a.gaussians.len() * 4 * 3);
        // First Gaussian: pixel (2, 2), colour (32, 128, 200).
        let dc = &a.gaussians.sh[0..3];
        let rgb: Vec<f32> = dc.iter().map(|c| 0.5 + SH_C0 * c).collect();
        assert!((rgb[0] - 32.0 / 255.0).abs() < 1e-5 && (rgb[2] - 200.0 / 255.0).abs() < 1e-5);
        assert!(a.gaussians.sh[3..12].iter().all(|&c| c == 0.0));
        let o = 1.0 / (1.0 + (-a.gaussians.logit_opacities[0]).exp());
        assert!((o - 0.9).abs() < 1e-5);
    }

    #[test]
    fn the_cap_thins_the_gaussians_and_keeps_their_plane_ids() {
        let (ds, init) = wall_scene();
        let p = AnchorParams {
            stride_px: 1,
            max_gaussians: 50,
            ..Default::default()
        };
        let a = anchored_gaussians(&ds, &init, &p);
        assert_eq!(a.gaussians.len(), 50);
        assert_eq!(a.plane_ids.len(), 50);
    }

    #[test]
    fn skipped_views_and_planes_behind_the_camera_give_no_gaussians() {
        let (ds, mut init) = wall_scene();
        init.planes[0].plane.d = -3.0; // y = -3: behind the camera
        assert!(anchored_gaussians(&ds, &init, &AnchorParams::default())
            .gaussians
            .is_empty());
        let (ds, mut init) = wall_scene();
        init.views[0].skipped = Some("no depth".into());
        assert!(anchored_gaussians(&ds, &init, &AnchorParams::default())
            .gaussians
            .is_empty());
    }

    #[test]
    fn free_gaussians_fill_pixels_without_a_plane_only_when_the_planes_cover_too_little() {
        let (mut ds, mut init) = wall_scene();
        ds.views[0].depth = Some(vec![3.0; 16 * 12]);
        // The top four rows hold no plane: the planes cover two thirds of the depth.
        init.views[0].labels[..64].fill(-1);
        let a = anchored_gaussians(&ds, &init, &AnchorParams::default());
        let free: Vec<usize> = (0..a.plane_ids.len())
            .filter(|&g| a.plane_ids[g] < 0)
            .collect();
        // Grid row y = 2 (x = 2, 6, 10, 14) is free, rows 6 and 10 planar.
        assert_eq!((free.len(), a.plane_ids.len()), (4, 12));
        for &g in &free {
            let m = Vec3::from_array(a.gaussians.means[g]);
            assert!(
                (m.y - 3.0).abs() < 1e-4,
                "free mean {m} is not at the depth prior"
            );
            assert!(a.gaussians.is_valid(g));
        }
        let covered = AnchorParams {
            free_below_coverage: 0.6,
            ..Default::default()
        };
        assert!(anchored_gaussians(&ds, &init, &covered)
            .plane_ids
            .iter()
            .all(|&p| p >= 0));
        let none = AnchorParams {
            free_stride_px: 0,
            ..Default::default()
        };
        assert_eq!(anchored_gaussians(&ds, &init, &none).plane_ids.len(), 8);
    }

    #[test]
    fn a_second_view_of_the_same_wall_adds_no_gaussians() {
        let (mut ds, mut init) = wall_scene();
        ds.views.push(ds.views[0].clone());
        let mut second = init.views[0].clone();
        second.view = 1;
        init.views.push(second);
        let mut p = AnchorParams {
            cell: 0.0,
            ..Default::default()
        };
        assert_eq!(anchored_gaussians(&ds, &init, &p).gaussians.len(), 24);
        p.cell = AnchorParams::default().cell;
        let a = anchored_gaussians(&ds, &init, &p);
        assert_eq!(a.gaussians.len(), 12, "one view's grid, whole");
    }
}
