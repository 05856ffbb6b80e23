//! A saved session, as a folder: `project.json`, the manifest (what dataset, which version,
//! which generation folder holds the files, each file's size and checksum), and in the
//! generation folder `gen-NNNNNN/`: `init.json` (the full initialization, so reopening does
//! not depend on re-running it), `decisions.json` (the user's accept / reject per plane pair, in
//! the format `topogs assemble --decisions` reads), `model.json` when a model was assembled,
//! `trained_planes.json` when the optimizer has run (its iteration and every global plane's
//! current parameters) and `checkpoint.bin`, the trainer's resumable state
//! (`train::checkpoint`), so that a reopened project trains on from where it was saved.
//!
//! Crash safety: a save writes a complete new generation folder (each file fsynced), renames it
//! into place, and only then replaces `project.json` atomically; older generations are removed
//! after that. A kill at any moment leaves `project.json` naming either the previous
//! generation, still whole, or the new one, already whole. Every file is checked against the
//! manifest and validated when the project opens, so an error names the file and the field.
//! Version-1 projects (files beside `project.json`, no manifest) still open.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::assemble::decisions::DecisionError;
use crate::assemble::Decisions;
use crate::init::InitResult;
use crate::io::{self, IoError};
use crate::model::geometry::Plane;
use crate::model::StructuredModel;

pub const PROJECT_FILE: &str = "project.json";
const VERSION: u32 = 2;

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

fn invalid(path: &Path, problem: impl Into<String>) -> ProjectError {
    ProjectError::Invalid {
        path: io::show(path),
        problem: problem.into(),
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectFile {
    pub version: u32,
    /// What `Dataset::open` takes: a folder, a scene spec or `demo`.
    pub dataset: String,
    pub written_by: String,
    /// The generation folder holding the files (version 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub generation: Option<String>,
    /// Each file of the generation by name (version 2); a file not listed is absent.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub files: BTreeMap<String, FileEntry>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileEntry {
    pub bytes: u64,
    /// `io::checksum` of the file, as 16 hex digits.
    pub fnv64: String,
}

/// The optimizer's planes at a given iteration, indexed by global plane id.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainedPlanes {
    pub iteration: u32,
    pub planes: Vec<Plane>,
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
    /// The measurements the user recorded on the model (`model::measure`).
    pub measurements: Vec<crate::model::measure::Measurement>,
}

const INIT_FILE: &str = "init.json";
const DECISIONS_FILE: &str = "decisions.json";
const MODEL_FILE: &str = "model.json";
const TRAINED_FILE: &str = "trained_planes.json";
pub const CHECKPOINT_FILE: &str = "checkpoint.bin";
const MEASUREMENTS_FILE: &str = "measurements.json";
const ALL_FILES: [&str; 6] = [
    INIT_FILE,
    DECISIONS_FILE,
    MODEL_FILE,
    TRAINED_FILE,
    CHECKPOINT_FILE,
    MEASUREMENTS_FILE,
];

pub fn is_project(dir: &Path) -> bool {
    dir.join(PROJECT_FILE).is_file()
}

/// `gen-` and digits: anything else in a manifest (`..`, a path) is refused.
fn generation_number(name: &str) -> Option<u64> {
    let digits = name.strip_prefix("gen-")?;
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()))
        .then(|| digits.parse().ok())
        .flatten()
}

fn json_bytes<T: Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).expect("serializing plain data cannot fail")
}

/// Stages of a save, for the app's progress indicator: (files written, files to write).
pub type SaveProgress<'a> = &'a (dyn Fn(usize, usize) + Sync);

impl Project {
    /// The files of this project and their bytes, in the order they are written.
    fn files(&self) -> Vec<(&'static str, Arc<Vec<u8>>)> {
        let mut out = vec![
            (INIT_FILE, Arc::new(json_bytes(&self.init))),
            (DECISIONS_FILE, Arc::new(self.decisions.to_json())),
        ];
        if let Some(m) = &self.model {
            out.push((MODEL_FILE, Arc::new(json_bytes(m))));
        }
        if let Some(t) = &self.trained {
            out.push((TRAINED_FILE, Arc::new(json_bytes(t))));
        }
        if let Some(c) = &self.checkpoint {
            out.push((CHECKPOINT_FILE, c.clone()));
        }
        if !self.measurements.is_empty() {
            out.push((MEASUREMENTS_FILE, Arc::new(json_bytes(&self.measurements))));
        }
        out
    }

    pub fn save(&self, dir: &Path) -> Result<(), ProjectError> {
        self.save_with_progress(dir, &|_, _| {})
    }

    /// Saves as a new generation; `progress` hears (files written, files in all) as it goes.
    pub fn save_with_progress(
        &self,
        dir: &Path,
        progress: SaveProgress,
    ) -> Result<(), ProjectError> {
        io::create_dir_all(dir)?;
        let old = read_manifest(dir).ok().and_then(|m| m.generation);
        let next = 1 + existing_generations(dir)?
            .iter()
            .filter_map(|n| generation_number(n))
            .chain(old.as_deref().and_then(generation_number))
            .max()
            .unwrap_or(0);
        let name = format!("gen-{next:06}");
        let staging = dir.join(format!(".{name}.tmp"));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| os(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| os(&staging, e))?;
        let files = self.files();
        let mut entries = BTreeMap::new();
        for (i, (file, bytes)) in files.iter().enumerate() {
            progress(i, files.len() + 1);
            io::write_atomic(&staging.join(file), bytes)?;
            entries.insert(
                file.to_string(),
                FileEntry {
                    bytes: bytes.len() as u64,
                    fnv64: format!("{:016x}", io::checksum(bytes)),
                },
            );
        }
        let target = dir.join(&name);
        std::fs::rename(&staging, &target).map_err(|e| os(&target, e))?;
        sync_dir(dir);
        let manifest = ProjectFile {
            version: VERSION,
            dataset: self.dataset.clone(),
            written_by: format!("topogs {}", env!("CARGO_PKG_VERSION")),
            generation: Some(name.clone()),
            files: entries,
        };
        progress(files.len(), files.len() + 1);
        // The switch: before this rename the previous generation is the project, after it
        // the new one.
        io::write_json_atomic(&dir.join(PROJECT_FILE), &manifest)?;
        // Older generations, leftovers of killed saves and a version-1 project's loose files
        // are garbage now; failing to remove them loses nothing.
        for old in existing_generations(dir)? {
            if old != name {
                let _ = std::fs::remove_dir_all(dir.join(old));
            }
        }
        for f in ALL_FILES {
            let _ = std::fs::remove_file(dir.join(f));
        }
        // A save killed while writing the manifest leaves its temporary file beside it.
        for stale in stale_manifest_temps(dir) {
            let _ = std::fs::remove_file(dir.join(stale));
        }
        Ok(())
    }

    pub fn load(dir: &Path) -> Result<Project, ProjectError> {
        let pf_path = dir.join(PROJECT_FILE);
        let pf = read_manifest(dir)?;
        let (folder, checked) = match (pf.version, &pf.generation) {
            (1, _) => (dir.to_path_buf(), false),
            (2, Some(g)) if generation_number(g).is_some() => (dir.join(g), true),
            (2, g) => {
                return Err(invalid(
                    &pf_path,
                    format!("generation {g:?} is not a generation folder name (gen-NNNNNN)"),
                ))
            }
            (v, _) => {
                return Err(invalid(
                    &pf_path,
                    format!("project version {v} is not supported (this is version {VERSION})"),
                ))
            }
        };
        if let Some(name) = pf.files.keys().find(|k| !ALL_FILES.contains(&k.as_str())) {
            return Err(invalid(
                &pf_path,
                format!("files names '{name}', which is not a project file"),
            ));
        }
        // Reads a file of the project: None when absent, its bytes checked against the
        // manifest in a version-2 project.
        let read = |name: &str| -> Result<Option<(PathBuf, Vec<u8>)>, ProjectError> {
            let path = folder.join(name);
            let listed = pf.files.get(name);
            if checked && listed.is_none() {
                return Ok(None);
            }
            if !checked && !path.is_file() {
                return Ok(None);
            }
            let bytes = std::fs::read(&path).map_err(|e| os(&path, e))?;
            if let Some(e) = listed {
                let sum = format!("{:016x}", io::checksum(&bytes));
                if e.bytes != bytes.len() as u64 || e.fnv64 != sum {
                    return Err(invalid(
                        &path,
                        format!(
                            "{} bytes with checksum {sum}, the manifest {} says {} bytes                              with checksum {}: the file was changed or damaged",
                            bytes.len(),
                            io::show(&pf_path),
                            e.bytes,
                            e.fnv64
                        ),
                    ));
                }
            }
            Ok(Some((path, bytes)))
        };
        let (ipath, ibytes) = read(INIT_FILE)?
            .ok_or_else(|| invalid(&folder.join(INIT_FILE), "missing: every project has one"))?;
        let init: InitResult = io::parse_json(&ipath, &ibytes)?;
        init.validate().map_err(|e| invalid(&ipath, e))?;
        let decisions = match read(DECISIONS_FILE)? {
            Some((p, b)) => {
                let d = Decisions::from_json(&p, &b)?;
                if let Some(((a, b), _)) = d.iter().find(|((_, b), _)| *b >= init.planes.len()) {
                    return Err(invalid(
                        &p,
                        format!(
                            "a decision names planes [{a}, {b}]; the project has {} planes",
                            init.planes.len()
                        ),
                    ));
                }
                d
            }
            None => Decisions::new(),
        };
        let model = match read(MODEL_FILE)? {
            Some((p, b)) => {
                let m: StructuredModel = io::parse_json(&p, &b)?;
                m.validate().map_err(|e| invalid(&p, e))?;
                Some(m)
            }
            None => None,
        };
        let trained = match read(TRAINED_FILE)? {
            Some((p, b)) => {
                let t: TrainedPlanes = io::parse_json(&p, &b)?;
                crate::assemble::validate::check_planes(&init, &t.planes)
                    .map_err(|e| invalid(&p, e))?;
                Some(t)
            }
            None => None,
        };
        let checkpoint = match read(CHECKPOINT_FILE)? {
            Some((p, b)) => {
                crate::train::validate_checkpoint(&b, &p, init.planes.len())?;
                Some(Arc::new(b))
            }
            None => None,
        };
        let measurements = match read(MEASUREMENTS_FILE)? {
            Some((p, b)) => io::parse_json(&p, &b)?,
            None => Vec::new(),
        };
        Ok(Project {
            dataset: pf.dataset,
            init,
            decisions,
            model,
            trained,
            checkpoint,
            measurements,
        })
    }
}

fn os(path: &Path, source: std::io::Error) -> ProjectError {
    ProjectError::Io(IoError::Os {
        path: io::show(path),
        source,
    })
}

fn read_manifest(dir: &Path) -> Result<ProjectFile, ProjectError> {
    Ok(io::read_json(&dir.join(PROJECT_FILE))?)
}

/// Generation folders and staging folders of killed saves, by name.
fn existing_generations(dir: &Path) -> Result<Vec<String>, ProjectError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| os(dir, e))? {
        let name = e.map_err(|e| os(dir, e))?.file_name();
        let name = name.to_string_lossy();
        let staged = name.starts_with(".gen-") && name.ends_with(".tmp");
        if generation_number(&name).is_some() || staged {
            out.push(name.into_owned());
        }
    }
    Ok(out)
}

/// Temporary manifests (`.project.json.PID.tmp`) that killed saves left behind.
fn stale_manifest_temps(dir: &Path) -> Vec<String> {
    let prefix = format!(".{PROJECT_FILE}.");
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix) && n.ends_with(".tmp"))
        .collect()
}

/// The rename of a folder into `dir` is durable only once `dir`'s entry is.
fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::GlobalPlane;
    use glam::DVec3;

    fn project(planes: usize) -> Project {
        Project {
            dataset: "demo".into(),
            init: InitResult {
                planes: (0..planes)
                    .map(|id| GlobalPlane {
                        id,
                        plane: Plane::new(DVec3::Z, id as f64),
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
                    .map(|i| Plane {
                        normal: DVec3::new(0.0, 0.6, 0.8),
                        d: -(i as f64),
                    })
                    .collect(),
            }),
            measurements: Vec::new(),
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

    fn generation(dir: &Path) -> PathBuf {
        dir.join(read_manifest(dir).unwrap().generation.unwrap())
    }

    #[test]
    fn a_damaged_file_is_refused_by_name_and_a_resave_leaves_one_generation() {
        let dir = tempfile::tempdir().unwrap();
        let mut p = project(3);
        p.checkpoint = Some(Arc::new(b"TOPOGSCK\xff\xff".to_vec()));
        p.save(dir.path()).unwrap();
        // Listed in the manifest, so its own header error is what a load reports.
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("checkpoint.bin") && e.contains("header"), "{e}");
        let cp = generation(dir.path()).join(CHECKPOINT_FILE);
        assert_eq!(std::fs::read(&cp).unwrap(), b"TOPOGSCK\xff\xff");
        // A byte changed behind the manifest's back.
        p.checkpoint = None;
        p.save(dir.path()).unwrap();
        let init = generation(dir.path()).join(INIT_FILE);
        let mut bytes = std::fs::read(&init).unwrap();
        bytes[10] ^= 1;
        std::fs::write(&init, bytes).unwrap();
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("init.json") && e.contains("checksum"), "{e}");
        p.save(dir.path()).unwrap();
        let gens = existing_generations(dir.path()).unwrap();
        assert_eq!(gens.len(), 1, "{gens:?}");
        assert!(!generation(dir.path()).join(CHECKPOINT_FILE).exists());
        assert_eq!(Project::load(dir.path()).unwrap(), p);
    }

    #[test]
    fn a_save_removes_the_temporary_manifest_a_killed_save_left() {
        let dir = tempfile::tempdir().unwrap();
        let p = project(2);
        p.save(dir.path()).unwrap();
        let stale = dir.path().join(format!(".{PROJECT_FILE}.4242.tmp"));
        std::fs::write(&stale, b"{\"version\": 2, \"dat").unwrap();
        p.save(dir.path()).unwrap();
        assert!(!stale.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        assert_eq!(Project::load(dir.path()).unwrap(), p);
    }

    #[test]
    fn a_version_1_project_still_opens() {
        let dir = tempfile::tempdir().unwrap();
        let p = project(2);
        io::write_json_atomic(&dir.path().join(INIT_FILE), &p.init).unwrap();
        io::write_json_atomic(&dir.path().join(TRAINED_FILE), &p.trained).unwrap();
        let pf = serde_json::json!({"version": 1, "dataset": "demo", "written_by": "topogs 0.1.0"});
        io::write_json_atomic(&dir.path().join(PROJECT_FILE), &pf).unwrap();
        assert_eq!(Project::load(dir.path()).unwrap(), p);
        // Saving it again moves it into a generation and removes the loose files.
        p.save(dir.path()).unwrap();
        assert!(!dir.path().join(INIT_FILE).exists());
        assert_eq!(Project::load(dir.path()).unwrap(), p);
    }

    #[test]
    fn a_manifest_naming_a_path_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        project(1).save(dir.path()).unwrap();
        let mut m = read_manifest(dir.path()).unwrap();
        m.generation = Some("../elsewhere".into());
        io::write_json_atomic(&dir.path().join(PROJECT_FILE), &m).unwrap();
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("project.json") && e.contains("generation"),
            "{e}"
        );
    }

    #[test]
    fn trained_planes_of_another_project_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        project(3).save(dir.path()).unwrap();
        let mut other = project(2);
        other.init = project(3).init;
        other.save(dir.path()).unwrap();
        let e = Project::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("trained_planes.json") && e.contains("2 planes"),
            "{e}"
        );
    }
}
