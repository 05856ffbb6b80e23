//! The Optimize settings window: what `topogs reconstruct` sets with flags, the app sets here
//! (pose refinement, what L_topo and Assemble read, how duplicate planes merge), and how
//! training shares the machine with the viewport (its share of the time while the view moves,
//! the viewport's render budget). Every control returns an `OptimizeAction` or a
//! `UiAction`; the trainer thread echoes the structure settings it uses, which the window
//! shows beside them.

use super::optimize::{OptimizeAction, TrainingRun};
use super::{UiAction, ViewState};
use crate::observe::Observe;

pub fn show(ctx: &egui::Context, t: &TrainingRun, view: &ViewState, actions: &mut Vec<UiAction>) {
    if !view.optimize_settings {
        return;
    }
    let mut open = true;
    // Below the toolbars, so that it never covers the buttons that open and run it.
    let top = egui::pos2(ctx.content_rect().center().x, 90.0);
    egui::Window::new("Optimize settings")
        .pivot(egui::Align2::CENTER_TOP)
        .default_pos(top)
        .open(&mut open)
        .resizable(false)
        .default_width(360.0)
        .show(ctx, |ui| body(ui, t, view, actions));
    if !open {
        actions.push(UiAction::ShowOptimizeSettings(false));
    }
}

fn body(ui: &mut egui::Ui, t: &TrainingRun, view: &ViewState, actions: &mut Vec<UiAction>) {
    let optimize = |a: OptimizeAction| UiAction::Optimize(a);
    ui.strong("Training");
    let mut pose = t.pose_refine;
    let r = ui
        .add_enabled(
            t.can_set_iters(),
            egui::Checkbox::new(&mut pose, "Refine camera poses"),
        )
        .on_hover_text(
            "Learn a 6-DoF correction of each training view's pose from the photometric \
             gradient, from half way through the run (CPU backend; the GPU backend ignores it). \
             For tracking poses off by centimetres. Fixed once the run has started; Reset to \
             change it.",
        );
    if r.changed() {
        actions.push(optimize(OptimizeAction::SetPoseRefine(pose)));
    }
    if t.backend == Some("gpu") && t.pose_refine {
        ui.small("the GPU backend trains without pose refinement");
    }
    ui.separator();
    ui.strong("Structure");
    let mut s = t.structure.clone();
    ui.label("L_topo fits the planes' lines to").on_hover_text(
        "Stage 2's topology loss pulls each pair of planes' intersection line onto the \
             boundary pixels of their regions: initialization's, or those re-observed from what \
             the model renders when stage 2 starts (reconstruct --topo-observe)",
    );
    ui.horizontal(|ui| {
        ui.radio_value(
            &mut s.topo_observe,
            Observe::Init,
            "initialization's boundaries",
        );
        ui.radio_value(
            &mut s.topo_observe,
            Observe::Trained,
            "boundaries re-observed at stage 2",
        );
    });
    ui.label("Assemble reads").on_hover_text(
        "The adjacencies, corners and extents that assembly connects the trained planes with: \
         re-observed from what the trained Gaussians render (duplicate planes merged first), or \
         initialization's (reconstruct --observe)",
    );
    ui.horizontal(|ui| {
        ui.radio_value(
            &mut s.observe,
            Observe::Trained,
            "the re-observed structure",
        );
        ui.radio_value(&mut s.observe, Observe::Init, "initialization's structure");
    });
    ui.checkbox(&mut s.merge.enabled, "Merge duplicate planes")
        .on_hover_text(
            "When re-observing, merge two trained planes that are one surface (reconstruct \
             --no-merge turns it off)",
        );
    ui.add_enabled_ui(s.merge.enabled, |ui| {
        egui::Grid::new("merge tolerances").show(ui, |ui| {
            drag(
                ui,
                "max angle (deg)",
                &mut s.merge.max_angle_deg,
                0.0..=90.0,
                0.1,
                "Planes further apart than this are never one surface; under 10 degrees \
                 initialization and assembly do not call a meeting an edge",
            );
            drag(
                ui,
                "max depth step (share of depth)",
                &mut s.merge.max_gap_rel,
                0.0..=0.5,
                0.001,
                "The median depth step where the two planes' renders meet must be under this \
                 share of the depth (0.015: 4.5 cm at 3 m)",
            );
            let mut px = s.merge.min_boundary_px as f64;
            drag(
                ui,
                "min shared boundary (px)",
                &mut px,
                0.0..=100_000.0,
                1.0,
                "Boundary pixels the two renders must share, over all views, before the depth \
                 test is believed",
            );
            s.merge.min_boundary_px = px.round() as usize;
            drag(
                ui,
                "seen apart (x fit residual)",
                &mut s.merge.seen_apart_rms,
                0.0..=100.0,
                0.1,
                "Two planes that one view segmented apart, whose own fits lie further apart than \
                 this many times their residual, never merge; 0 leaves it to the depth step",
            );
        });
    });
    if s != t.structure {
        actions.push(optimize(OptimizeAction::SetStructure(Box::new(s))));
    }
    match &t.applied_structure {
        Some(a) if *a == t.structure => ui.small("the trainer uses these"),
        Some(_) => ui.small("sent to the trainer"),
        None => ui.small("the trainer takes these when it starts"),
    };
    ui.separator();
    ui.strong("Sharing the machine with the viewport");
    let mut share = t.policy.interaction.share();
    let r = ui
        .add(egui::Slider::new(&mut share, 0.1..=1.0).text("training share while the view moves"))
        .on_hover_text(
            "While you turn or move the view, training runs this share of the time and waits \
             the rest, so that the viewport's renders find the cores free (1: never waits)",
        );
    if r.changed() {
        actions.push(optimize(OptimizeAction::SetTrainShare(share)));
    }
    let mut ms = view.render_budget.as_secs_f64() * 1e3;
    let r = ui
        .add(egui::Slider::new(&mut ms, 5.0..=200.0).text("viewport render budget (ms)"))
        .on_hover_text(
            "On the CPU rasterizer, a viewport render that would take longer than this while \
             the view moves or training runs is made at a lower resolution; the image sharpens \
             to full resolution once the view stays still",
        );
    if r.changed() {
        actions.push(UiAction::SetRenderBudget(
            std::time::Duration::from_secs_f64(ms / 1e3),
        ));
    }
}

fn drag(
    ui: &mut egui::Ui,
    label: &str,
    value: &mut f64,
    range: std::ops::RangeInclusive<f64>,
    speed: f64,
    help: &str,
) {
    let l = ui.label(label);
    ui.add(egui::DragValue::new(value).range(range).speed(speed))
        .labelled_by(l.id)
        .on_hover_text(help);
    ui.end_row();
}
