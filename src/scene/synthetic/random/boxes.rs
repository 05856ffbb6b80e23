//! The boxes of a generated room: furniture against the walls and free-standing, wall
//! shelves and cupboards, boxes stacked on others, and thin ones (pictures, boards, screens,
//! mats), each drawn until it fits with gaps far above any rounding.

use glam::DVec2;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::super::spec::{box_corners, signed_area, BoxSpec, SceneSpec};
use super::super::world::{point_in_ring, ring_distance, segment_distance};
use super::{bounds, pick, round_to, uf};

/// Gaps kept between boxes and from walls they do not stand against (m): far above any
/// rounding, so no validity check is decided by the last bit of a sine.
const BOX_GAP: f64 = 0.05;
const WALL_GAP: f64 = 0.1;

/// Up to twelve boxes (fewer in small rooms), each drawn until it fits: clear of the walls
/// (or touching the one it stands against), of the other boxes (or standing on one) and of
/// the keep-out points; a box that does not fit in 40 tries is left out.
pub(super) fn draw_boxes(
    rng: &mut ChaCha8Rng,
    spec: &SceneSpec,
    fp: &[DVec2],
    keep_out: &[DVec2],
) -> Vec<BoxSpec> {
    let area = signed_area(fp).abs();
    let max = ((area / 2.0) as u32).min(12);
    let n = rng.random_range(0..=max);
    let mut boxes: Vec<BoxSpec> = Vec::new();
    for _ in 0..n {
        for _ in 0..40 {
            let Some((b, base)) = draw_box(rng, spec, fp, &boxes) else {
                continue;
            };
            if fits(&b, base, fp, &boxes, keep_out) {
                let mut trial = spec.clone();
                trial.boxes = boxes.clone();
                trial.boxes.push(b.clone());
                if trial.validate().is_ok() {
                    boxes.push(b);
                    break;
                }
            }
        }
    }
    boxes
}

/// A wall to stand against: a point `t` along edge `i` and the edge's direction and inward
/// normal.
struct WallSpot {
    edge: usize,
    point: DVec2,
    along: DVec2,
    inward: DVec2,
}

/// A spot on a wall long enough for `length` (plus end gaps), drawn along the footprint's
/// perimeter.
fn wall_spot(rng: &mut ChaCha8Rng, fp: &[DVec2], length: f64) -> Option<WallSpot> {
    let n = fp.len();
    let edges: Vec<(usize, DVec2, DVec2)> = (0..n)
        .filter_map(|i| Some((i, *fp.get(i)?, *fp.get((i + 1) % n)?)))
        .filter(|(_, a, b)| (*b - *a).length() >= length + 2.0 * WALL_GAP)
        .collect();
    let weights: Vec<f64> = edges.iter().map(|(_, a, b)| (*b - *a).length()).collect();
    if edges.is_empty() {
        return None;
    }
    let &(edge, a, b) = edges.get(pick(rng, &weights))?;
    let len = (b - a).length();
    let along = (b - a) / len;
    let half = 0.5 * length + WALL_GAP;
    let t = round_to(rng.random_range(half..(len - half).max(half + 1e-6)), 0.01);
    Some(WallSpot {
        edge,
        point: a + along * t,
        along,
        // Counter-clockwise footprint: the room is left of each edge.
        inward: along.perp(),
    })
}

/// A box standing against a wall spot, `length` along it and `depth` into the room. The
/// footprint's edges are axis-aligned, so the box keeps yaw 0 with its sizes swapped as the
/// wall runs: its corners then meet the wall exactly, without a rotation's rounding.
fn against_wall(spot: &WallSpot, length: f64, depth: f64, z: f64, h: f64) -> BoxSpec {
    // Walls lie on the 5 cm grid and depths on a 5 mm one, so the centre is on a 2.5 mm grid.
    let c = spot.point + spot.inward * (0.5 * depth);
    let c = DVec2::new(round_to(c.x, 0.0025), round_to(c.y, 0.0025));
    let size = if spot.along.x.abs() > 0.5 {
        [length, depth, h]
    } else {
        [depth, length, h]
    };
    BoxSpec {
        center: [c.x, c.y],
        size: [size[0], size[1], size[2]],
        z,
        yaw_deg: 0.0,
        material: None,
    }
}

/// A point inside the footprint's bounding box (the caller checks the rest).
fn room_point(rng: &mut ChaCha8Rng, fp: &[DVec2]) -> DVec2 {
    let (lo, hi) = bounds(fp);
    DVec2::new(
        round_to(rng.random_range(lo.x..hi.x), 0.01),
        round_to(rng.random_range(lo.y..hi.y), 0.01),
    )
}

/// One candidate box and, when it stands against a wall or on a box, which: `Wall(i)` or
/// `On(j)`.
fn draw_box(
    rng: &mut ChaCha8Rng,
    spec: &SceneSpec,
    fp: &[DVec2],
    boxes: &[BoxSpec],
) -> Option<(BoxSpec, Base)> {
    let h_room = spec.room.height;
    let u = uf;
    let (mut b, base) = match pick(rng, &[0.3, 0.25, 0.15, 0.15, 0.15]) {
        // Furniture against a wall: cupboards, desks, a wardrobe.
        0 => {
            let length = u(rng, 0.5, 2.0, 0.01);
            let depth = u(rng, 0.35, 0.8, 0.01);
            let h = u(rng, 0.4, 2.0f64.min(h_room - 0.3), 0.01);
            let spot = wall_spot(rng, fp, length)?;
            (
                against_wall(&spot, length, depth, 0.0, h),
                Base::Wall(spot.edge),
            )
        }
        // Free-standing furniture, rotated in half the draws: tables, chairs, a sofa.
        1 => {
            let c = room_point(rng, fp);
            let yaw = if rng.random_bool(0.5) {
                0.0
            } else {
                f64::from(rng.random_range(-60..=60i32))
            };
            (
                BoxSpec {
                    center: [c.x, c.y],
                    size: [
                        u(rng, 0.4, 1.6, 0.01),
                        u(rng, 0.4, 1.0, 0.01),
                        u(rng, 0.3, 1.1, 0.01),
                    ],
                    z: 0.0,
                    yaw_deg: yaw,
                    material: None,
                },
                Base::Floor,
            )
        }
        // A wall shelf (a plank) or a wall cupboard, off the floor.
        2 => {
            let length = u(rng, 0.6, 1.8, 0.01);
            let depth = u(rng, 0.2, 0.35, 0.01);
            let h = if rng.random_bool(0.5) {
                u(rng, 0.03, 0.06, 0.005)
            } else {
                u(rng, 0.3, 0.6, 0.01)
            };
            let z = u(rng, 0.9, (h_room - h - 0.3).min(2.0), 0.01);
            let spot = wall_spot(rng, fp, length)?;
            (
                against_wall(&spot, length, depth, z, h),
                Base::Wall(spot.edge),
            )
        }
        // A box on top of another that stands on the floor, with a smaller footprint.
        3 => {
            let lowers: Vec<usize> = boxes
                .iter()
                .enumerate()
                .filter(|(_, l)| {
                    l.z == 0.0 && l.size[0] >= 0.4 && l.size[1] >= 0.4 && l.size[2] <= 1.3
                })
                .map(|(i, _)| i)
                .collect();
            if lowers.is_empty() {
                return None;
            }
            let j = *lowers.get(rng.random_range(0..lowers.len() as u32) as usize)?;
            let l = boxes.get(j)?;
            let sx = u(rng, 0.25, 0.8, 0.01) * l.size[0];
            let sy = u(rng, 0.25, 0.8, 0.01) * l.size[1];
            let h = u(rng, 0.15, 0.5, 0.01);
            let yaw = l.yaw_deg
                + if rng.random_bool(0.5) {
                    0.0
                } else {
                    f64::from(rng.random_range(-30..=30i32))
                };
            // Somewhere on the lower box's top; `fits` checks it stays within it.
            let (s, co) = l.yaw_deg.to_radians().sin_cos();
            let off = DVec2::new(
                u(rng, -0.5, 0.5, 0.01) * (l.size[0] - sx),
                u(rng, -0.5, 0.5, 0.01) * (l.size[1] - sy),
            );
            let c =
                DVec2::from(l.center) + DVec2::new(co * off.x - s * off.y, s * off.x + co * off.y);
            (
                BoxSpec {
                    center: [round_to(c.x, 0.01), round_to(c.y, 0.01)],
                    size: [round_to(sx, 0.01), round_to(sy, 0.01), h],
                    z: l.z + l.size[2],
                    yaw_deg: yaw,
                    material: None,
                },
                Base::On(j),
            )
        }
        // Thin ones: a picture on a wall, a board against one, a free-standing screen, a mat.
        _ => match pick(rng, &[0.35, 0.25, 0.2, 0.2]) {
            0 => {
                let length = u(rng, 0.4, 1.2, 0.01);
                let h = u(rng, 0.3, 0.8, 0.01);
                let z = u(rng, 0.9, (h_room - h - 0.2).min(1.6), 0.01);
                let depth = u(rng, 0.03, 0.05, 0.005);
                let spot = wall_spot(rng, fp, length)?;
                (
                    against_wall(&spot, length, depth, z, h),
                    Base::Wall(spot.edge),
                )
            }
            1 => {
                let length = u(rng, 0.6, 1.6, 0.01);
                let h = u(rng, 0.6, 2.0f64.min(h_room - 0.2), 0.01);
                let depth = u(rng, 0.03, 0.08, 0.005);
                let spot = wall_spot(rng, fp, length)?;
                (
                    against_wall(&spot, length, depth, 0.0, h),
                    Base::Wall(spot.edge),
                )
            }
            2 => {
                let c = room_point(rng, fp);
                (
                    BoxSpec {
                        center: [c.x, c.y],
                        size: [
                            u(rng, 0.03, 0.08, 0.005),
                            u(rng, 0.8, 1.5, 0.01),
                            u(rng, 1.0, 1.8, 0.01),
                        ],
                        z: 0.0,
                        yaw_deg: f64::from(rng.random_range(-90..=90i32)),
                        material: None,
                    },
                    Base::Floor,
                )
            }
            _ => {
                let c = room_point(rng, fp);
                (
                    BoxSpec {
                        center: [c.x, c.y],
                        size: [
                            u(rng, 1.0, 2.0, 0.01),
                            u(rng, 0.8, 1.5, 0.01),
                            u(rng, 0.03, 0.05, 0.005),
                        ],
                        z: 0.0,
                        yaw_deg: f64::from(rng.random_range(-20..=20i32)),
                        material: None,
                    },
                    Base::Floor,
                )
            }
        },
    };
    b.material = match pick(rng, &[0.75, 0.1, 0.05, 0.05, 0.05]) {
        0 => None,
        1 => Some("dark".into()),
        2 => Some("wood".into()),
        3 => Some("fabric".into()),
        _ => Some("plain".into()),
    };
    Some((b, base))
}

/// What a candidate box rests on or against, which it may touch.
#[derive(Clone, Copy, PartialEq)]
enum Base {
    Floor,
    Wall(usize),
    On(usize),
}

/// Whether a candidate is inside the room with the gaps kept, clear of the other boxes (but
/// on its base, when it has one) and of the keep-out points.
fn fits(b: &BoxSpec, base: Base, fp: &[DVec2], boxes: &[BoxSpec], keep_out: &[DVec2]) -> bool {
    let corners = box_corners(b);
    let centre = DVec2::from(b.center);
    // A hair inside the box, so that corners on the wall they stand against count as inside.
    let inner: Vec<DVec2> = corners
        .iter()
        .map(|p| *p + (centre - *p).normalize_or_zero() * 1e-4)
        .collect();
    if !inner.iter().all(|p| point_in_ring(*p, fp)) {
        return false;
    }
    let n = fp.len();
    for i in 0..n {
        let (Some(a), Some(c)) = (fp.get(i), fp.get((i + 1) % n)) else {
            return false;
        };
        // A box on another is inside it, and the one below keeps the gaps.
        if base == Base::Wall(i) || matches!(base, Base::On(_)) {
            continue;
        }
        if quad_segment_distance(&corners, *a, *c) < WALL_GAP {
            return false;
        }
    }
    if keep_out
        .iter()
        .any(|k| point_in_ring(*k, &corners) || ring_distance(*k, &corners) < 1.2)
    {
        return false;
    }
    if let Base::On(j) = base {
        let Some(l) = boxes.get(j) else {
            return false;
        };
        let lower = box_corners(l);
        let on_top = corners
            .iter()
            .all(|p| point_in_ring(*p, &lower) && ring_distance(*p, &lower) > 0.02);
        if !on_top {
            return false;
        }
    }
    boxes.iter().enumerate().all(|(j, o)| {
        if base == Base::On(j) {
            return true;
        }
        let apart_in_z = b.z > o.z + o.size[2] + 0.02 || o.z > b.z + b.size[2] + 0.02;
        apart_in_z || quad_distance(&corners, &box_corners(o)) >= BOX_GAP
    })
}

/// Plan distance between two convex quads, 0 where they overlap.
fn quad_distance(a: &[DVec2], b: &[DVec2]) -> f64 {
    if a.iter().any(|p| point_in_ring(*p, b)) || b.iter().any(|p| point_in_ring(*p, a)) {
        return 0.0;
    }
    let n = b.len();
    (0..n)
        .filter_map(|i| Some(quad_segment_distance(a, *b.get(i)?, *b.get((i + 1) % n)?)))
        .fold(f64::INFINITY, f64::min)
}

/// Plan distance between a convex quad's outline and a segment, 0 where they cross.
fn quad_segment_distance(q: &[DVec2], a: DVec2, b: DVec2) -> f64 {
    let n = q.len();
    let mut best = f64::INFINITY;
    for i in 0..n {
        let (Some(p), Some(r)) = (q.get(i), q.get((i + 1) % n)) else {
            continue;
        };
        if segments_cross(*p, *r, a, b) {
            return 0.0;
        }
        best = best
            .min(segment_distance(*p, a, b))
            .min(segment_distance(*r, a, b))
            .min(segment_distance(a, *p, *r))
            .min(segment_distance(b, *p, *r));
    }
    if point_in_ring(a, q) {
        return 0.0;
    }
    best
}

fn segments_cross(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> bool {
    let orient = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
    orient(a, b, c) * orient(a, b, d) < 0.0 && orient(c, d, a) * orient(c, d, b) < 0.0
}
