//! Work that takes longer than a frame and is not training: opening a dataset or project
//! (loading, initialization, the anchored Gaussians for the viewport) and assembling the
//! model, each on its own thread that sends its result back over a channel; and saving a
//! project or exporting a model or the Gaussians, also on a thread of its own (`Writing`), so
//! that tens of megabytes never freeze the window: the status bar shows its progress, and
//! its error, if any. A failed load reports its error and the previous document stays open.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::Arc;

use super::document::{Command, Document};
use super::splat_view::SplatScene;
use super::viewport::OrbitCamera;
use super::{TopoApp, ViewState};
use crate::init::{self, InitParams};
use crate::scene::Dataset;

pub(super) struct Loaded {
    doc: Document,
    scene: SplatScene,
    /// The world's up for the viewport's orbit (`orbit::world_up`).
    up: glam::DVec3,
}

pub(super) enum JobResult {
    Loaded(Result<Box<Loaded>, String>),
    Assembled(Result<Box<crate::assemble::Assembly>, String>),
}

/// Work that takes longer than a frame, running on its own thread.
pub(super) struct Job {
    pub what: String,
    rx: Receiver<JobResult>,
    pub started: std::time::Instant,
}

/// A save or export on its own thread: what it is, its progress (parts written of parts),
/// and its result when done.
pub(super) struct Writing {
    pub what: String,
    /// The status bar's line once it succeeded: what was written where.
    pub succeeded: String,
    done: Arc<AtomicUsize>,
    total: Arc<AtomicUsize>,
    rx: Receiver<Result<(), String>>,
    pub started: std::time::Instant,
}

impl Writing {
    /// "what (k of n)" for the status bar.
    pub fn label(&self) -> String {
        let (k, n) = (
            self.done.load(Ordering::Relaxed),
            self.total.load(Ordering::Relaxed),
        );
        if n > 0 {
            format!("{} ({k} of {n} files)", self.what)
        } else {
            self.what.clone()
        }
    }
}

/// The Gaussians the viewport shows for a document before training: one flat splat per
/// pixel-grid sample of every planar region, and the same coloured by plane.
/// The pairs the user accepted, which re-observation keeps whatever the renders show.
fn accepted_pairs(doc: &Document) -> Vec<[usize; 2]> {
    doc.decisions
        .iter()
        .filter(|(_, d)| *d == crate::assemble::Decision::Accept)
        .map(|((a, b), _)| [a.min(b), a.max(b)])
        .collect()
}

fn scene_for(doc: &Document, generation: u64) -> SplatScene {
    let anchored = crate::train::anchored_gaussians(&doc.dataset, &doc.init, &Default::default());
    SplatScene::new(anchored.gaussians, &anchored.plane_ids, generation)
}

/// Opens a saved project (a folder with project.json) or a dataset, which is initialized.
fn load(arg: String, generation: u64) -> Result<Loaded, String> {
    let path = std::path::Path::new(&arg);
    let doc = if crate::project::is_project(path) {
        let p = crate::project::Project::load(path).map_err(|e| e.to_string())?;
        let dataset = Dataset::open(&p.dataset).map_err(|e| e.to_string())?;
        // The dataset may have changed since the save: everything after this indexes the
        // dataset's views by the initialization's.
        let cameras: Vec<crate::scene::Camera> = dataset.views.iter().map(|v| v.camera).collect();
        if p.init.views.len() != cameras.len() {
            return Err(format!(
                "{arg}: the project's initialization has {} views, its dataset {} now has {}",
                p.init.views.len(),
                p.dataset,
                cameras.len()
            ));
        }
        crate::assemble::validate::check_cameras(&p.init, &cameras).map_err(|e| {
            format!(
                "{arg}: the project does not match its dataset {}: {e}",
                p.dataset
            )
        })?;
        let mut doc = Document::new(dataset, p.init);
        doc.decisions = p.decisions;
        doc.model = p.model;
        doc.measurements = p.measurements;
        // The table and Assemble use these planes; the per-adjacency statistics are
        // recomputed from them until a new run reports its own.
        doc.set_trained(p.trained.map(|t| super::document::OptimizerOutput {
            iteration: t.iteration,
            planes: t.planes,
            adjacencies: Default::default(),
        }));
        doc.resume = p.checkpoint;
        doc.source = arg.clone();
        doc
    } else {
        let dataset = Dataset::open(&arg).map_err(|e| e.to_string())?;
        let init =
            init::run(&dataset, &InitParams::default(), &|_| {}).map_err(|e| e.to_string())?;
        let mut doc = Document::new(dataset, init);
        doc.source = if arg == "demo" || !path.exists() {
            arg.clone()
        } else {
            absolute(path)
        };
        doc
    };
    let scene = scene_for(&doc, generation);
    let up = super::orbit::world_up(&doc.dataset, &doc.init);
    Ok(Loaded { doc, scene, up })
}

fn absolute(p: &std::path::Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
}

impl TopoApp {
    pub(super) fn open(&mut self, arg: String) {
        let (tx, rx) = mpsc::channel();
        self.generation += 1;
        let generation = self.generation;
        let what = arg.clone();
        std::thread::spawn(move || {
            let _ = tx.send(JobResult::Loaded(load(arg, generation).map(Box::new)));
        });
        self.loading = Some(Job {
            what: format!("Loading and initializing {what}"),
            rx,
            started: std::time::Instant::now(),
        });
    }

    /// Assemble: after training, from the structure re-observed from the trained model (the
    /// trainer thread renders it, `TrainerCommand::Observe`, and the assembly starts when it
    /// arrives), else from initialization's.
    pub(super) fn assemble(&mut self) {
        let trained = self.doc.as_ref().is_some_and(|d| d.trained.is_some());
        if self.training.structure.observe == crate::observe::Observe::Init {
            // The Optimize settings ask for initialization's structure with the current
            // planes, as `reconstruct --observe init` assembles.
            if let Some(d) = &mut self.doc {
                d.observed = None;
            }
            self.start_assembly();
        } else if trained && self.training.has_thread() {
            if !self.assembly_waits {
                self.assembly_waits = true;
                let keep = self.doc.as_ref().map(accepted_pairs).unwrap_or_default();
                self.training
                    .send(super::training::TrainerCommand::Observe(keep));
            }
        } else {
            self.start_assembly();
        }
    }

    pub(super) fn start_assembly(&mut self) {
        let Some(doc) = &self.doc else { return };
        if self.loading.is_some() {
            return;
        }
        let (init, planes) = match (&doc.observed, &doc.trained) {
            (Some(r), Some(_)) => (std::sync::Arc::new(r.init.clone()), r.planes.clone()),
            _ => (doc.init.clone(), super::current_planes(doc)),
        };
        let cameras: Vec<crate::scene::Camera> =
            doc.dataset.views.iter().map(|v| v.camera).collect();
        let decisions = doc.decisions.clone();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let r = crate::assemble::assemble(
                &planes,
                &init,
                &cameras,
                &decisions,
                &Default::default(),
            );
            let _ = tx.send(JobResult::Assembled(
                r.map(Box::new).map_err(|e| e.to_string()),
            ));
        });
        self.loading = Some(Job {
            what: "Assembling".into(),
            rx,
            started: std::time::Instant::now(),
        });
    }

    /// Saves the document into a project folder. When the trainer has run, its checkpoint
    /// is asked for first and the save finishes when it arrives (`finish_save`), after the
    /// step in flight.
    pub(super) fn save_project(&mut self, dir: &std::path::Path) {
        if self.doc.is_none() {
            self.error = Some("nothing to save: open a dataset first".into());
            return;
        }
        self.pending_save = Some(dir.to_path_buf());
        // A trainer being built may be resuming the document's checkpoint: ask it too.
        let t = &self.training;
        if t.has_thread() && (t.iteration > 0 || t.state.is_building()) {
            self.training
                .send(super::training::TrainerCommand::Checkpoint);
        } else {
            // No trainer ran (no GPU to run one): the checkpoint it opened with, if any. A
            // trainer at iteration 0 (after Reset) leaves none.
            let keep = if self.training.has_thread() {
                None
            } else {
                self.doc.as_ref().and_then(|d| d.resume.clone())
            };
            self.finish_save(keep);
        }
    }

    /// Writes the pending project save, with the trainer's checkpoint when there is one.
    pub(super) fn finish_save(&mut self, checkpoint: Option<Arc<Vec<u8>>>) {
        let Some(dir) = self.pending_save.take() else {
            return;
        };
        let Some(doc) = &self.doc else { return };
        let p = crate::project::Project {
            dataset: doc.source.clone(),
            init: (*doc.init).clone(),
            decisions: doc.decisions.clone(),
            model: doc.model.clone(),
            trained: doc.trained.as_ref().map(|t| crate::project::TrainedPlanes {
                iteration: t.iteration,
                planes: t.planes.clone(),
            }),
            checkpoint,
            measurements: doc.measurements.clone(),
        };
        let what = format!("Saving the project into {}", dir.display());
        let succeeded = format!("Saved the project into {}", dir.display());
        self.write_in_background(what, succeeded, move |progress| {
            p.save_with_progress(&dir, progress)
                .map_err(|e| format!("could not save the project into {}: {e}", dir.display()))
        });
    }

    /// Runs `work` on its own thread; `work` reports (parts done, parts) as it goes. One write
    /// at a time: a second is refused with a message rather than racing the first.
    fn write_in_background(
        &mut self,
        what: String,
        succeeded: String,
        work: impl FnOnce(crate::project::SaveProgress) -> Result<(), String> + Send + 'static,
    ) {
        if let Some(w) = &self.writing {
            self.error = Some(format!(
                "{} is still running; try again when it ends",
                w.what
            ));
            return;
        }
        let (tx, rx) = mpsc::channel();
        let done = Arc::new(AtomicUsize::new(0));
        let total = Arc::new(AtomicUsize::new(0));
        let (d, t) = (done.clone(), total.clone());
        let repaint = self.repaint.clone();
        std::thread::spawn(move || {
            let progress = move |k: usize, n: usize| {
                d.store(k, Ordering::Relaxed);
                t.store(n, Ordering::Relaxed);
            };
            let _ = tx.send(work(&progress));
            if let Some(ctx) = repaint {
                ctx.request_repaint();
            }
        });
        self.notice = None;
        self.writing = Some(Writing {
            what,
            succeeded,
            done,
            total,
            rx,
            started: std::time::Instant::now(),
        });
    }

    pub(super) fn export_model(&mut self, dir: std::path::PathBuf) {
        let Some(m) = self.doc.as_ref().and_then(|d| d.model.clone()) else {
            self.error = Some("no model to export yet: Assemble first".into());
            return;
        };
        let measurements = self
            .doc
            .as_ref()
            .map(|d| d.measurements.clone())
            .unwrap_or_default();
        let what = format!("Exporting the model into {}", dir.display());
        let succeeded = format!(
            "Exported model.json, model.glb, model.obj{} into {}",
            if measurements.is_empty() {
                ""
            } else {
                ", measurements.csv"
            },
            dir.display()
        );
        self.write_in_background(what, succeeded, move |_| {
            crate::io::create_dir_all(&dir)
                .map_err(|e| e.to_string())
                .and_then(|_| crate::export::export_all(&m, &dir).map_err(|e| e.to_string()))
                .and_then(|_| {
                    if measurements.is_empty() {
                        return Ok(());
                    }
                    let csv = crate::model::measure::to_csv(&measurements);
                    crate::io::write_atomic(&dir.join("measurements.csv"), csv.as_bytes())
                        .map_err(|e| e.to_string())
                })
                .map_err(|e| format!("could not export the model into {}: {e}", dir.display()))
        });
    }

    pub(super) fn export_ply(&mut self, path: std::path::PathBuf) {
        let Some(s) = self.scene.clone() else {
            self.error = Some("no Gaussians to export yet".into());
            return;
        };
        let what = format!("Exporting the Gaussians to {}", path.display());
        let succeeded = format!(
            "Exported {} Gaussians to {}",
            s.gaussians.len(),
            path.display()
        );
        self.write_in_background(what, succeeded, move |_| {
            crate::splat::ply::write_ply(&path, &s.gaussians, &[("plane_id", &s.plane_ids)])
                .map_err(|e| format!("could not export the Gaussians to {}: {e}", path.display()))
        });
    }

    pub(super) fn poll_writing(&mut self) {
        let Some(w) = &self.writing else { return };
        match w.rx.try_recv() {
            Ok(Ok(())) => {
                self.error = None;
                self.notice = Some(w.succeeded.clone());
                self.writing = None;
            }
            Ok(Err(e)) => {
                self.error = Some(e);
                self.writing = None;
            }
            Err(mpsc::TryRecvError::Empty) => {}
            Err(mpsc::TryRecvError::Disconnected) => {
                self.error = Some(format!("{} stopped unexpectedly", w.what));
                self.writing = None;
            }
        }
    }

    pub(super) fn poll_loading(&mut self) {
        let Some(l) = &self.loading else { return };
        match l.rx.try_recv() {
            Ok(JobResult::Assembled(Ok(a))) => {
                let gaps = a.gaps.len();
                let inferred = a.closings.iter().filter(|c| c.closed()).count();
                self.assembly_note = Some(format!(
                    "{gaps} gaps left, {inferred} corners inferred (see Gaps)"
                ));
                self.assembly_report = super::gaps_panel::AssemblyReport {
                    gaps: a.gaps.clone(),
                    closings: a.closings.clone(),
                };
                if let Some(d) = &mut self.doc {
                    d.apply(Command::SetModel(Some(Box::new(a.model))));
                }
                self.error = None;
                self.loading = None;
            }
            Ok(JobResult::Assembled(Err(e))) => {
                self.error = Some(format!("assembly failed: {e}"));
                self.loading = None;
            }
            Ok(JobResult::Loaded(Ok(loaded))) => {
                let loaded = *loaded;
                let (lo, hi) = loaded.doc.dataset.bounds();
                self.view = ViewState {
                    orbit: OrbitCamera::framing_up(lo, hi, loaded.up),
                    show_timings: self.view.show_timings,
                    max_render_pixels: self.view.max_render_pixels,
                    render_budget: self.view.render_budget,
                    optimize_settings: self.view.optimize_settings,
                    up: loaded.up,
                    interaction: self.view.interaction.clone(),
                    ..ViewState::default()
                };
                // A world that is not z-up is a capture in its first camera's frame, taken
                // from inside the room; its bounds reach through windows and into far sensor
                // noise, so the view from outside them shows the backs of walls. Start where
                // the first camera stood instead, which is also what the inspector shows.
                if loaded.up != glam::DVec3::Z {
                    if let Some(v) = loaded.doc.dataset.views.first() {
                        self.view.orbit.snap_to(&v.camera);
                    }
                    // The same picture, but turning and zooming about the room's middle.
                    if let Some((centre, _, _)) = super::orbit::seen_extent(&loaded.doc.dataset) {
                        self.view.orbit.pivot_at_depth_of(centre);
                    }
                }
                // From outside the room, its near walls and ceiling would hide the interior.
                let eye = self.view.orbit.camera(16, 16).center();
                self.view.dollhouse = super::dollhouse::outside_room(&loaded.doc, eye);
                // The new document's run starts from scratch (or from the project's
                // checkpoint); the old one ends on its own.
                self.training.discard();
                self.pending_save = None;
                if let (Some(gpu), Some(resume)) = (&self.gpu, &loaded.doc.resume) {
                    self.training.ensure_thread(
                        gpu,
                        &loaded.doc.dataset,
                        &loaded.doc.init,
                        self.repaint.clone(),
                        Some(resume.clone()),
                    );
                }
                self.doc = Some(loaded.doc);
                let scene = Arc::new(loaded.scene);
                self.base_scene = Some(scene.clone());
                self.scene = Some(scene);
                self.error = None;
                self.loading = None;
            }
            // A failed load keeps the previous scene open and says why.
            Ok(JobResult::Loaded(Err(e))) => {
                self.error = Some(format!(
                    "could not open {}: {e}",
                    l.what.trim_start_matches("Loading and initializing ")
                ));
                self.loading = None;
            }
            Err(mpsc::TryRecvError::Empty) => {}
            Err(mpsc::TryRecvError::Disconnected) => {
                self.error = Some(format!("loading {} stopped unexpectedly", l.what));
                self.loading = None;
            }
        }
    }
}
