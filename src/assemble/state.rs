//! `init_full.json`: what `topogs assemble STATE` reads to assemble (or re-assemble with other
//! parameters) without the dataset or a project: the full `InitResult` (labels, regions,
//! B_ij, corners; the `init.json` summary lacks these), the cameras of its views, and
//! optionally the current plane parameters (defaulting to the initial ones). `topogs
//! assemble` and `topogs reconstruct` write it next to their model, reconstruct's with the
//! trained planes and the structure re-observed from the trained model (`observe`), which
//! `topogs assemble --observe init|trained` chooses between. One file, so that they cannot
//! come from different runs.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::init::InitResult;
use crate::io::{self, IoError};
use crate::model::geometry::Plane;
use crate::observe::{Observe, Reobserved};
use crate::scene::Camera;

pub const STATE_FILE: &str = "init_full.json";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssembleState {
    pub init: InitResult,
    /// Camera of dataset view v at index v.
    pub cameras: Vec<Camera>,
    /// Current parameters of global plane i; the initial planes when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub planes: Option<Vec<Plane>>,
    /// The structure re-observed from what the trained Gaussians render, with its planes and
    /// merges; absent before training.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained: Option<Reobserved>,
}

impl AssembleState {
    pub fn planes(&self) -> Vec<Plane> {
        self.planes
            .clone()
            .unwrap_or_else(|| self.init.plane_params())
    }

    /// The structure and planes assembly reads: the re-observed ones when asked for and
    /// present, else initialization's with the current planes.
    pub fn observed(&self, which: Observe) -> (&InitResult, Vec<Plane>) {
        match (which, &self.trained) {
            (Observe::Trained, Some(r)) => (&r.init, r.planes.clone()),
            _ => (&self.init, self.planes()),
        }
    }

    /// Reads `dir/init_full.json`.
    pub fn load(dir: &Path) -> Result<Self, IoError> {
        let path = dir.join(STATE_FILE);
        let state: AssembleState = io::read_json(&path)?;
        super::validate::check_state(&state.init, &state.cameras, state.planes.as_deref())
            .map_err(|e| io::format_err(&path, e))?;
        if let Some(r) = &state.trained {
            super::validate::check_state(&r.init, &state.cameras, Some(&r.planes))
                .map_err(|e| io::format_err(&path, format!("trained structure: {e}")))?;
        }
        Ok(state)
    }

    pub fn save(&self, dir: &Path) -> Result<(), IoError> {
        io::write_json_atomic(&dir.join(STATE_FILE), self)
    }
}
