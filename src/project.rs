//! A saved session, as a folder: `project.json` (what dataset, which version), `init.json` (the
//! full initialization, so reopening does not depend on re-running it), `decisions.json` (the
//! user's accept / reject per plane pair, in the format `topogs assemble --decisions` reads) and
//! `model.json` when a model was assembled. Every file is written atomically, and the folder's
//! `project.json` last, so an interrupted save leaves the previous project readable.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::assemble::decisions::DecisionError;
use crate::assemble::Decisions;
use crate::init::InitResult;
use crate::io::{self, IoError};
use crate::model::StructuredModel;

pub const PROJECT_FILE: &str = "project.json";

#[derive(Debug, thiserror::Error)]
pub enum ProjectError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Decisions(#[from] DecisionError),
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectFile {
    pub version: u32,
    /// What `Dataset::open` takes: a folder, a scene spec or `demo`.
    pub dataset: String,
    pub written_by: String,
}

/// Everything a project folder holds, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Project {
    pub dataset: String,
    pub init: InitResult,
    pub decisions: Decisions,
    pub model: Option<StructuredModel>,
}

pub fn is_project(dir: &Path) -> bool {
    dir.join(PROJECT_FILE).is_file()
}

impl Project {
    pub fn save(&self, dir: &Path) -> Result<(), ProjectError> {
        io::create_dir_all(dir)?;
        io::write_json_atomic(&dir.join("init.json"), &self.init)?;
        self.decisions.save(&dir.join("decisions.json"))?;
        let model_path = dir.join("model.json");
        match &self.model {
            Some(m) => m.save(&model_path)?,
            None => {
                // A stale model from an earlier save would not match these decisions.
                let _ = std::fs::remove_file(&model_path);
            }
        }
        let file = ProjectFile {
            version: 1,
            dataset: self.dataset.clone(),
            written_by: format!("topogs {}", env!("CARGO_PKG_VERSION")),
        };
        io::write_json_atomic(&dir.join(PROJECT_FILE), &file)?;
        Ok(())
    }

    pub fn load(dir: &Path) -> Result<Project, ProjectError> {
        let pf_path = dir.join(PROJECT_FILE);
        let pf: ProjectFile = io::read_json(&pf_path)?;
        if pf.version != 1 {
            return Err(ProjectError::Invalid {
                path: io::show(&pf_path),
                problem: format!(
                    "project version {} is not supported (this is version 1)",
                    pf.version
                ),
            });
        }
        let init: InitResult = io::read_json(&dir.join("init.json"))?;
        let dpath = dir.join("decisions.json");
        let decisions = if dpath.is_file() {
            Decisions::load(&dpath)?
        } else {
            Decisions::new()
        };
        if let Some(((a, b), _)) = decisions.iter().find(|((_, b), _)| *b >= init.planes.len()) {
            return Err(ProjectError::Invalid {
                path: io::show(&dpath),
                problem: format!(
                    "a decision names planes [{a}, {b}]; the project has {} planes",
                    init.planes.len()
                ),
            });
        }
        let mpath = dir.join("model.json");
        let model = if mpath.is_file() {
            Some(StructuredModel::load(&mpath)?)
        } else {
            None
        };
        Ok(Project {
            dataset: pf.dataset,
            init,
            decisions,
            model,
        })
    }
}
