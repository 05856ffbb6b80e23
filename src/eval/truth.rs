//! Which ground truth a prediction is scored against: the observed truth (the GT restricted to
//! what the views observe, `scene::observed`), the default, or all of it (`--all`). Owns the
//! choice, the fallback when a dataset has no `gt/observed.json`, and the GT mesh that goes
//! with the chosen model; the metrics themselves are computed elsewhere in `eval`.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::model::mesh::PlaneMesh;
use crate::model::StructuredModel;
use crate::scene::observed::ObservedCounts;
use crate::scene::Observed;

/// The truth asked for. `metrics.json` writes it as `"observed"` or `"all"`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Truth {
    #[default]
    Observed,
    All,
}

impl Truth {
    pub fn name(self) -> &'static str {
        match self {
            Truth::Observed => "observed",
            Truth::All => "all",
        }
    }
}

/// The ground truth to score against, and what it is.
pub struct ChosenTruth<'a> {
    pub model: Cow<'a, StructuredModel>,
    pub mesh: Cow<'a, PlaneMesh>,
    /// The truth actually used: `All` when `Observed` was asked for and nothing says what
    /// was observed.
    pub truth: Truth,
    /// Observed elements of the full GT, when known.
    pub counts: Option<ObservedCounts>,
    /// One line for the user saying which truth this is.
    pub note: String,
}

/// The GT model and mesh for `truth`. The observed mesh is the observed model's tessellation
/// (its planes cut to what the views see, docs/METRICS.md).
pub fn choose<'a>(
    model: &'a StructuredModel,
    mesh: &'a PlaneMesh,
    observed: Option<&Observed>,
    truth: Truth,
) -> ChosenTruth<'a> {
    let counts = observed.map(|o| o.counts(model));
    match (truth, observed) {
        (Truth::All, _) => ChosenTruth {
            model: Cow::Borrowed(model),
            mesh: Cow::Borrowed(mesh),
            truth: Truth::All,
            counts,
            note: format!(
                "truth: all of the ground truth ({} planes, {} edges, {} vertices{})",
                model.planes.len(),
                model.edges.len(),
                model.vertices.len(),
                counts.map_or(String::new(), |c| format!("; the views observe {c}"))
            ),
        },
        (Truth::Observed, None) => ChosenTruth {
            model: Cow::Borrowed(model),
            mesh: Cow::Borrowed(mesh),
            truth: Truth::All,
            counts: None,
            note: "truth: all of the ground truth (no gt/observed.json: a dataset written before \
                   observations were recorded; regenerate it to score against what the views see)"
                .to_string(),
        },
        (Truth::Observed, Some(o)) => {
            let restricted = o.restrict(model);
            let mesh = PlaneMesh::from_model(&restricted);
            let c = counts.unwrap_or_default();
            ChosenTruth {
                note: format!(
                    "truth: observed (what the views see: {c}; the observed model has {} edges \
                     and {} vertices, open ends included; --all scores against everything)",
                    restricted.edges.len(),
                    restricted.vertices.len()
                ),
                model: Cow::Owned(restricted),
                mesh: Cow::Owned(mesh),
                truth: Truth::Observed,
                counts,
            }
        }
    }
}
