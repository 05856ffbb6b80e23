//! The Gaps panel: what the last assembly left open (edge ends no corner closes, plane parts
//! no edges enclose) and every corner that gap closing inferred or considered, with its
//! evidence and Infer / Leave open / Auto (Accept / Reject / Auto), decided like an adjacency (assembly reads the
//! decision the next time it runs).

use egui::{Color32, RichText};

use super::document::{Command, Document};
use super::UiAction;
use crate::assemble::{Closing, ClosingKind, ClosingVerdict, Gap};

/// What the last assembly reported, kept for this panel.
#[derive(Clone, Debug, Default)]
pub struct AssemblyReport {
    pub gaps: Vec<Gap>,
    pub closings: Vec<Closing>,
}

fn cm(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{:.1}", 100.0 * x))
        .collect::<Vec<_>>()
        .join(", ")
}

pub fn show(
    ui: &mut egui::Ui,
    doc: &Document,
    report: &AssemblyReport,
    actions: &mut Vec<UiAction>,
) {
    let open = report
        .gaps
        .iter()
        .filter(|g| matches!(g, Gap::OpenEnd { .. }))
        .count();
    let inferred = report.closings.iter().filter(|c| c.closed()).count();
    let title = format!(
        "Gaps: {open} open ends, {} unbounded parts; {inferred} closed by inference",
        report.gaps.len() - open
    );
    egui::CollapsingHeader::new(title)
        .id_salt("gaps")
        .show(ui, |ui| {
            egui::ScrollArea::vertical()
                .id_salt("gaps_scroll")
                .max_height(160.0)
                .show(ui, |ui| {
                    // Inferred corners first: they are what the user came to check.
                    let mut corners: Vec<&Closing> = report
                        .closings
                        .iter()
                        .filter(|c| c.kind == ClosingKind::Corner)
                        .collect();
                    corners.sort_by_key(|c| !c.closed());
                    egui::Grid::new("corners").striped(true).show(ui, |ui| {
                        for c in corners {
                            corner_row(ui, doc, c, actions);
                            ui.end_row();
                        }
                    });
                    for c in report
                        .closings
                        .iter()
                        .filter(|c| c.kind == ClosingKind::Bridge)
                    {
                        ui.label(format!(
                            "joined planes {:?} across {} cm",
                            c.planes,
                            cm(&c.evidence_m)
                        ));
                    }
                    for g in &report.gaps {
                        match g {
                            Gap::OpenEnd {
                                planes, position, ..
                            } => ui.label(format!(
                                "open end of planes {planes:?} at ({:.2}, {:.2}, {:.2})",
                                position[0], position[1], position[2]
                            )),
                            Gap::UnboundedPart { plane, area_m2 } => ui.label(format!(
                                "plane {plane}: {area_m2:.2} m2 outside its edges' loops"
                            )),
                        };
                    }
                });
        });
}

fn corner_row(ui: &mut egui::Ui, doc: &Document, c: &Closing, actions: &mut Vec<UiAction>) {
    let Ok(t) = <[usize; 3]>::try_from(c.planes.as_slice()) else {
        return;
    };
    {
        let (text, colour) = match c.verdict {
            ClosingVerdict::Closed => ("inferred", Color32::from_rgb(120, 200, 255)),
            ClosingVerdict::Accepted => ("accepted", Color32::from_rgb(60, 200, 90)),
            ClosingVerdict::Rejected => ("rejected", Color32::from_rgb(230, 70, 70)),
            ClosingVerdict::WeakEvidence => ("open", Color32::from_gray(160)),
        };
        ui.label(RichText::new(text).color(colour));
        ui.label(format!("corner {t:?}")).on_hover_text(format!(
            "ends moved {} cm; distance to each plane's observed region {} cm",
            cm(&c.moved_m),
            cm(&c.evidence_m)
        ));
        let current = doc.decisions.corner(t);
        let labels = ["Infer", "Leave open", "Auto"];
        ui.horizontal(|ui| {
            if let Some(d) = super::adjacency_table::labelled_decision_buttons(ui, current, labels)
            {
                actions.push(UiAction::Doc(Command::SetCornerDecision(t, d)));
            }
        });
    }
}
