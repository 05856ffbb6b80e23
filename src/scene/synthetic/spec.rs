//! The scene spec (DESIGN section 4): a room footprint and height, boxes, materials, the camera
//! layout and the prior noise. Parsing refuses unknown fields by name; `validate` refuses
//! geometry the generator cannot make sense of (a footprint that is not a simple polygon, boxes
//! outside the room or inside each other).

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::Path;

use geo::{Area, BooleanOps, Coord, LineString, Polygon};
use glam::DVec2;
use serde::{Deserialize, Serialize};

use crate::io;
use crate::scene::{invalid, SceneError};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    pub name: String,
    #[serde(default)]
    pub seed: u64,
    pub room: RoomSpec,
    #[serde(default)]
    pub boxes: Vec<BoxSpec>,
    #[serde(default)]
    pub materials: MaterialSpec,
    pub cameras: CameraSpec,
    #[serde(default)]
    pub priors: PriorSpec,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RoomSpec {
    /// Floor outline (x, y) in metres, any simple polygon, either orientation.
    pub footprint: Vec<[f64; 2]>,
    pub height: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// Centre of the box's footprint (x, y).
    pub center: [f64; 2],
    /// Extent along its own x and y (before yaw) and its height.
    pub size: [f64; 3],
    /// Height of the bottom face; 0 stands on the floor.
    #[serde(default)]
    pub z: f64,
    #[serde(default)]
    pub yaw_deg: f64,
    /// Material of this box; defaults to `materials.boxes`.
    #[serde(default)]
    pub material: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    pub walls: String,
    pub floor: String,
    pub ceiling: String,
    pub boxes: String,
    /// Indices of walls (footprint edge i runs from point i to i+1) rendered without texture.
    #[serde(default)]
    pub plain_walls: Vec<usize>,
}

impl Default for MaterialSpec {
    fn default() -> Self {
        MaterialSpec {
            walls: "plaster".into(),
            floor: "wood".into(),
            ceiling: "plain".into(),
            boxes: "random".into(),
            plain_walls: Vec::new(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    pub count: usize,
    pub width: u32,
    pub height: u32,
    /// Horizontal field of view.
    pub fov_deg: f64,
    #[serde(default = "default_height_range")]
    pub height_range: [f64; 2],
    /// `orbit` (a ring around the room looking across it), `random`, `walk` (through the
    /// room's middle, there and back, looking ahead and to the sides) or `handheld` (that walk
    /// with a hand's unsteady height, heading and roll).
    #[serde(default = "default_layout")]
    pub layout: String,
}

fn default_height_range() -> [f64; 2] {
    [1.2, 1.8]
}
fn default_layout() -> String {
    "orbit".into()
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorSpec {
    /// `metric` (what a monocular depth network gives: the fields below up to
    /// `depth_edge_blur_px`) or `sensor` (a structured-light RGB-D camera: `sensor`).
    pub depth_model: String,
    /// Per-pixel depth noise, relative to depth (0.01 = 1%). Metric model only.
    pub depth_noise: f64,
    /// Standard deviation of each view's depth scale error. Metric model only.
    pub depth_scale_jitter: f64,
    /// Amplitude of the smooth low-frequency relative depth warp. Metric model only.
    pub depth_warp: f64,
    /// Radius (px) over which depth discontinuities are blurred, as monocular networks do.
    /// Metric model only.
    pub depth_edge_blur_px: u32,
    /// Whether views carry a normal prior (a real RGB-D capture has none).
    pub normals: bool,
    pub normal_noise_deg: f64,
    /// Whether views carry instance masks.
    pub masks: bool,
    pub mask_boundary_jitter_px: f64,
    /// Give all room walls of a view one mask label, as SAM often does.
    pub merge_walls_in_masks: bool,
    /// Cut every box face of a view in two mask labels along a line through it, as a
    /// segmenter splits an object along a shading or texture change.
    pub split_boxes_in_masks: bool,
    /// The structured-light sensor's parameters (used when `depth_model` is `sensor`).
    pub sensor: SensorSpec,
    /// Tracking error of the poses the dataset gives (the images are rendered from the true
    /// ones, kept in `gt/cameras.json`): every view but the first, where tracking starts, is
    /// turned about a random axis through its centre by 0.5 to 1.5 times this angle...
    pub pose_noise_deg: f64,
    /// ... and moved in a random direction by 0.5 to 1.5 times this distance (metres).
    pub pose_noise_m: f64,
}

impl Default for PriorSpec {
    fn default() -> Self {
        PriorSpec {
            depth_model: "metric".into(),
            depth_noise: 0.01,
            depth_scale_jitter: 0.03,
            depth_warp: 0.02,
            depth_edge_blur_px: 1,
            normals: true,
            normal_noise_deg: 4.0,
            masks: true,
            mask_boundary_jitter_px: 1.0,
            merge_walls_in_masks: false,
            split_boxes_in_masks: false,
            sensor: SensorSpec::default(),
            pose_noise_deg: 0.0,
            pose_noise_m: 0.0,
        }
    }
}

/// A Kinect-v1-like structured-light depth camera (`sensor` module). The defaults are the
/// published Kinect figures (`shared/REAL_DATA_NOTES.md` section 1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// Axial noise at 1 m (m), the standard deviation of the output's error including
    /// quantization; it grows as z^2, i.e. it is constant in disparity (Khoshelham &
    /// Elberink 2012: 1.425e-3, measured on the sensor's quantized output).
    pub noise_1m_m: f64,
    /// Disparity quantization as the depth step at 1 m (m); the step grows as z^2
    /// (the Kinect's raw-disparity fit: 3.07e-3). 0 leaves depth continuous.
    pub step_1m_m: f64,
    /// Radius (px) of the square over which the disparity noise is correlated, as the
    /// sensor's block matching correlates neighbouring pixels; 0 gives independent pixels.
    pub noise_blob_px: u32,
    /// Projector-camera baseline (m), projector to the camera's right (+x) as on the
    /// Kinect: background beside the left side of a foreground edge gets no depth. 0: no
    /// shadows.
    pub baseline_m: f64,
    /// Shift of the depth map against the colour image (px, x then y), as an imperfect
    /// depth-to-colour calibration leaves it.
    pub misregistration_px: [i32; 2],
    /// Nearer than this the sensor returns no depth (m).
    pub min_range_m: f64,
    /// Farther than this the sensor returns no depth (m).
    pub max_range_m: f64,
    /// Angles between surface normal and viewing ray (degrees) over which the share of
    /// pixels without depth ramps from 0 to 1.
    pub grazing_deg: [f64; 2],
    /// Surfaces whose albedo luminance is below this (the `dark` material) absorb the
    /// projector's infrared pattern.
    pub dark_albedo: f64,
    /// The share of such surfaces' pixels without depth; the holes come in blobs.
    pub dark_dropout: f64,
    /// Chance that a pixel within 1 px of a depth discontinuity takes a mix of the
    /// foreground and background depth (a flying pixel).
    pub flying_pixels: f64,
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            noise_1m_m: 1.425e-3,
            step_1m_m: 3.07e-3,
            noise_blob_px: 1,
            baseline_m: 0.075,
            misregistration_px: [2, 1],
            min_range_m: 0.5,
            max_range_m: 6.0,
            grazing_deg: [70.0, 85.0],
            dark_albedo: 0.12,
            dark_dropout: 0.8,
            flying_pixels: 0.5,
        }
    }
}

impl SensorSpec {
    /// Checks the sensor parameters; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let in_range = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(format!(
                    "priors.sensor.{name} {v} is out of range ({lo} to {hi})"
                ))
            }
        };
        in_range("noise_1m_m", self.noise_1m_m, 0.0, 0.1)?;
        in_range("step_1m_m", self.step_1m_m, 0.0, 0.1)?;
        if self.noise_blob_px > 8 {
            return Err(format!(
                "priors.sensor.noise_blob_px {} is out of range (0 to 8)",
                self.noise_blob_px
            ));
        }
        in_range("baseline_m", self.baseline_m, 0.0, 1.0)?;
        if self.misregistration_px.iter().any(|v| v.abs() > 64) {
            return Err(format!(
                "priors.sensor.misregistration_px {:?} is out of range (-64 to 64 px)",
                self.misregistration_px
            ));
        }
        in_range("min_range_m", self.min_range_m, 0.0, 100.0)?;
        in_range("max_range_m", self.max_range_m, self.min_range_m, 1000.0)?;
        let [g0, g1] = self.grazing_deg;
        in_range("grazing_deg[0]", g0, 0.0, 90.0)?;
        in_range("grazing_deg[1]", g1, g0, 90.0)?;
        in_range("dark_albedo", self.dark_albedo, 0.0, 1.0)?;
        in_range("dark_dropout", self.dark_dropout, 0.0, 1.0)?;
        in_range("flying_pixels", self.flying_pixels, 0.0, 1.0)
    }
}

/// The built-in scenes, compiled in so that `demo` works from any folder.
const BUILTIN: &[(&str, &str)] = &[
    (
        "demo_room",
        include_str!("../../../assets/scenes/demo_room.json"),
    ),
    ("l_room", include_str!("../../../assets/scenes/l_room.json")),
    (
        "cluttered",
        include_str!("../../../assets/scenes/cluttered.json"),
    ),
    (
        "sensor_room",
        include_str!("../../../assets/scenes/sensor_room.json"),
    ),
    (
        "tracked_room",
        include_str!("../../../assets/scenes/tracked_room.json"),
    ),
    (
        "mono_room",
        include_str!("../../../assets/scenes/mono_room.json"),
    ),
];

/// The built-in scenes `topogs bench` runs when given none: the rooms with network-like
/// priors the paper's tables describe, `mono_room` with priors as wrong as a monocular
/// network's. `sensor_room` (structured-light depth, 640x480) is left
/// out, as it would multiply the default bench's time and is not what the tables measure.
const BENCH_DEFAULT: &[&str] = &["demo_room", "l_room", "cluttered", "mono_room"];

/// The camera layouts `cameras::place` knows.
pub const LAYOUTS: &[&str] = &["orbit", "random", "walk", "handheld", "video"];

pub const MATERIALS: &[&str] = &[
    "plaster", "wood", "plain", "checker", "brick", "fabric", "dark", "random",
];

impl SceneSpec {
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// The built-in scenes a bench without arguments runs.
    pub fn bench_default_names() -> Vec<&'static str> {
        BENCH_DEFAULT.to_vec()
    }

    /// One of the scenes in `assets/scenes/` by name (`demo` is `demo_room`).
    pub fn builtin(name: &str) -> Option<SceneSpec> {
        let name = if name == "demo" { "demo_room" } else { name };
        let text = BUILTIN.iter().find(|(n, _)| *n == name)?.1;
        Some(serde_json::from_str(text).expect("built-in scene specs are valid"))
    }

    /// A spec file when `arg` names one, else a built-in scene by that name or a generated
    /// room `random:SEED` (`random::random_spec`): a folder called `demo` in the working
    /// directory does not hide the built-in demo room.
    pub fn resolve(arg: &str) -> Result<SceneSpec, SceneError> {
        let path = Path::new(arg);
        if !path.is_file() {
            if let Some(s) = SceneSpec::builtin(arg) {
                return Ok(s);
            }
            if let Some(seed) = super::random::parse_random(arg) {
                return seed.map(super::random::random_spec).map_err(|problem| {
                    SceneError::Invalid {
                        path: format!("scene '{arg}'"),
                        problem,
                    }
                });
            }
        }
        SceneSpec::load(path)
    }

    pub fn load(path: &Path) -> Result<SceneSpec, SceneError> {
        let spec: SceneSpec = io::read_json(path)?;
        spec.validate().map_err(|p| invalid(path, p))?;
        Ok(spec)
    }

    pub fn footprint(&self) -> Vec<DVec2> {
        self.room
            .footprint
            .iter()
            .map(|p| DVec2::from(*p))
            .collect()
    }

    /// Checks everything the generator relies on; the message names the offending part.
    #[expect(
        clippy::indexing_slicing,
        reason = "i and j run over the boxes and their footprints, one of each per box"
    )]
    pub fn validate(&self) -> Result<(), String> {
        let fp = self.footprint();
        if fp.len() < 3 {
            return Err("room.footprint needs at least 3 points".into());
        }
        if fp.iter().any(|p| !p.is_finite()) || !self.room.height.is_finite() {
            return Err("room has a non-finite coordinate".into());
        }
        if let Some((i, j)) = first_self_intersection(&fp) {
            return Err(format!(
                "room.footprint is not a simple polygon: edge {i} crosses edge {j}"
            ));
        }
        let room = ring_polygon(&fp);
        if room.unsigned_area() < 1e-3 {
            return Err("room.footprint has no area".into());
        }
        if !(self.room.height > 0.2 && self.room.height < 100.0) {
            return Err(format!(
                "room.height {} is out of range (0.2 to 100 m)",
                self.room.height
            ));
        }
        for (name, m) in [
            ("walls", &self.materials.walls),
            ("floor", &self.materials.floor),
            ("ceiling", &self.materials.ceiling),
            ("boxes", &self.materials.boxes),
        ] {
            check_material(m).map_err(|e| format!("materials.{name}: {e}"))?;
        }
        if let Some(w) = self.materials.plain_walls.iter().find(|&&w| w >= fp.len()) {
            return Err(format!(
                "materials.plain_walls names wall {w}, the room has {}",
                fp.len()
            ));
        }
        let footprints: Vec<Polygon<f64>> = self
            .boxes
            .iter()
            .map(|b| ring_polygon(&box_corners(b)))
            .collect();
        for (i, b) in self.boxes.iter().enumerate() {
            let ok =
                b.size.iter().all(|s| s.is_finite() && *s > 0.01) && b.z.is_finite() && b.z >= 0.0;
            if !ok {
                return Err(format!(
                    "boxes[{i}]: sizes must be over 1 cm and z at least 0"
                ));
            }
            if b.z + b.size[2] > self.room.height + 1e-9 {
                return Err(format!("boxes[{i}] reaches above the ceiling"));
            }
            if let Some(m) = &b.material {
                check_material(m).map_err(|e| format!("boxes[{i}].material: {e}"))?;
            }
            let outside = footprints[i].difference(&room).unsigned_area();
            if outside > 1e-9 {
                return Err(format!(
                    "boxes[{i}] sticks out of the room by {outside:.3} m^2"
                ));
            }
            for j in 0..i {
                let (a, c) = (&self.boxes[j], b);
                let z_overlap = (a.z + a.size[2]).min(c.z + c.size[2]) - a.z.max(c.z);
                if z_overlap > 1e-9
                    && footprints[i].intersection(&footprints[j]).unsigned_area() > 1e-9
                {
                    return Err(format!("boxes[{j}] and boxes[{i}] overlap"));
                }
            }
        }
        let c = &self.cameras;
        if c.count == 0 || c.count > 2000 {
            return Err(format!(
                "cameras.count {} is out of range (1 to 2000)",
                c.count
            ));
        }
        if !(8..=4096).contains(&c.width) || !(8..=4096).contains(&c.height) {
            return Err(format!(
                "cameras: {}x{} is out of range (8 to 4096 per side)",
                c.width, c.height
            ));
        }
        if !(c.fov_deg > 10.0 && c.fov_deg < 170.0) {
            return Err(format!(
                "cameras.fov_deg {} is out of range (10 to 170)",
                c.fov_deg
            ));
        }
        let [lo, hi] = c.height_range;
        if !(lo > 0.0 && lo <= hi && hi < self.room.height) {
            return Err("cameras.height_range must lie between the floor and the ceiling".into());
        }
        if !LAYOUTS.contains(&c.layout.as_str()) {
            return Err(format!(
                "cameras.layout '{}' is unknown (use {})",
                c.layout,
                LAYOUTS.join(", ")
            ));
        }
        let p = &self.priors;
        let finite = [
            p.depth_noise,
            p.depth_scale_jitter,
            p.depth_warp,
            p.normal_noise_deg,
            p.mask_boundary_jitter_px,
            p.pose_noise_deg,
            p.pose_noise_m,
        ];
        if finite.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err("priors: noise levels must be finite and non-negative".into());
        }
        if p.pose_noise_deg > 20.0 || p.pose_noise_m > 1.0 {
            return Err(format!(
                "priors.pose_noise_deg {} / pose_noise_m {} are beyond what tracking gets wrong \
                 (up to 20 deg and 1 m)",
                p.pose_noise_deg, p.pose_noise_m
            ));
        }
        if p.depth_model != "metric" && p.depth_model != "sensor" {
            return Err(format!(
                "priors.depth_model '{}' is unknown (use metric or sensor)",
                p.depth_model
            ));
        }
        p.sensor.validate()
    }
}

fn check_material(m: &str) -> Result<(), String> {
    if MATERIALS.contains(&m) {
        Ok(())
    } else {
        Err(format!(
            "unknown material '{m}' (known: {})",
            MATERIALS.join(", ")
        ))
    }
}

/// The four footprint corners of a box, counter-clockwise.
pub fn box_corners(b: &BoxSpec) -> Vec<DVec2> {
    let (s, c) = b.yaw_deg.to_radians().sin_cos();
    let (hx, hy) = (0.5 * b.size[0], 0.5 * b.size[1]);
    [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
        .iter()
        .map(|&(x, y)| DVec2::new(b.center[0] + c * x - s * y, b.center[1] + s * x + c * y))
        .collect()
}

/// Signed area of a plan-view ring (counter-clockwise positive).
pub fn signed_area(ring: &[DVec2]) -> f64 {
    crate::model::geometry::shoelace(ring)
}

pub fn ring_polygon(ring: &[DVec2]) -> Polygon<f64> {
    Polygon::new(
        LineString::from(
            ring.iter()
                .map(|p| Coord { x: p.x, y: p.y })
                .collect::<Vec<_>>(),
        ),
        vec![],
    )
}

/// The first pair of non-adjacent footprint edges that touch or cross, if any.
#[expect(
    clippy::indexing_slicing,
    reason = "every index is taken modulo the ring's length"
)]
fn first_self_intersection(ring: &[DVec2]) -> Option<(usize, usize)> {
    let n = ring.len();
    let seg = |i: usize| (ring[i], ring[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = seg(i);
        if (b - a).length() < 1e-9 {
            return Some((i, i));
        }
        for j in i + 1..n {
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (c, d) = seg(j);
            if segments_touch(a, b, c, d) {
                return Some((i, j));
            }
        }
    }
    None
}

fn segments_touch(a: DVec2, b: DVec2, c: DVec2, d: DVec2) -> bool {
    let orient = |p: DVec2, q: DVec2, r: DVec2| (q - p).perp_dot(r - p);
    let on = |p: DVec2, q: DVec2, r: DVec2| {
        r.x >= p.x.min(q.x) - 1e-12
            && r.x <= p.x.max(q.x) + 1e-12
            && r.y >= p.y.min(q.y) - 1e-12
            && r.y <= p.y.max(q.y) + 1e-12
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if o1 * o2 < 0.0 && o3 * o4 < 0.0 {
        return true;
    }
    (o1.abs() < 1e-12 && on(a, b, c))
        || (o2.abs() < 1e-12 && on(a, b, d))
        || (o3.abs() < 1e-12 && on(c, d, a))
        || (o4.abs() < 1e-12 && on(c, d, b))
}
