//! Camera placement for synthetic rooms: every camera inside the room, away from walls and
//! outside every box, aimed across the room at content. `orbit` rings the room's interior and
//! looks at the far side (walls, floor, boxes and their edges all in view); `random` scatters
//! positions; `walk` walks through the room along its middle, there and back, looking ahead and
//! to the sides; `handheld` is that walk with the unsteady height, heading and roll of a
//! camera held in the hand. Deterministic given the spec's seed.

use glam::{DVec2, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::spec::SceneSpec;
use super::world::{point_in_ring, ring_distance, World};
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
    match spec.cameras.layout.as_str() {
        "walk" => walk(spec, world, false),
        "handheld" => walk(spec, world, true),
        "video" => video(spec, world),
        _ => orbit(spec, world),
    }
}

/// The `orbit` and `random` layouts.
fn orbit(spec: &SceneSpec, world: &World) -> Vec<Camera> {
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

/// Grid step (m) of the walkable cells a walk's path is found on.
const CELL: f64 = 0.1;
/// A walk keeps this far (m) from walls and, in plan, from every box a person walks around.
const WALK_CLEARANCE: f64 = 0.3;

/// The `walk` and `handheld` layouts: the views spread over a path through the room's middle,
/// the first half walking it out and the rest walking back between them, each looking ahead
/// and turned to alternate sides, and turned further where a wall or box is close ahead.
fn walk(spec: &SceneSpec, world: &World, handheld: bool) -> Vec<Camera> {
    let c = &spec.cameras;
    let k = Intrinsics::from_fov(c.width, c.height, c.fov_deg);
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x3a1c_0b5e);
    let [z_lo, z_hi] = c.height_range;
    let path = walk_path(world);
    let length = path.length();
    let n = c.count;
    let n_out = n.div_ceil(2);
    let n_back = n - n_out;
    let mut cams = Vec::with_capacity(n);
    for i in 0..n {
        let (s, ahead) = if i < n_out {
            (length * (i as f64 + 0.5) / n_out as f64, 1.0)
        } else {
            let j = (i - n_out) as f64;
            (length * (n_back as f64 - j) / (n_back as f64 + 1.0), -1.0)
        };
        let side = if i % 2 == 0 { 1.0 } else { -1.0 };
        let mut yaw = side * rng.random_range(0.25..0.7);
        let mut lateral = 0.0;
        let mut z = 0.5 * (z_lo + z_hi) + rng.random_range(-0.03..=0.03);
        let mut roll = 0.0;
        if handheld {
            yaw += rng.random_range(-0.2..0.2);
            lateral = rng.random_range(-0.12..0.12);
            z = rng.random_range(z_lo..=z_hi);
            roll = rng.random_range(-4.0f64..4.0).to_radians();
        }
        let target_z = if i % 4 == 3 {
            0.85 * world.height
        } else {
            rng.random_range(0.2..0.9)
        };
        // Where the path itself is unusable (a box beside it at camera height, a doorway too
        // narrow), the nearest usable stand along it.
        let stand = (0..=20).find_map(|step: i32| {
            let shift = 0.15 * f64::from((step + 1) / 2) * if step % 2 == 0 { 1.0 } else { -1.0 };
            let at = (s + shift).clamp(0.0, length);
            let (p, t) = path.at(at);
            let eye2 = p + t.perp() * lateral;
            let eye = DVec3::new(eye2.x, eye2.y, z);
            usable(world, eye).then_some((eye, t * ahead))
        });
        let Some((eye, forward)) = stand else {
            continue;
        };
        let Some(dir) = look_direction(world, eye, forward.rotate(DVec2::from_angle(yaw))) else {
            continue;
        };
        let eye2 = eye.truncate();
        let far = world.wall_hit(eye2, dir).unwrap_or(1.0);
        let hit = eye2 + dir * far;
        let target = DVec3::new(hit.x, hit.y, target_z);
        let look = (target - eye).normalize();
        // Roll turns the up vector about the viewing direction.
        let up = glam::DQuat::from_axis_angle(look, roll) * DVec3::Z;
        cams.push(Camera::look_at(k, eye, target, up));
    }
    // Views the path had no stand for (a room crowded with boxes) stand anywhere usable.
    let (lo, hi) = bounds(&world.footprint);
    let mut attempt = 0;
    while cams.len() < n && attempt < 400 * n {
        attempt += 1;
        let p = lo + (hi - lo) * DVec2::new(rng.random(), rng.random());
        let eye = DVec3::new(p.x, p.y, rng.random_range(z_lo..=z_hi));
        let want = DVec2::from_angle(rng.random_range(0.0..std::f64::consts::TAU));
        if !usable(world, eye) {
            continue;
        }
        let Some(dir) = look_direction(world, eye, want) else {
            continue;
        };
        let far = world.wall_hit(p, dir).unwrap_or(1.0);
        let hit = p + dir * far;
        let target = DVec3::new(hit.x, hit.y, rng.random_range(0.2..0.9));
        cams.push(Camera::look_at(k, eye, target, DVec3::Z));
    }
    cams
}

/// The `video` layout: a continuous capture, as an RGB-D camera's frames are, along the walk's
/// path out and back, the view panning smoothly from side to side (some 50 degrees either way
/// over 3 m of path) and up and down, so that consecutive frames overlap as a sequence's do
/// and keyframe selection has something to choose from.
fn video(spec: &SceneSpec, world: &World) -> Vec<Camera> {
    let c = &spec.cameras;
    let k = Intrinsics::from_fov(c.width, c.height, c.fov_deg);
    let [z_lo, z_hi] = c.height_range;
    let path = walk_path(world);
    let length = path.length();
    let n = c.count.max(1);
    let mut cams = Vec::with_capacity(n);
    let mut last_dir: Option<DVec2> = None;
    for i in 0..n {
        // Along the path and back: u runs 0..2 over the sequence.
        let u = 2.0 * (i as f64 + 0.5) / n as f64;
        let (s, ahead) = if u < 1.0 {
            (length * u, 1.0)
        } else {
            (length * (2.0 - u), -1.0)
        };
        let travelled = length * u;
        let phase = std::f64::consts::TAU * travelled / 3.0;
        let yaw = 0.9 * phase.sin();
        let z = 0.5 * (z_lo + z_hi) + 0.5 * (z_hi - z_lo) * (0.5 * phase).sin();
        let target_z = 0.5 * world.height + 0.3 * world.height * (0.7 * phase).cos();
        let (p, t) = path.at(s.clamp(0.0, length));
        let eye = DVec3::new(p.x, p.y, z);
        if !usable(world, eye) {
            continue;
        }
        let want = (t * ahead).rotate(DVec2::from_angle(yaw));
        // Near a wall or a box the view turns away, but no more than a hand would between two
        // frames: from the last frame's heading towards the one that sees ahead.
        let Some(mut dir) = look_direction(world, eye, want) else {
            continue;
        };
        if let Some(prev) = last_dir {
            let turn = prev.angle_to(dir).clamp(-0.25, 0.25);
            dir = prev.rotate(DVec2::from_angle(turn));
        }
        last_dir = Some(dir);
        let far = world.wall_hit(eye.truncate(), dir).unwrap_or(1.0);
        let hit = eye.truncate() + dir * far;
        let target = DVec3::new(hit.x, hit.y, target_z);
        cams.push(Camera::look_at(k, eye, target, DVec3::Z));
    }
    cams
}

fn bounds(ring: &[DVec2]) -> (DVec2, DVec2) {
    ring.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// The heading nearest `want` that sees at least 1.5 m ahead to a wall and 0.8 m to anything
/// at eye height, else the one that sees farthest to a wall.
fn look_direction(world: &World, eye: DVec3, want: DVec2) -> Option<DVec2> {
    let eye2 = eye.truncate();
    let mut best: Option<(f64, DVec2)> = None;
    for step in 0..=16 {
        let turn = 0.2 * f64::from((step + 1) / 2) * if step % 2 == 0 { 1.0 } else { -1.0 };
        let dir = want.rotate(DVec2::from_angle(turn));
        let Some(far) = world.wall_hit(eye2, dir) else {
            continue;
        };
        let near = world.intersect(eye, dir.extend(0.0)).map_or(far, |h| h.t);
        if far >= 1.5 && near >= 0.8 {
            return Some(dir);
        }
        if best.is_none_or(|(f, _)| far > f) {
            best = Some((far, dir));
        }
    }
    best.map(|(_, d)| d)
}

/// A polyline with arc-length lookup.
struct Path {
    points: Vec<DVec2>,
    /// Arc length at each point.
    at_length: Vec<f64>,
}

impl Path {
    fn length(&self) -> f64 {
        self.at_length.last().copied().unwrap_or(0.0)
    }

    /// The point at arc length `s` and the path's direction there (over +-0.4 m, so that
    /// the grid's steps do not show); +x for a path too short to have one.
    fn at(&self, s: f64) -> (DVec2, DVec2) {
        let point = |s: f64| {
            let i = self.at_length.partition_point(|&l| l < s);
            match (
                i.checked_sub(1).and_then(|j| self.points.get(j)),
                self.points.get(i),
            ) {
                (Some(a), Some(b)) => {
                    let (la, lb) = (self.at_length[i - 1], self.at_length[i]);
                    a.lerp(*b, ((s - la) / (lb - la).max(1e-12)).clamp(0.0, 1.0))
                }
                (None, Some(b)) => *b,
                (Some(a), None) => *a,
                (None, None) => DVec2::ZERO,
            }
        };
        let l = self.length();
        let t = point((s + 0.4).min(l)) - point((s - 0.4).max(0.0));
        (point(s), t.try_normalize().unwrap_or(DVec2::X))
    }
}

/// A path through the middle of the room: on a grid of walkable cells (clear of walls and of
/// every box taller than a mat), the cheapest path between the two cells of good clearance
/// farthest apart, steps costing more near walls and boxes so that the path keeps to the
/// middle; smoothed. In rooms joined by a doorway it passes through the doorway.
fn walk_path(world: &World) -> Path {
    let (lo, hi) = bounds(&world.footprint);
    let nx = ((hi.x - lo.x) / CELL).ceil() as usize;
    let ny = ((hi.y - lo.y) / CELL).ceil() as usize;
    let centre = |i: usize, j: usize| lo + DVec2::new(i as f64 + 0.5, j as f64 + 0.5) * CELL;
    let clearance: Vec<f64> = (0..nx * ny)
        .map(|c| {
            let p = centre(c % nx, c / nx);
            if !world.inside_room(p) {
                return 0.0;
            }
            let boxes = world
                .boxes
                .iter()
                .filter(|(_, _, z1)| *z1 > 0.15)
                .map(|(ring, _, _)| {
                    if point_in_ring(p, ring) {
                        0.0
                    } else {
                        ring_distance(p, ring)
                    }
                })
                .fold(f64::INFINITY, f64::min);
            world.wall_distance(p).min(boxes)
        })
        .collect();
    let free = |c: usize| clearance[c] >= WALK_CLEARANCE;
    let neighbours = |c: usize| {
        let (i, j) = ((c % nx) as i64, (c / nx) as i64);
        [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, -1),
            (-1, 1),
            (1, 1),
        ]
        .into_iter()
        .filter_map(move |(di, dj)| {
            let (a, b) = (i + di, j + dj);
            (a >= 0 && b >= 0 && (a as usize) < nx && (b as usize) < ny).then(|| {
                (
                    b as usize * nx + a as usize,
                    ((di * di + dj * dj) as f64).sqrt(),
                )
            })
        })
    };
    // Dijkstra over free cells; the step cost grows near walls and boxes.
    let sweep = |from: usize| {
        let mut dist = vec![f64::INFINITY; nx * ny];
        let mut prev = vec![usize::MAX; nx * ny];
        let mut heap = std::collections::BinaryHeap::new();
        dist[from] = 0.0;
        heap.push(std::cmp::Reverse((Cost(0.0), from)));
        while let Some(std::cmp::Reverse((Cost(d), c))) = heap.pop() {
            if d > dist[c] {
                continue;
            }
            for (m, step) in neighbours(c) {
                if !free(m) {
                    continue;
                }
                let nd = d + step * CELL * (1.0 + 1.0 / clearance[m].min(clearance[c]));
                if nd < dist[m] {
                    dist[m] = nd;
                    prev[m] = c;
                    heap.push(std::cmp::Reverse((Cost(nd), m)));
                }
            }
        }
        (dist, prev)
    };
    let Some(start) = (0..nx * ny)
        .filter(|&c| free(c))
        .max_by(|&a, &b| clearance[a].total_cmp(&clearance[b]).then(b.cmp(&a)))
    else {
        return Path {
            points: vec![interior_center(world)],
            at_length: vec![0.0],
        };
    };
    // Ends only where a camera has room to look around, not in corners.
    let end_clearance = 0.8f64.min(0.6 * clearance[start]);
    let farthest = |dist: &[f64]| {
        (0..nx * ny)
            .filter(|&c| dist[c].is_finite() && clearance[c] >= end_clearance)
            .max_by(|&a, &b| dist[a].total_cmp(&dist[b]).then(b.cmp(&a)))
            .unwrap_or(start)
    };
    let (d0, _) = sweep(start);
    let a = farthest(&d0);
    let (da, prev) = sweep(a);
    let b = farthest(&da);
    let mut cells = vec![b];
    while let Some(&c) = cells.last() {
        if c == a || prev[c] == usize::MAX {
            break;
        }
        cells.push(prev[c]);
    }
    let raw: Vec<DVec2> = cells.iter().map(|&c| centre(c % nx, c / nx)).collect();
    // A moving average over +-3 cells takes the grid's staircase out of the path.
    let points: Vec<DVec2> = (0..raw.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(3), (i + 4).min(raw.len()));
            raw[a..b].iter().copied().sum::<DVec2>() / (b - a) as f64
        })
        .collect();
    let mut at_length = Vec::with_capacity(points.len());
    let mut total = 0.0;
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            total += (*p - points[i - 1]).length();
        }
        at_length.push(total);
    }
    Path { points, at_length }
}

/// A path cost with a total order, for the Dijkstra heap.
#[derive(Clone, Copy, PartialEq)]
struct Cost(f64);

impl Eq for Cost {}

impl PartialOrd for Cost {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Cost {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}
