//! Generated rooms, the scene `random:SEED`: a population to tune and benchmark defaults on
//! instead of the few built-in rooms. A seed draws a footprint (rectangle, L, T, U, or two rooms
//! joined through a doorway), up to twelve boxes (furniture, wall shelves, stacked, rotated and
//! thin ones), a camera path (orbit, walk-through or hand-held with tracking error), an image
//! size skewed to small, and one of three kinds of priors (a sensor's, a monocular network's,
//! clean ones).
//!
//! The same seed gives the same spec on every machine and run: every draw comes from ChaCha8
//! (one stream per part, so that redrawing the boxes leaves the footprint alone), integers are
//! drawn as `u32`, and drawn lengths are rounded to centimetres and angles to degrees, which
//! with the clearances kept between boxes leaves no acceptance test near its threshold.

use glam::DVec2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::spec::{
    signed_area, CameraSpec, MaterialSpec, PriorSpec, RoomSpec, SceneSpec, SensorSpec,
};
use super::world::World;

mod boxes;
use boxes::draw_boxes;

/// What a scene argument starts with to name a generated room.
pub const PREFIX: &str = "random:";

/// The footprint's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Footprint {
    Rectangle,
    L,
    T,
    U,
    /// Two rectangles joined through a door-wide passage as long as a wall is thick.
    TwoRooms,
}

impl Footprint {
    pub const ALL: [Footprint; 5] = [
        Footprint::Rectangle,
        Footprint::L,
        Footprint::T,
        Footprint::U,
        Footprint::TwoRooms,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Footprint::Rectangle => "rectangular room",
            Footprint::L => "L room",
            Footprint::T => "T room",
            Footprint::U => "U room",
            Footprint::TwoRooms => "two rooms",
        }
    }
}

/// The kind of priors the views carry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Priors {
    /// A structured-light RGB-D capture: sensor depth, no normals, no masks.
    Sensor,
    /// A monocular network's depth and normals and a segmenter's masks, as wrong as those are:
    /// per-view scale, warp, blurred depth edges, walls merged and/or boxes split in masks.
    Monocular,
    /// Network-like priors with little noise and faithful masks.
    Clean,
}

impl Priors {
    pub const ALL: [Priors; 3] = [Priors::Sensor, Priors::Monocular, Priors::Clean];

    pub fn name(self) -> &'static str {
        match self {
            Priors::Sensor => "sensor",
            Priors::Monocular => "monocular",
            Priors::Clean => "clean",
        }
    }

    /// The kind a spec's priors are, as `random_room` draws them.
    pub fn of(p: &PriorSpec) -> Priors {
        if p.depth_model == "sensor" {
            Priors::Sensor
        } else if p.merge_walls_in_masks || p.split_boxes_in_masks || p.depth_edge_blur_px >= 2 {
            Priors::Monocular
        } else {
            Priors::Clean
        }
    }
}

/// The camera layouts a generated room uses (`CameraSpec::layout`).
pub const CAMERA_PATHS: [&str; 3] = ["orbit", "walk", "handheld"];

/// A drawn room: its spec and what was drawn, for summaries and tests.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomRoom {
    pub seed: u64,
    pub footprint: Footprint,
    pub priors: Priors,
    pub spec: SceneSpec,
}

impl RandomRoom {
    /// One line for humans: "T room 6.1x4.3 m, 7 boxes, walk path, 12 views 256x192, sensor
    /// priors", from the spec as it is now (a caller may have shrunk its cameras).
    pub fn summary(&self) -> String {
        describe(self.footprint, &self.spec)
    }
}

/// `Some` when `arg` names a generated room (`random:SEED`): its seed, or why it is not one.
pub fn parse_random(arg: &str) -> Option<Result<u64, String>> {
    let rest = arg.strip_prefix(PREFIX)?;
    Some(rest.parse::<u64>().map_err(|e| {
        format!(
            "the seed after '{PREFIX}' must be a whole number from 0 to {}, not '{rest}' ({e})",
            u64::MAX
        )
    }))
}

/// The spec of generated room `seed` (named `random:SEED`); valid, and its cameras place.
pub fn random_spec(seed: u64) -> SceneSpec {
    random_room(seed).spec
}

/// The summary line of a spec named `random:SEED` (see `RandomRoom::summary`); `None` for other
/// specs.
pub fn random_summary(spec: &SceneSpec) -> Option<String> {
    let seed = parse_random(&spec.name)?.ok()?;
    Some(describe(draw_footprint(seed).0, spec))
}

fn describe(footprint: Footprint, spec: &SceneSpec) -> String {
    let (lo, hi) = bounds(&spec.footprint());
    let c = &spec.cameras;
    let path = match c.layout.as_str() {
        "handheld" => format!(
            "hand-held path (tracking error {:.1} deg, {:.1} cm)",
            spec.priors.pose_noise_deg,
            spec.priors.pose_noise_m * 100.0
        ),
        other => format!("{other} path"),
    };
    format!(
        "{} {:.1}x{:.1} m, {} box{}, {path}, {} view{} {}x{}, {} priors",
        footprint.name(),
        hi.x - lo.x,
        hi.y - lo.y,
        spec.boxes.len(),
        if spec.boxes.len() == 1 { "" } else { "es" },
        c.count,
        if c.count == 1 { "" } else { "s" },
        c.width,
        c.height,
        Priors::of(&spec.priors).name()
    )
}

/// Draws generated room `seed`.
pub fn random_room(seed: u64) -> RandomRoom {
    let (footprint, fp, door) = draw_footprint(seed);
    let mut rng = stream(seed, 1);
    let height = round_to(rng.random_range(2.3..3.2), 0.05);
    let room = RoomSpec {
        footprint: fp.iter().map(|p| [p.x, p.y]).collect(),
        height,
    };
    let materials = draw_materials(&mut stream(seed, 2), fp.len());
    let cameras = draw_cameras(&mut stream(seed, 3));
    let (priors_kind, mut priors) = draw_priors(&mut stream(seed, 4));
    if cameras.layout == "handheld" {
        let mut rng = stream(seed, 5);
        priors.pose_noise_deg = round_to(rng.random_range(0.3..1.5), 0.05);
        priors.pose_noise_m = round_to(rng.random_range(0.01..0.04), 0.001);
    }
    let mut spec = SceneSpec {
        name: format!("{PREFIX}{seed}"),
        // Kept under 2^40: the generator derives per-view seeds as seed * 1000 + view.
        seed: splitmix64(seed) >> 24,
        room,
        boxes: Vec::new(),
        materials,
        cameras,
        priors,
    };
    // Boxes keep clear of the doorway between two rooms, so that a walk can pass through it.
    let keep_out: Vec<DVec2> = door.into_iter().collect();
    // A draw whose boxes leave no room for the cameras is redrawn; an empty room always has it.
    for attempt in 0..8u64 {
        spec.boxes = draw_boxes(&mut stream(seed, 100 + attempt), &spec, &fp, &keep_out);
        if cameras_place(&spec) {
            break;
        }
        spec.boxes.clear();
    }
    debug_assert!(spec.validate().is_ok(), "random:{seed} draws a valid spec");
    RandomRoom {
        seed,
        footprint,
        priors: priors_kind,
        spec,
    }
}

fn cameras_place(spec: &SceneSpec) -> bool {
    if spec.validate().is_err() {
        return false;
    }
    let world = World::build(spec);
    super::cameras::place(spec, &world).len() >= spec.cameras.count
}

/// ChaCha8 on stream `part` of the seed: each part of the room draws from its own stream.
fn stream(seed: u64, part: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(part);
    rng
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// `x` to the nearest multiple of `step` (a unit fraction: 0.05, 0.01, ...), as the double
/// nearest that decimal, so that specs print as "4.35" rather than "4.3500000000000005".
fn round_to(x: f64, step: f64) -> f64 {
    let per_unit = (1.0 / step).round();
    (x * per_unit).round() / per_unit
}

/// A uniform draw from `lo..hi` rounded to `step` (an empty range gives `lo`).
fn uf(rng: &mut ChaCha8Rng, lo: f64, hi: f64, step: f64) -> f64 {
    round_to(rng.random_range(lo..hi.max(lo + 1e-6)), step)
}

/// An index drawn with the given weights (which need not sum to one).
fn pick(rng: &mut ChaCha8Rng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut r = rng.random_range(0.0..total);
    for (i, w) in weights.iter().enumerate() {
        if r < *w {
            return i;
        }
        r -= w;
    }
    weights.len().saturating_sub(1)
}

fn bounds(ring: &[DVec2]) -> (DVec2, DVec2) {
    ring.iter().fold(
        (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    )
}

/// The footprint, counter-clockwise, its corners on a 5 cm grid, turned by a multiple of 90
/// degrees and moved to start at the origin.
fn draw_footprint(seed: u64) -> (Footprint, Vec<DVec2>, Option<DVec2>) {
    let mut rng = stream(seed, 0);
    let kind = Footprint::ALL
        .get(pick(&mut rng, &[0.3, 0.2, 0.15, 0.15, 0.2]))
        .copied()
        .unwrap_or(Footprint::Rectangle);
    let mut u = |lo: f64, hi: f64| round_to(rng.random_range(lo..hi.max(lo + 1e-6)), 0.05);
    let (pts, door): (Vec<[f64; 2]>, Option<[f64; 2]>) = match kind {
        Footprint::Rectangle => {
            let (w, d) = (u(3.0, 8.0), u(3.0, 8.0));
            (vec![[0.0, 0.0], [w, 0.0], [w, d], [0.0, d]], None)
        }
        Footprint::L => {
            // Both arms at least 2 m wide, and the cut-out corner at least 2 m a side.
            let (w, d) = (u(4.5, 8.0), u(4.5, 8.0));
            let a = u(2.0, (w - 2.0).min(0.65 * w));
            let b = u(2.0, (d - 2.0).min(0.65 * d));
            (
                vec![[0.0, 0.0], [w, 0.0], [w, b], [a, b], [a, d], [0.0, d]],
                None,
            )
        }
        Footprint::T => {
            // A bar across the top on a stem; wings of at least 1 m beside the stem.
            let w = u(5.0, 8.0);
            let bar = u(2.2, 3.5);
            let stem = u(2.0, (w - 2.0).min(3.5));
            let len = u(2.0, 4.0);
            let x0 = u(1.0, w - stem - 1.0);
            let ring = vec![
                [x0, 0.0],
                [x0 + stem, 0.0],
                [x0 + stem, len],
                [w, len],
                [w, len + bar],
                [0.0, len + bar],
                [0.0, len],
                [x0, len],
            ];
            (ring, None)
        }
        Footprint::U => {
            // A base with two prongs at least 1 m apart.
            let w = u(5.0, 8.0);
            let base = u(2.0, 3.2);
            let p_max = ((w - 1.0) / 2.0).min(2.6);
            let (p1, p2) = (u(1.8, p_max), u(1.8, p_max));
            let len = u(2.0, 4.0);
            let ring = vec![
                [0.0, 0.0],
                [w, 0.0],
                [w, base + len],
                [w - p2, base + len],
                [w - p2, base],
                [p1, base],
                [p1, base + len],
                [0.0, base + len],
            ];
            (ring, None)
        }
        Footprint::TwoRooms => {
            // Room B right of room A through a passage `door` wide and 0.3 m long (the wall's
            // thickness), at least 0.3 m from every corner of either room.
            let (w1, d1) = (u(3.0, 5.5), u(3.0, 5.5));
            let (w2, d2) = (u(3.0, 5.5), u(3.0, 5.5));
            let door = u(0.8, 1.2);
            let wall = 0.3;
            let need = door + 0.6;
            let yb = u(need - d2, d1 - need);
            let (lo, hi) = (yb.max(0.0), (yb + d2).min(d1));
            let py = u(lo + 0.3, hi - 0.3 - door).clamp(lo + 0.3, hi - 0.3 - door);
            let (xa, xb) = (w1, w1 + wall);
            let ring = vec![
                [0.0, 0.0],
                [xa, 0.0],
                [xa, py],
                [xb, py],
                [xb, yb],
                [xb + w2, yb],
                [xb + w2, yb + d2],
                [xb, yb + d2],
                [xb, py + door],
                [xa, py + door],
                [xa, d1],
                [0.0, d1],
            ];
            (ring, Some([xa + 0.5 * wall, py + 0.5 * door]))
        }
    };
    let turns = rng.random_range(0..4u32);
    // Quarter turns are exact in floating point, so corners stay on the grid.
    let turn = |[x, y]: [f64; 2]| (0..turns).fold(DVec2::new(x, y), |p, _| DVec2::new(-p.y, p.x));
    let mut ring: Vec<DVec2> = pts.iter().map(|p| turn(*p)).collect();
    let (lo, _) = bounds(&ring);
    let place = |p: DVec2| DVec2::new(round_to(p.x - lo.x, 0.05), round_to(p.y - lo.y, 0.05));
    for p in &mut ring {
        *p = place(*p);
    }
    if signed_area(&ring) < 0.0 {
        ring.reverse();
    }
    (kind, ring, door.map(|d| place(turn(d))))
}

fn draw_materials(rng: &mut ChaCha8Rng, walls: usize) -> MaterialSpec {
    let choose = |rng: &mut ChaCha8Rng, names: &[&str], weights: &[f64]| {
        names
            .get(pick(rng, weights))
            .copied()
            .unwrap_or("plain")
            .to_string()
    };
    let wall = choose(
        rng,
        &["plaster", "plain", "brick", "checker"],
        &[0.55, 0.2, 0.15, 0.1],
    );
    let floor = choose(
        rng,
        &["wood", "checker", "fabric", "plain"],
        &[0.5, 0.2, 0.15, 0.15],
    );
    let ceiling = choose(rng, &["plain", "plaster"], &[0.75, 0.25]);
    let mut plain_walls = Vec::new();
    // Some textureless walls, where only the priors and the topology constrain the plane.
    if wall != "plain" && rng.random_bool(0.3) {
        for _ in 0..rng.random_range(1..=2u32) {
            let w = rng.random_range(0..walls as u32) as usize;
            if !plain_walls.contains(&w) {
                plain_walls.push(w);
            }
        }
        plain_walls.sort_unstable();
    }
    MaterialSpec {
        walls: wall,
        floor,
        ceiling,
        boxes: "random".into(),
        plain_walls,
    }
}

/// Image sizes skew to small (a benchmark trains many rooms on few cores): 256x192 in 60%,
/// 320x240 in 30%, 640x480 in 10%, with fewer views at the larger sizes.
fn draw_cameras(rng: &mut ChaCha8Rng) -> CameraSpec {
    let (width, height, count) = match pick(rng, &[0.6, 0.3, 0.1]) {
        0 => (256, 192, rng.random_range(10..=16u32)),
        1 => (320, 240, rng.random_range(9..=14u32)),
        _ => (640, 480, rng.random_range(8..=10u32)),
    };
    let fov_deg = f64::from(rng.random_range(55..=75u32));
    let (layout, height_range) = match pick(rng, &[0.4, 0.3, 0.3]) {
        0 => ("orbit", [1.2, 1.8]),
        1 => ("walk", [1.35, 1.65]),
        _ => ("handheld", [1.1, 1.8]),
    };
    CameraSpec {
        count: count as usize,
        width,
        height,
        fov_deg,
        height_range,
        layout: layout.into(),
    }
}

fn draw_priors(rng: &mut ChaCha8Rng) -> (Priors, PriorSpec) {
    let kind = Priors::ALL
        .get(pick(rng, &[0.35, 0.35, 0.3]))
        .copied()
        .unwrap_or(Priors::Clean);
    let p = match kind {
        Priors::Sensor => PriorSpec {
            depth_model: "sensor".into(),
            normals: false,
            masks: false,
            sensor: SensorSpec {
                misregistration_px: [rng.random_range(0..=2i32), rng.random_range(0..=1i32)],
                ..SensorSpec::default()
            },
            ..PriorSpec::default()
        },
        Priors::Monocular => {
            let (merge, split) = match rng.random_range(0..3u32) {
                0 => (true, false),
                1 => (false, true),
                _ => (true, true),
            };
            PriorSpec {
                depth_model: "metric".into(),
                depth_noise: uf(rng, 0.01, 0.02, 0.001),
                depth_scale_jitter: uf(rng, 0.02, 0.06, 0.005),
                depth_warp: uf(rng, 0.01, 0.04, 0.005),
                depth_edge_blur_px: rng.random_range(2..=4u32),
                normals: true,
                normal_noise_deg: uf(rng, 4.0, 8.0, 0.5),
                masks: true,
                mask_boundary_jitter_px: uf(rng, 1.0, 2.5, 0.5),
                merge_walls_in_masks: merge,
                split_boxes_in_masks: split,
                ..PriorSpec::default()
            }
        }
        Priors::Clean => PriorSpec {
            depth_model: "metric".into(),
            depth_noise: uf(rng, 0.005, 0.012, 0.001),
            depth_scale_jitter: uf(rng, 0.0, 0.02, 0.005),
            depth_warp: uf(rng, 0.0, 0.01, 0.005),
            depth_edge_blur_px: rng.random_range(0..=1u32),
            normals: true,
            normal_noise_deg: uf(rng, 2.0, 4.0, 0.5),
            masks: true,
            mask_boundary_jitter_px: uf(rng, 0.5, 1.0, 0.5),
            merge_walls_in_masks: false,
            split_boxes_in_masks: false,
            ..PriorSpec::default()
        },
    };
    (kind, p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_names_the_argument() {
        assert_eq!(parse_random("demo_room"), None);
        assert_eq!(parse_random("random:42"), Some(Ok(42)));
        let e = parse_random("random:-1").and_then(Result::err).unwrap();
        assert!(e.contains("'-1'"), "{e}");
    }

    #[test]
    fn footprints_are_simple_and_counter_clockwise() {
        for seed in 0..200 {
            let (_, fp, _) = draw_footprint(seed);
            assert!(signed_area(&fp) > 0.0, "seed {seed}");
            let (lo, _) = bounds(&fp);
            assert!(lo.abs().max_element() < 1e-9, "seed {seed}: {lo}");
        }
    }
}
