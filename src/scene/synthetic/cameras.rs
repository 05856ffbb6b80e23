//! Camera placement for synthetic rooms: every camera inside the room, away from walls and
//! outside every box, aimed across the room at content. `orbit` rings the room's interior and
//! looks at the far side (walls, floor, boxes and their edges all in view); `random` scatters
//! positions. Deterministic given the spec's seed.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::spec::SceneSpec;
use super::world::World;
use crate::scene::{Camera, Intrinsics};

/// The interior point farthest from every wall on a coarse grid: a safe centre for the ring
/// even in L-shaped rooms whose centroid may be near a wall or outside.
pub fn interior_center(world: &World) -> DVec2 {
    let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
    for p in &world.footprint {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let mut best = (f64::NEG_INFINITY, (lo + hi) * 0.5);
    for i in 0..=40 {
        for j in 0..=40 {
            let p = lo + (hi - lo) * DVec2::new(i as f64 / 40.0, j as f64 / 40.0);
            if world.inside_room(p) {
                let d = world.wall_distance(p);
                if d > best.0 {
                    best = (d, p);
                }
            }
        }
    }
    best.1
}

fn usable(world: &World, eye: DVec3) -> bool {
    world.inside_room(eye.truncate())
        && world.wall_distance(eye.truncate()) > 0.35
        && !world.inside_box(eye, 0.3)
}

pub fn place(spec: &SceneSpec, world: &World) -> Vec<Camera> {
    let c = &spec.cameras;
    let k = Intrinsics::from_fov(c.width, c.height, c.fov_deg);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x0ca3_e7a5);
    let center = interior_center(world);
    let [z_lo, z_hi] = c.height_range;
    let mut cams = Vec::with_capacity(c.count);
    let mut attempt = 0usize;
    while cams.len() < c.count {
        let i = cams.len();
        attempt += 1;
        if attempt > 400 * c.count + 1000 {
            break;
        }
        let (eye2, look_dir) = if c.layout == "random" || attempt > 200 * c.count {
            // Also the fall-back when an orbit cannot be placed (a room crowded with boxes).
            let mut lo = DVec2::splat(f64::INFINITY);
            let mut hi = DVec2::splat(f64::NEG_INFINITY);
            for p in &world.footprint {
                lo = lo.min(*p);
                hi = hi.max(*p);
            }
            let p = lo + (hi - lo) * DVec2::new(rng.random(), rng.random());
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            (p, DVec2::from_angle(a))
        } else {
            let a =
                std::f64::consts::TAU * i as f64 / c.count as f64 + rng.random_range(-0.15..0.15);
            let dir = DVec2::from_angle(a);
            let reach = world.wall_hit(center, dir).unwrap_or(1.0);
            let frac = rng.random_range(0.35..0.7);
            // Looking back through the centre sees the opposite walls, floor and the boxes.
            (
                center + dir * reach * frac,
                -dir.rotate(DVec2::from_angle(rng.random_range(-0.6..0.6))),
            )
        };
        let eye = DVec3::new(eye2.x, eye2.y, rng.random_range(z_lo..=z_hi));
        if !usable(world, eye) {
            continue;
        }
        let Some(far) = world.wall_hit(eye2, look_dir) else {
            continue;
        };
        if far < 1.0 {
            continue;
        }
        let hit = eye2 + look_dir * far;
        // Every fourth view tilts up to see the ceiling edges; the rest look down at the floor's.
        let target_z = if i % 4 == 3 {
            0.85 * world.height
        } else {
            rng.random_range(0.2..0.9)
        };
        let target = DVec3::new(hit.x, hit.y, target_z);
        cams.push(Camera::look_at(k, eye, target, DVec3::Z));
    }
    cams
}
