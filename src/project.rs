//! A saved session, as a folder: `project.json` (what dataset, which version), `init.json` (the
//! full initialization, so reopening does not depend on re-running it), `decisions.json` (the
//! user's accept / reject per plane pair, in the format `topogs assemble --decisions` reads) and
//! `model.json` when a model was assembled. Every file is written atomically, and the folder's
//! `project.json` last, so an interrupted save leaves the previous project readable.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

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

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DecisionValue {
    #[default]
    Auto,
    Accept,
    Reject,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionEntry {
    pub planes: [usize; 2],
    pub decision: DecisionValue,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionsFile {
    pub decisions: Vec<DecisionEntry>,
}

/// Everything a project folder holds, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Project {
    pub dataset: String,
    pub init: InitResult,
    pub decisions: BTreeMap<[usize; 2], DecisionValue>,
    pub model: Option<StructuredModel>,
}

pub fn is_project(dir: &Path) -> bool {
    dir.join(PROJECT_FILE).is_file()
}

impl Project {
    pub fn save(&self, dir: &Path) -> Result<(), ProjectError> {
        io::create_dir_all(dir)?;
        io::write_json_atomic(&dir.join("init.json"), &self.init)?;
        let decisions = DecisionsFile {
            decisions: self.decisions.iter().map(|(p, d)| DecisionEntry { planes: *p, decision: *d }).collect(),
        };
        io::write_json_atomic(&dir.join("decisions.json"), &decisions)?;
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
                problem: format!("project version {} is not supported (this is version 1)", pf.version),
            });
        }
        let init: InitResult = io::read_json(&dir.join("init.json"))?;
        let dpath = dir.join("decisions.json");
        let df: DecisionsFile = if dpath.is_file() { io::read_json(&dpath)? } else { DecisionsFile::default() };
        let mut decisions = BTreeMap::new();
        for e in df.decisions {
            let p = [e.planes[0].min(e.planes[1]), e.planes[0].max(e.planes[1])];
            if p[1] >= init.planes.len() || p[0] == p[1] {
                return Err(ProjectError::Invalid {
                    path: io::show(&dpath),
                    problem: format!("decision names planes {:?}; the project has planes 0 to {}", e.planes, init.planes.len().saturating_sub(1)),
                });
            }
            decisions.insert(p, e.decision);
        }
        let mpath = dir.join("model.json");
        let model = if mpath.is_file() { Some(StructuredModel::load(&mpath)?) } else { None };
        Ok(Project { dataset: pf.dataset, init, decisions, model })
    }
}
