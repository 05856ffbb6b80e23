//! The loss plot under the viewport (egui_plot, log10 y axis): the total and the weighted terms
//! it is the sum of, as `Trainer::step` adds them (L_rgb, lambda_2 L_scale, L_geo, lambda_4
//! L_topo), so that every curve lies under the total and the curves show what drives it. The
//! unweighted L_topo (pixels, about 10) would float above a total of about 0.3.

use egui::Color32;
use egui_plot::{Corner, HoverPosition, Legend, Line, Plot, PlotPoints};

use super::optimize::TrainingRun;
use crate::train::{Losses, TrainConfig};

/// One weighted term of the total.
pub struct Term {
    pub name: String,
    pub colour: Color32,
    pub weight: f32,
    pub of: fn(&Losses) -> f32,
}

impl Term {
    pub fn value(&self, l: &Losses) -> f32 {
        self.weight * (self.of)(l)
    }
}

/// The terms whose sum is `Losses::total` under `c`, with a fixed colour each so that they
/// keep it when one is empty; the weight is in the name where it is not 1.
pub fn terms(c: &TrainConfig) -> Vec<Term> {
    let named = |base: &str, w: f32| {
        if w == 1.0 {
            base.to_string()
        } else {
            format!("{base} x{w}")
        }
    };
    vec![
        Term {
            name: "rgb".into(),
            colour: Color32::from_rgb(240, 90, 90),
            weight: 1.0,
            of: |l| l.rgb,
        },
        Term {
            name: named("scale", c.scale_weight),
            colour: Color32::from_rgb(220, 180, 60),
            weight: c.scale_weight,
            of: |l| l.scale,
        },
        Term {
            name: "geo".into(),
            colour: Color32::from_rgb(90, 200, 110),
            weight: if c.geo { 1.0 } else { 0.0 },
            of: |l| l.geo,
        },
        Term {
            name: named("topo", c.topo_weight),
            colour: Color32::from_rgb(90, 160, 255),
            weight: c.topo_weight,
            of: |l| l.topo,
        },
    ]
}

/// log10 of the positive finite values (a log axis: the losses span decades, and L_topo is
/// zero in stage 1, which a log axis leaves out).
fn log_points(history: &[(u32, Losses)], f: impl Fn(&Losses) -> f32) -> PlotPoints<'static> {
    history
        .iter()
        .filter_map(|(it, l)| {
            let v = f(l) as f64;
            (v.is_finite() && v > 0.0).then(|| [*it as f64, v.log10()])
        })
        .collect()
}

pub fn show(ui: &mut egui::Ui, t: &TrainingRun) {
    let config = t.built.clone().unwrap_or_else(|| t.config());
    Plot::new("losses")
        .legend(
            Legend::default()
                .position(Corner::RightTop)
                .follow_insertion_order(true),
        )
        .x_axis_label("iteration")
        .y_axis_formatter(|mark, _| format!("{:.0e}", 10f64.powf(mark.value)))
        .label_formatter(|pos| match pos {
            HoverPosition::NearDataPoint {
                plot_name,
                position,
                ..
            } => Some(format!(
                "{plot_name}\niteration {:.0}: {:.4}",
                position.x,
                10f64.powf(position.y)
            )),
            HoverPosition::Elsewhere { .. } => None,
        })
        .allow_scroll(false)
        .include_x(0.0)
        .include_x(t.history.last().map_or(1.0, |(it, _)| *it as f64 + 1.0))
        .show(ui, |plot| {
            plot.line(
                Line::new("total", log_points(&t.history, |l| l.total))
                    .color(Color32::from_rgb(240, 240, 240)),
            );
            for term in terms(&config) {
                let points = log_points(&t.history, |l| term.value(l));
                plot.line(Line::new(term.name.clone(), points).color(term.colour));
            }
        });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_weight_other_than_one_is_named_and_geo_off_weighs_nothing() {
        let c = TrainConfig {
            geo: false,
            ..Default::default()
        };
        let t = terms(&c);
        let names: Vec<&str> = t.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["rgb", "scale x100", "geo", "topo x0.02"]);
        let l = Losses {
            geo: 3.0,
            topo: 10.0,
            ..Default::default()
        };
        assert_eq!(t[2].value(&l), 0.0);
        assert!((t[3].value(&l) - 0.2).abs() < 1e-6);
    }
}
