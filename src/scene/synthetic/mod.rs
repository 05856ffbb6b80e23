//! The synthetic scene generator, the built-in default dataset: a room with boxes from a scene
//! spec, cameras placed inside it, a CPU ray caster for images and exact buffers, priors that
//! imitate monocular networks and SAM (or a structured-light RGB-D sensor's depth), and exact
//! ground truth (`StructuredModel`, mesh, per-view plane ids). Produces an ordinary `Dataset`, so every later stage treats it like real data.

pub mod cameras;
pub mod noise;
pub mod observed;
pub mod observed_region;
pub mod random;
pub mod render;
pub mod sensor;
pub mod spec;
pub mod texture;
pub mod truth;
pub mod world;

use glam::DVec3;
use image::RgbImage;
use rayon::prelude::*;

pub use random::{parse_random, random_spec, random_summary};
pub use render::Render;
pub use spec::SceneSpec;

use crate::model::mesh::PlaneMesh;
use crate::scene::{Dataset, GroundTruth, SceneError, View};

/// A generated scene: the dataset as a loader would return it, plus the exact per-view buffers
/// (true depth and normals) that tests compare against.
pub struct Synthetic {
    pub dataset: Dataset,
    pub exact: Vec<Render>,
    pub world: world::World,
    /// For each world face, the model planes its visible part became.
    pub planes_from_face: Vec<Vec<usize>>,
}

/// Generates the dataset of a spec (validated first).
pub fn generate(spec: &SceneSpec) -> Result<Dataset, SceneError> {
    Ok(generate_full(spec)?.dataset)
}

pub fn generate_full(spec: &SceneSpec) -> Result<Synthetic, SceneError> {
    spec.validate().map_err(|p| SceneError::Invalid {
        path: format!("scene spec '{}'", spec.name),
        problem: p,
    })?;
    let world = world::World::build(spec);
    let truth = truth::build(&world);
    let cams = cameras::place(spec, &world);
    if cams.len() < spec.cameras.count {
        return Err(SceneError::Invalid {
            path: format!("scene spec '{}'", spec.name),
            problem: format!(
                "could place only {} of {} cameras inside the room and outside every box",
                cams.len(),
                spec.cameras.count
            ),
        });
    }
    let c = cameras::interior_center(&world);
    let light = DVec3::new(c.x, c.y, 0.9 * world.height);
    // Views render in parallel inside; priors per view are cheap and seeded per view.
    let exact: Vec<Render> = cams
        .iter()
        .map(|cam| render::render(&world, &truth, cam, light))
        .collect();
    let views: Vec<View> = cams
        .par_iter()
        .zip(exact.par_iter())
        .enumerate()
        .map(|(i, (cam, r))| {
            let p = noise::make(
                r,
                cam,
                &spec.priors,
                &truth.plane_kind,
                spec.seed.wrapping_mul(1000) + i as u64,
            );
            let (w, h) = (cam.intrinsics.width, cam.intrinsics.height);
            let image = RgbImage::from_raw(w, h, r.rgb.iter().flatten().copied().collect())
                .expect("sized buffer");
            View {
                name: format!("frame_{i:04}"),
                image_path: None,
                camera: tracked(cam, i, &spec.priors, spec.seed),
                image,
                depth: Some(p.depth),
                normals: p.normals,
                mask: p.mask,
            }
        })
        .collect();
    let mesh = PlaneMesh::from_model(&truth.model);
    let view_truths: Vec<observed::ViewTruth> = views
        .iter()
        .zip(&exact)
        .zip(&cams)
        .map(|((v, r), cam)| observed::ViewTruth {
            name: v.name.clone(),
            camera: *cam,
            plane_ids: &r.plane,
        })
        .collect();
    let observed = observed::record(
        &world,
        &truth.model,
        &view_truths,
        &crate::scene::observed::ObservedParams::default(),
    );
    let gt = GroundTruth {
        plane_ids: exact.iter().map(|r| Some(r.plane.clone())).collect(),
        model: truth.model.clone(),
        mesh: Some(mesh),
        observed: Some(observed),
        cameras: views
            .iter()
            .zip(&cams)
            .any(|(v, c)| v.camera != *c)
            .then(|| cams.clone()),
    };
    let dataset = Dataset {
        name: spec.name.clone(),
        root: None,
        views,
        gt: Some(gt),
        notes: Vec::new(),
    };
    Ok(Synthetic {
        dataset,
        exact,
        world,
        planes_from_face: truth.planes_from_face,
    })
}

/// The pose a tracker would have given view `i` (see `PriorSpec::pose_noise_deg`): the true
/// camera turned about its centre and moved, by seeded random amounts; the first view exact.
fn tracked(
    camera: &crate::scene::Camera,
    i: usize,
    priors: &spec::PriorSpec,
    seed: u64,
) -> crate::scene::Camera {
    use glam::{DMat3, DQuat};
    use rand::{Rng, SeedableRng};
    if i == 0 || (priors.pose_noise_deg == 0.0 && priors.pose_noise_m == 0.0) {
        return *camera;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15 ^ i as u64);
    let mut direction = || loop {
        let v = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if (0.01..=1.0).contains(&v.length_squared()) {
            break v.normalize();
        }
    };
    let (axis, shift) = (direction(), direction());
    let angle = priors.pose_noise_deg.to_radians() * rng.random_range(0.5..1.5);
    let distance = priors.pose_noise_m * rng.random_range(0.5..1.5);
    // World-to-camera R' = R A^T about the centre C: the camera turns by A and its centre
    // moves to C + shift.
    let a = DMat3::from_quat(DQuat::from_axis_angle(axis, angle));
    let rotation = camera.rotation * a.transpose();
    let centre = camera.center() + shift * distance;
    crate::scene::Camera {
        intrinsics: camera.intrinsics,
        rotation,
        translation: -(rotation * centre),
    }
}
