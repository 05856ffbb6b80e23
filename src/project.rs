//! A saved session, as a folder: `project.json` (what dataset, which version), `init.json` (the
//! full initialization, so reopening does not depend on re-running it), `decisions.json` (the
//! user's accept / reject per plane pair, in the format `topogs assemble --decisions` reads) and
//! `model.json` when a model was assembled, `trained_planes.json` when the optimizer has run
//! (its iteration and every global plane's current parameters) and `checkpoint.bin`, the
//! trainer's resumable state (`train::checkpoint`), so that a reopened project trains on from
//! where it was saved. Every file is written atomically, and the folder's `project.json` last,
//! so an interrupted save leaves the previous project readable.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::assemble::decisions::DecisionError;
use crate::assemble::Decisions;
use crate::init::{InitResult, PlaneParams};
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
    #[error(transparent)]
    Checkpoint(#[from] crate::train::TrainError),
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

/// The optimizer's planes at a given iteration, indexed by global plane id.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainedPlanes {
    pub iteration: u32,
    pub planes: Vec<PlaneParams>,
}

/// Everything a project folder holds, in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Project {
    pub dataset: String,
    pub init: InitResult,
    pub decisions: Decisions,
    pub model: Option<StructuredModel>,
    pub trained: Option<TrainedPlanes>,
    /// The trainer's checkpoint bytes, checked against `init` when read; shared because it
    /// is tens of megabytes and goes on to the trainer thread as it is.
    pub checkpoint: Option<Arc<Vec<u8>>>,
}

const TRAINED_FILE: &str = "trained_planes.json";
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";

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
        let tpath = dir.join(TRAINED_FILE);
        match &self.trained {
            Some(t) => io::write_json_atomic(&tpath, t)?,
            None => {
                let _ = std::fs::remove_file(&tpath);
            }
        }
        let cpath = dir.join(CHECKPOINT_FILE);
        match &self.checkpoint {
            Some(c) => io::write_atomic(&cpath, c)?,
            None => {
                let _ = std::fs::remove_file(&cpath);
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
        let tpath = dir.join(TRAINED_FILE);
        let trained: Option<TrainedPlanes> = if tpath.is_file() {
            Some(io::read_json(&tpath)?)
        } else {
            None
        };
        if let Some(t) = &trained {
            let bad = t.planes.iter().any(|p| {
                !(p.d.is_finite() && p.normal.iter().all(|c| c.is_finite()))
                    || p.normal.iter().map(|c| c * c).sum::<f64>() < 1e-12
            });
            if t.planes.len() != init.planes.len() || bad {
                return Err(ProjectError::Invalid {
                    path: io::show(&tpath),
                    problem: format!(
                        "{} planes{} for a project of {} planes",
                        t.planes.len(),
                        if bad { ", some not finite or zero" } else { "" },
                        init.planes.len()
                    ),
                });
            }
        }
        let cpath = dir.join(CHECKPOINT_FILE);
        let checkpoint = if cpath.is_file() {
            let bytes = std::fs::read(&cpath).map_err(|e| ProjectError::Invalid {
                path: io::show(&cpath),
                problem: e.to_string(),
            })?;
            let info = crate::train::checkpoint_info(&bytes, &cpath)?;
            if info.planes != init.planes.len() {
                return Err(ProjectError::Invalid {
                    path: io::show(&cpath),
                    problem: format!(
                        "a checkpoint of {} planes for a project of {} planes",
                        info.planes,
                        init.planes.len()
                    ),
                });
            }
            Some(Arc::new(bytes))
        } else {
            None
        };
        Ok(Project {
            dataset: pf.dataset,
            init,
            decisions,
            model,
            trained,
            checkpoint,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::GlobalPlane;

    fn project(planes: usize) -> Project {
        Project {
            dataset: "demo".into(),
            init: InitResult {
                planes: (0..planes)
                    .map(|id| GlobalPlane {
                        id,
                        normal: [0.0, 0.0, 1.0],
                        d: id as f64,
                        ..Default::default()
                    })
                    .collect(),
                ..Default::default()
            },
            decisions: Decisions::new(),
            model: None,
            trained: Some(TrainedPlanes {
                iteration: 42,
                planes: (0..planes)
                    .map(|i| PlaneParams {
                        normal: [0.0, 0.6, 0.8],
                        d: -(i as f64),
                    })
                    .collect(),
            }),
            checkpoint: None,
        }
    }

    #[test]
    fn trained_planes_survive_save_and_open() {
        let dir = tempfile::tempdir().unwrap();
        let p = project(3);
        p.save(dir.path()).unwrap();
        assert_eq!(Project::load(dir.path()).unwrap(), p);
        // Saving without them removes the stale file.
        let q = Project { trained: None, ..p };
        q.save(dir.path()).unwrap();
        assert_eq!(Project::load(dir.path()).unwrap().trained, None);
    }

    #[test]
    fn a_corrupt_checkpoint_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        project(3).save(dir.path()).unwrap();
        io::write_atomic(&dir.path().join(CHECKPOINT_FILE), b"TOPOGSCK\xff\xff").unwrap();
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("checkpoint.bin") && e.contains("header"), "{e}");
        // A checkpoint is kept byte for byte and removed when the project has none.
        let bytes = std::fs::read(dir.path().join(CHECKPOINT_FILE)).unwrap();
        assert_eq!(bytes, b"TOPOGSCK\xff\xff");
        project(3).save(dir.path()).unwrap();
        assert!(!dir.path().join(CHECKPOINT_FILE).exists());
    }

    #[test]
    fn trained_planes_of_another_project_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        project(3).save(dir.path()).unwrap();
        let mut other = project(2);
        other.init = project(3).init;
        io::write_json_atomic(&dir.path().join(TRAINED_FILE), &other.trained).unwrap();
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("trained_planes.json") && e.contains("2 planes"),
            "{e}"
        );
    }
}
