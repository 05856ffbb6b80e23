//! The adjacency table: one row per global adjacency (a pair of planes seen touching), with its
//! views, mu_ij and w_ij under the current planes (see `rows`) and the user's decision; sortable,
//! filterable, with Accept / Reject / Auto per row and for the checked rows. Selection is
//! shared with the inspector and the viewport through `ViewState::selected`: the selected row
//! is highlighted, and scrolled into view when it was selected elsewhere. The scrolled part is
//! a whole number of rows high, so that no row is cut at the panel's bottom.

use std::collections::BTreeSet;

use egui::{Color32, Rect, RichText};

use super::document::{pair, Command, Decision, Document};
use super::topology::{edge_stats, EdgeStats};
use super::{UiAction, ViewState};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SortBy {
    #[default]
    Id,
    Weight,
    Mu,
    Views,
}

#[derive(Default)]
pub struct TableState {
    pub sort: SortBy,
    pub descending: bool,
    pub filter: String,
    pub checked: BTreeSet<usize>,
    /// The selection the table last scrolled to, so that it scrolls once per selection and
    /// leaves the user's scrolling alone after that.
    scrolled_to: Option<usize>,
    /// Where the rows showed in the last frame (the scroll area's visible rect), for the UI
    /// tests that check no row is cut.
    pub visible: Option<Rect>,
}

/// What the Filter field takes; its placeholder is the short form, the hover the long one.
const FILTER_HINT: &str = "plane id or decision";
const FILTER_HELP: &str = "a plane id (rows of that plane), or accept / reject / auto";

pub struct Row {
    pub id: usize,
    pub planes: [usize; 2],
    pub views: usize,
    pub stats: EdgeStats,
    pub decision: Decision,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Statistics per adjacency: the optimizer's (averaged over its training views) once it ran,
/// otherwise (and for adjacencies it has no statistics for, e.g. of merged planes) the median
/// over the adjacency's views of mu, sigma2 and w under the current planes.
pub fn rows(doc: &Document) -> Vec<Row> {
    doc.init
        .adjacencies
        .iter()
        .map(|a| {
            let trained = doc
                .trained
                .as_ref()
                .and_then(|t| t.adjacencies.get(&a.id))
                .copied();
            let stats = trained.unwrap_or_else(|| {
                let (pa, pb) = (doc.plane(a.planes[0]), doc.plane(a.planes[1]));
                let per_view: Vec<EdgeStats> = a
                    .observations
                    .iter()
                    .filter_map(|r| {
                        let cam = &doc.dataset.views.get(r.view)?.camera;
                        edge_stats(cam, &pa, &pb, doc.init.observation(*r))
                    })
                    .collect();
                EdgeStats {
                    mu: median(per_view.iter().map(|s| s.mu).collect()),
                    sigma2: median(per_view.iter().map(|s| s.sigma2).collect()),
                    w: median(per_view.iter().map(|s| s.w).collect()),
                }
            });
            let views: BTreeSet<usize> = a.observations.iter().map(|r| r.view).collect();
            Row {
                id: a.id,
                planes: a.planes,
                views: views.len(),
                stats,
                decision: doc.decision(pair(a.planes[0], a.planes[1])),
            }
        })
        .collect()
}

fn decision_buttons(ui: &mut egui::Ui, current: Decision) -> Option<Decision> {
    labelled_decision_buttons(ui, current, ["Accept", "Reject", "Auto"])
}

/// Accept / Reject / Auto as selectable labels, the current one highlighted; `labels` name
/// them in that order (the Gaps panel words them for corners).
pub(super) fn labelled_decision_buttons(
    ui: &mut egui::Ui,
    current: Decision,
    labels: [&str; 3],
) -> Option<Decision> {
    let mut out = None;
    for ((d, colour), label) in [
        (Decision::Accept, Color32::from_rgb(60, 200, 90)),
        (Decision::Reject, Color32::from_rgb(230, 70, 70)),
        (Decision::Auto, Color32::from_gray(190)),
    ]
    .into_iter()
    .zip(labels)
    {
        let text = if current == d {
            RichText::new(label).strong().color(colour)
        } else {
            RichText::new(label)
        };
        if ui.selectable_label(current == d, text).clicked() && current != d {
            out = Some(d);
        }
    }
    out
}

pub fn show(ui: &mut egui::Ui, doc: &Document, view: &mut ViewState, actions: &mut Vec<UiAction>) {
    let mut all = rows(doc);
    let t = &mut view.table;
    ui.horizontal(|ui| {
        let label = ui.label("Filter");
        // As wide as its placeholder, so that the placeholder is never cut.
        let hint = egui::WidgetText::from(FILTER_HINT).into_galley(
            ui,
            Some(egui::TextWrapMode::Extend),
            f32::INFINITY,
            egui::TextStyle::Body,
        );
        ui.add(
            egui::TextEdit::singleline(&mut t.filter)
                .hint_text(FILTER_HINT)
                .desired_width(hint.size().x + 4.0),
        )
        .labelled_by(label.id)
        .on_hover_text(FILTER_HELP);
        ui.label("Sort");
        for (s, label) in [
            (SortBy::Id, "id"),
            (SortBy::Weight, "w"),
            (SortBy::Mu, "mu"),
            (SortBy::Views, "views"),
        ] {
            if ui.selectable_label(t.sort == s, label).clicked() {
                if t.sort == s {
                    t.descending = !t.descending;
                } else {
                    t.sort = s;
                    t.descending = s != SortBy::Id;
                }
            }
        }
    });
    let f = t.filter.trim().to_lowercase();
    all.retain(|r| {
        f.is_empty()
            || match f.as_str() {
                "accept" | "accepted" => r.decision == Decision::Accept,
                "reject" | "rejected" => r.decision == Decision::Reject,
                "auto" => r.decision == Decision::Auto,
                _ => f.parse::<usize>().is_ok_and(|p| r.planes.contains(&p)),
            }
    });
    let key = |r: &Row| match t.sort {
        SortBy::Id => r.id as f64,
        SortBy::Weight => r.stats.w,
        SortBy::Mu => r.stats.mu,
        SortBy::Views => r.views as f64,
    };
    all.sort_by(|a, b| {
        let o = key(a).total_cmp(&key(b));
        if t.descending {
            o.reverse()
        } else {
            o
        }
    });
    ui.horizontal(|ui| {
        ui.label(format!(
            "{} adjacencies, {} checked",
            all.len(),
            t.checked.len()
        ));
        for (d, label) in [
            (Decision::Accept, "Accept checked"),
            (Decision::Reject, "Reject checked"),
            (Decision::Auto, "Auto checked"),
        ] {
            if ui
                .add_enabled(!t.checked.is_empty(), egui::Button::new(label))
                .clicked()
            {
                let list = t
                    .checked
                    .iter()
                    .map(|&id| (doc.init.adjacencies[id].planes, d))
                    .map(|(p, d)| (pair(p[0], p[1]), d))
                    .collect();
                actions.push(UiAction::Doc(Command::SetDecisions(list)));
            }
        }
    });
    if view.selected.is_none() {
        t.scrolled_to = None;
    }
    // Every row is at least as high as its tallest widget (a button), so that rows have one
    // pitch and the scrolled part can be a whole number of them.
    let spacing = ui.spacing().item_spacing.y;
    let button =
        ui.text_style_height(&egui::TextStyle::Button) + 2.0 * ui.spacing().button_padding.y;
    let row = ui.spacing().interact_size.y.max(button).ceil();
    let pitch = row + spacing;
    let rows_fit = ((ui.available_height() + spacing) / pitch).floor().max(1.0);
    let selected_row = all
        .iter()
        .position(|r| view.selected == Some(r.id))
        .map(|i| i + 1);
    let highlight = ui.visuals().selection.bg_fill.gamma_multiply(0.45);
    let out = egui::ScrollArea::vertical()
        .auto_shrink([false, true])
        .max_height(rows_fit * pitch - spacing)
        .show(ui, |ui| {
            egui::Grid::new("adjacency-table")
                .num_columns(6)
                .min_row_height(row)
                .with_row_color(move |i, style| {
                    if Some(i) == selected_row {
                        Some(highlight)
                    } else {
                        (i % 2 == 1).then_some(style.visuals.faint_bg_color)
                    }
                })
                .show(ui, |ui| {
                    for h in ["id", "planes", "views", "mu (px)", "w", "decision"] {
                        ui.label(RichText::new(h).strong());
                    }
                    ui.end_row();
                    for r in &all {
                        let mut on = t.checked.contains(&r.id);
                        let check = ui.checkbox(&mut on, format!("#{}", r.id));
                        if check.changed() {
                            if on {
                                t.checked.insert(r.id);
                            } else {
                                t.checked.remove(&r.id);
                            }
                        }
                        let selected = view.selected == Some(r.id);
                        if selected && t.scrolled_to != Some(r.id) {
                            t.scrolled_to = Some(r.id);
                            if !ui.clip_rect().contains_rect(check.rect) {
                                check.scroll_to_me(Some(egui::Align::Center));
                            }
                        }
                        let planes = format!("{} - {}", r.planes[0], r.planes[1]);
                        if ui
                            .selectable_label(selected, planes)
                            .on_hover_text("select: shown in the inspector and the viewport")
                            .clicked()
                        {
                            // Selected here, the row is in view already.
                            t.scrolled_to = (!selected).then_some(r.id);
                            actions.push(UiAction::Select(if selected {
                                None
                            } else {
                                Some(r.id)
                            }));
                        }
                        ui.label(r.views.to_string());
                        ui.label(format!("{:.2}", r.stats.mu));
                        ui.label(format!("{:.3}", r.stats.w));
                        ui.horizontal(|ui| {
                            if let Some(d) = decision_buttons(ui, r.decision) {
                                actions.push(UiAction::Doc(Command::SetDecisions(vec![(
                                    pair(r.planes[0], r.planes[1]),
                                    d,
                                )])));
                            }
                        });
                        ui.end_row();
                    }
                });
        });
    t.visible = Some(out.inner_rect);
}
