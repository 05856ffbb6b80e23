//! Measuring a structured model: what a user of a planar model asks of it. Picking a point
//! (a vertex near a screen position, or where a ray meets a bounded plane), a plane's area,
//! normal and size along an up-aligned frame, and a room summary (floor area, ceiling height,
//! each wall's length and area) where the model has a floor, a ceiling and walls. Distances
//! are in the model's units (metres for metric depth). Measurements are recorded as
//! `Measurement` rows, which a project keeps and `to_csv` writes beside an exported model.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::geometry::PlaneFrame;
use super::{ModelPlane, StructuredModel};

/// A picked point of the model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pick {
    Vertex { id: usize, position: [f64; 3] },
    OnPlane { plane: usize, position: [f64; 3] },
}

impl Pick {
    pub fn position(&self) -> DVec3 {
        match *self {
            Pick::Vertex { position, .. } | Pick::OnPlane { position, .. } => position.into(),
        }
    }

    pub fn describe(&self) -> String {
        match self {
            Pick::Vertex { id, .. } => format!("vertex {id}"),
            Pick::OnPlane { plane, .. } => format!("a point on plane {plane}"),
        }
    }
}

/// One recorded measurement: what was measured, its value and unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub what: String,
    pub value: f64,
    /// "m", "m2" or "deg".
    pub unit: String,
    /// The points it was taken between (a distance), for drawing it again.
    #[serde(default)]
    pub points: Vec<[f64; 3]>,
}

impl Measurement {
    pub fn distance(a: &Pick, b: &Pick) -> Self {
        Measurement {
            what: format!("distance from {} to {}", a.describe(), b.describe()),
            value: a.position().distance(b.position()),
            unit: "m".into(),
            points: vec![a.position().into(), b.position().into()],
        }
    }
}

/// The measurements as CSV: a header, then `what,value,unit` a row (quoted where needed).
pub fn to_csv(rows: &[Measurement]) -> String {
    let mut out = String::from("what,value,unit\n");
    for m in rows {
        let what = if m.what.contains([',', '"', '\n']) {
            format!("\"{}\"", m.what.replace('"', "\"\""))
        } else {
            m.what.clone()
        };
        out.push_str(&format!("{what},{:.4},{}\n", m.value, m.unit));
    }
    out
}

/// The vertex whose screen position (`project` maps world to screen, None behind the camera)
/// is nearest `at`, within `radius`.
pub fn pick_vertex(
    model: &StructuredModel,
    at: DVec2,
    radius: f64,
    project: impl Fn(DVec3) -> Option<DVec2>,
) -> Option<Pick> {
    model
        .vertices
        .iter()
        .filter_map(|v| {
            let p = DVec3::from(v.position);
            let d = project(p)?.distance(at);
            (d <= radius).then_some((d, v))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, v)| Pick::Vertex {
            id: v.id,
            position: v.position,
        })
}

/// The nearest point where the ray `origin + t dir` (t > 0) meets one of the model's bounded
/// planes (inside an outer ring and outside its holes).
pub fn pick_plane(model: &StructuredModel, origin: DVec3, dir: DVec3) -> Option<Pick> {
    model
        .planes
        .iter()
        .filter_map(|p| {
            let t = p.plane.ray_param(origin, dir)?;
            let hit = origin + t * dir;
            (t > 0.0 && inside(p, hit)).then_some((t, p.id, hit))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, plane, hit)| Pick::OnPlane {
            plane,
            position: hit.into(),
        })
}

fn inside(p: &ModelPlane, x: DVec3) -> bool {
    let f = PlaneFrame::of(&p.plane);
    let q = f.to_2d(x);
    p.polygons.iter().any(|poly| {
        in_ring(&f.ring_to_2d(&poly.outer), q)
            && !poly.holes.iter().any(|h| in_ring(&f.ring_to_2d(h), q))
    })
}

/// Even-odd test of `q` against a closed ring.
fn in_ring(ring: &[DVec2], q: DVec2) -> bool {
    let mut inside = false;
    for (i, a) in ring.iter().enumerate() {
        let b = ring[(i + 1) % ring.len()];
        if (a.y > q.y) != (b.y > q.y) {
            let x = a.x + (q.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if q.x < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// A plane's area (its polygons less their holes), normal and size along a frame whose first
/// axis is horizontal for walls (the second then runs up), or along the polygon's principal
/// axes for floors, ceilings and other near-horizontal planes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneSize {
    pub id: usize,
    pub area: f64,
    pub normal: DVec3,
    /// Extent along the frame's axes (for a wall: length, height).
    pub size: DVec2,
    pub axes: [DVec3; 2],
}

pub fn plane_size(p: &ModelPlane, up: DVec3) -> PlaneSize {
    let n = p.plane.normal;
    let f = PlaneFrame::of(&p.plane);
    let area: f64 = p.polygons.iter().map(|poly| f.polygon_area(poly)).sum();
    let points: Vec<DVec3> = p
        .polygons
        .iter()
        .flat_map(|poly| poly.outer.iter().map(|&q| DVec3::from(q)))
        .collect();
    let axes = if n.dot(up).abs() < 0.9 {
        let u = up.cross(n).normalize();
        [u, n.cross(u).normalize()]
    } else {
        principal_axes(&points, &f)
    };
    let extent = |a: DVec3| {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), q| {
                let t = q.dot(a);
                (lo.min(t), hi.max(t))
            });
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    };
    PlaneSize {
        id: p.id,
        area,
        normal: n,
        size: DVec2::new(extent(axes[0]), extent(axes[1])),
        axes,
    }
}

/// The in-plane axes of most and least spread of `points`, the first the longer.
fn principal_axes(points: &[DVec3], f: &PlaneFrame) -> [DVec3; 2] {
    let q: Vec<DVec2> = points.iter().map(|&p| f.to_2d(p)).collect();
    let n = q.len().max(1) as f64;
    let mean = q.iter().copied().sum::<DVec2>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in &q {
        let d = *p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let a = angle.cos() * f.u + angle.sin() * f.v;
    [a, f.normal.cross(a).normalize()]
}

/// What a room's model says of the room, where it has a floor, a ceiling and walls.
#[derive(Clone, Debug, PartialEq)]
pub struct RoomSummary {
    pub floor: PlaneSize,
    pub ceiling: PlaneSize,
    /// Distance between the floor and ceiling planes along up.
    pub ceiling_height: f64,
    pub walls: Vec<PlaneSize>,
}

/// The floor (the lowest large plane facing up), the ceiling (the highest facing down, at
/// least 1.5 m above it) and the walls (vertical within 10 degrees, over 0.5 m², rising over
/// half the room's height) of `model`,
/// `up` being the world's up; None where one of them is missing.
pub fn room_summary(model: &StructuredModel, up: DVec3) -> Option<RoomSummary> {
    let up = up.try_normalize()?;
    let sizes: Vec<(f64, PlaneSize)> = model
        .planes
        .iter()
        .map(|p| {
            let s = plane_size(p, up);
            // Elevation of the plane along up: -d n.up for n . x + d = 0 facing along up.
            let cos = p.plane.normal.dot(up);
            let height = if cos.abs() > 1e-6 {
                -p.plane.d / cos
            } else {
                0.0
            };
            (height, s)
        })
        .filter(|(_, s)| s.area > 0.5)
        .collect();
    let horizontal = |s: &PlaneSize| s.normal.dot(up).abs() > 10f64.to_radians().cos();
    let floor = sizes
        .iter()
        .filter(|(_, s)| horizontal(s))
        .min_by(|a, b| a.0.total_cmp(&b.0))?;
    let ceiling = sizes
        .iter()
        .filter(|(h, s)| horizontal(s) && *h > floor.0 + 1.5)
        .max_by(|a, b| a.0.total_cmp(&b.0))?;
    let ceiling_height = ceiling.0 - floor.0;
    // A wall rises over at least half the room's height: the sides of furniture do not.
    let walls: Vec<PlaneSize> = sizes
        .iter()
        .filter(|(_, s)| {
            s.normal.dot(up).abs() < 10f64.to_radians().sin() && s.size.y >= 0.5 * ceiling_height
        })
        .map(|(_, s)| *s)
        .collect();
    if walls.is_empty() {
        return None;
    }
    Some(RoomSummary {
        floor: floor.1,
        ceiling: ceiling.1,
        ceiling_height,
        walls,
    })
}

/// The rows of a summary as measurements (floor area, ceiling height, each wall's length
/// and area), for the list and the CSV.
pub fn summary_rows(s: &RoomSummary) -> Vec<Measurement> {
    let row = |what: String, value: f64, unit: &str| Measurement {
        what,
        value,
        unit: unit.into(),
        points: Vec::new(),
    };
    let mut out = vec![
        row(
            format!("floor area (plane {})", s.floor.id),
            s.floor.area,
            "m2",
        ),
        row("ceiling height".into(), s.ceiling_height, "m"),
    ];
    for w in &s.walls {
        out.push(row(format!("wall {} length", w.id), w.size.x, "m"));
        out.push(row(format!("wall {} area", w.id), w.area, "m2"));
    }
    out
}
