//! The measure tool: with it on, a click in the viewport picks the model vertex under the
//! pointer (within `PICK_RADIUS` points) or the point where the pointer's ray meets a bounded
//! plane (`model::measure`); two picks make a distance. A picked plane shows its area, normal
//! and size; a model with a floor, a ceiling and walls shows the room's summary. The panel
//! records rows into the document's measurements (undoable, kept in the project, written as
//! measurements.csv beside an exported model) and the viewport draws them.

use egui::{Color32, Pos2, Stroke};
use glam::DVec3;

use super::document::{Command, Document};
use super::{UiAction, ViewState};
use crate::model::measure::{self, Measurement, Pick};

/// How near (in points) a click must fall to a vertex to pick it rather than a plane.
pub const PICK_RADIUS: f32 = 10.0;

#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeasureTool {
    pub active: bool,
    /// The first end of a distance, waiting for the second.
    pub pending: Option<Pick>,
    /// The plane of the last pick, whose size the panel shows.
    pub plane: Option<usize>,
}

impl MeasureTool {
    /// Takes a pick: the first end of a distance, or the second, which returns the distance.
    pub fn pick(&mut self, p: Pick) -> Option<Measurement> {
        if let Pick::OnPlane { plane, .. } = p {
            self.plane = Some(plane);
        }
        match self.pending.take() {
            None => {
                self.pending = Some(p);
                None
            }
            Some(a) => Some(Measurement::distance(&a, &p)),
        }
    }
}

/// What a click at `pointer` picks: a vertex near it on screen, else the nearest plane its
/// ray meets. `to_screen` maps world points to the viewport; `ray` gives a pointer's ray.
pub fn pick_at(
    doc: &Document,
    pointer: Pos2,
    to_screen: impl Fn(DVec3) -> Option<Pos2>,
    ray: impl Fn(Pos2) -> (DVec3, DVec3),
) -> Option<Pick> {
    let model = doc.model.as_ref()?;
    let at = glam::DVec2::new(pointer.x as f64, pointer.y as f64);
    let project = |p: DVec3| to_screen(p).map(|q| glam::DVec2::new(q.x as f64, q.y as f64));
    measure::pick_vertex(model, at, PICK_RADIUS as f64, project).or_else(|| {
        let (o, d) = ray(pointer);
        measure::pick_plane(model, o, d)
    })
}

fn unit(u: &str) -> &str {
    match u {
        "m2" => "m²",
        "deg" => "°",
        other => other,
    }
}

/// The value of a row as the panel and the viewport write it.
pub fn label(m: &Measurement) -> String {
    format!("{:.3} {}", m.value, unit(&m.unit))
}

/// The Measure panel (in the inspector).
pub fn panel(ui: &mut egui::Ui, doc: &Document, view: &ViewState, actions: &mut Vec<UiAction>) {
    let tool = &view.measure;
    let mut on = tool.active;
    if ui
        .toggle_value(&mut on, "Measure tool")
        .on_hover_text(
            "Click two points of the model in the viewport (a vertex, or a point on a plane) \
             for their distance; a click on a plane shows its area, normal and size",
        )
        .changed()
    {
        actions.push(UiAction::MeasureTool(on));
    }
    let Some(model) = &doc.model else {
        ui.small("Assemble a model to measure it.");
        return;
    };
    ui.small(
        "In the dataset's units: metres where depth is metric (a monocular network's depth \
         has its own scale).",
    );
    if let Some(p) = &tool.pending {
        ui.label(format!("from {}: click the second point", p.describe()));
    }
    let record = |rows: Vec<Measurement>, actions: &mut Vec<UiAction>| {
        let mut all = doc.measurements.clone();
        all.extend(rows);
        actions.push(UiAction::Doc(Command::SetMeasurements(all)));
    };
    let up = view.up;
    if let Some(p) = tool
        .plane
        .and_then(|id| model.planes.iter().find(|p| p.id == id))
    {
        let s = measure::plane_size(p, up);
        ui.label(format!(
            "plane {}: area {:.3} m², {:.3} x {:.3} m, normal ({:.2}, {:.2}, {:.2})",
            s.id, s.area, s.size.x, s.size.y, s.normal.x, s.normal.y, s.normal.z
        ));
        if ui.button("Record plane").clicked() {
            let row = |what: String, value: f64, unit: &str| Measurement {
                what,
                value,
                unit: unit.into(),
                points: Vec::new(),
            };
            record(
                vec![
                    row(format!("plane {} area", s.id), s.area, "m2"),
                    row(format!("plane {} length", s.id), s.size.x, "m"),
                    row(format!("plane {} width", s.id), s.size.y, "m"),
                ],
                actions,
            );
        }
    }
    if let Some(room) = measure::room_summary(model, up) {
        ui.label(format!(
            "room: floor {:.2} m², ceiling {:.2} m high, {} walls ({})",
            room.floor.area,
            room.ceiling_height,
            room.walls.len(),
            room.walls
                .iter()
                .map(|w| format!("{:.2} m", w.size.x))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        if ui.button("Record room summary").clicked() {
            record(measure::summary_rows(&room), actions);
        }
    }
    if doc.measurements.is_empty() {
        return;
    }
    egui::Grid::new("measurements")
        .striped(true)
        .show(ui, |ui| {
            for (i, m) in doc.measurements.iter().enumerate() {
                ui.label(&m.what);
                ui.label(label(m));
                if ui
                    .small_button("x")
                    .on_hover_text("Remove this row")
                    .clicked()
                {
                    let mut all = doc.measurements.clone();
                    all.remove(i);
                    actions.push(UiAction::Doc(Command::SetMeasurements(all)));
                }
                ui.end_row();
            }
        });
    if ui
        .button("Clear measurements")
        .on_hover_text("Export model writes them as measurements.csv beside it")
        .clicked()
    {
        actions.push(UiAction::Doc(Command::SetMeasurements(Vec::new())));
    }
}

/// The recorded distances and the pending pick, drawn over the viewport.
pub fn draw(
    painter: &egui::Painter,
    doc: &Document,
    tool: &MeasureTool,
    to_screen: impl Fn(DVec3) -> Option<Pos2>,
) {
    let colour = Color32::from_rgb(255, 225, 60);
    for m in &doc.measurements {
        let [a, b] = match m.points.as_slice() {
            [a, b] => [DVec3::from(*a), DVec3::from(*b)],
            _ => continue,
        };
        if let (Some(p), Some(q)) = (to_screen(a), to_screen(b)) {
            painter.line_segment([p, q], Stroke::new(2.0, colour));
            painter.circle_filled(p, 3.0, colour);
            painter.circle_filled(q, 3.0, colour);
            let mid = p + (q - p) * 0.5;
            painter.text(
                mid + egui::vec2(0.0, -4.0),
                egui::Align2::CENTER_BOTTOM,
                label(m),
                egui::FontId::proportional(13.0),
                colour,
            );
        }
    }
    if let Some(p) = tool.pending.and_then(|p| to_screen(p.position())) {
        painter.circle_stroke(p, 6.0, Stroke::new(2.0, colour));
    }
}
