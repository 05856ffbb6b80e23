//! The Optimize toolbar (Start / Pause / Step / Reset, the iterations setting, the run's
//! iteration, stage, speed and Gaussian count) and `TrainingRun`, the UI's record of a run:
//! its `RunState`, the trainer thread's handle, and what the toolbar and the loss plot
//! (`loss_plot`) show. It does not change the document: `TopoApp` carries out the
//! `OptimizeAction`s here and takes over the `RunUpdate`s that `TrainingRun::poll` hands it
//! (the viewport's Gaussians, the document's current planes and statistics, checkpoints).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use super::training::{
    PreparedSnapshot, RunSetup, SharingPolicy, ThreadEnded, TrainerCommand, TrainerEvent,
    TrainerThread,
};
use super::{TopoApp, UiAction};
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::scene::Dataset;
use crate::train::{Losses, TrainConfig};

/// What the Optimize toolbar asks for.
#[derive(Clone, Debug, PartialEq)]
pub enum OptimizeAction {
    Start,
    Pause,
    /// One iteration.
    Step,
    /// Back to iteration 0: the document's own planes and Gaussians, the trainer rebuilt.
    Reset,
    SetIterations(u32),
    /// Learn per-view pose corrections in training (`TrainConfig::pose_refine`; CPU backend).
    SetPoseRefine(bool),
    /// What L_topo and Assemble read and how duplicates merge (`pipeline::Structure`).
    SetStructure(Box<crate::pipeline::Structure>),
    /// Share of the time training takes while the view moves (`training::Interaction`).
    SetTrainShare(f32),
}

/// Where a run is, as the toolbar shows it. One value instead of flags, so that states that
/// cannot coexist (finished and running, failed and building) cannot be represented.
#[derive(Clone, Debug, PartialEq)]
pub enum RunState {
    /// Nothing has run since the document opened or the last Reset.
    Idle,
    /// A trainer is being built (first Start or Step, after Reset, or from a project's
    /// checkpoint); `then_run`: a Start or Step waits for it.
    Building { then_run: bool },
    /// Asked to run (Start, or one Step) and not yet reported stopped.
    Running,
    /// Stopped before the end of the schedule.
    Paused,
    /// The schedule ran to its end.
    Finished,
    /// Building the trainer or a step failed, or the thread died; the message is also the
    /// status bar's error.
    Failed(String),
}

impl RunState {
    pub fn is_running(&self) -> bool {
        matches!(
            self,
            RunState::Running | RunState::Building { then_run: true }
        )
    }

    pub fn is_building(&self) -> bool {
        matches!(self, RunState::Building { .. })
    }
}

/// The UI's record of a run: its state, the trainer thread's handle, and what the toolbar
/// and the loss plot show.
pub struct TrainingRun {
    thread: Option<TrainerThread>,
    /// Run number the UI expects (events of earlier runs, i.e. before a Reset, are dropped).
    run: u64,
    pub state: RunState,
    /// Iterations of the next run; editable until the run starts.
    pub iters: u32,
    /// The configuration of the built trainer (None before one is built): its schedule
    /// length, and the loss weights the plot applies.
    pub built: Option<TrainConfig>,
    pub iteration: u32,
    pub stage: u8,
    pub gaussians: Option<usize>,
    /// The built trainer's backend, "cpu" or "gpu" (`TrainConfig::device`).
    pub backend: Option<&'static str>,
    /// (iteration, losses) of every step of this run, for the curves.
    pub history: Vec<(u32, Losses)>,
    step_times: VecDeque<Instant>,
    /// Iteration of the last snapshot shown (None: the document's own state).
    pub shown: Option<u32>,
    /// How the next trainer thread shares the device with the UI.
    pub policy: SharingPolicy,
    /// Where the next trainer runs (auto: the CPU backend on a CPU adapter).
    pub device: crate::train::Device,
    /// Pose refinement for the next trainer (a setting of the Optimize panel).
    pub pose_refine: bool,
    /// The structure settings the trainer thread is asked to use.
    pub structure: crate::pipeline::Structure,
    /// The structure settings the trainer thread reported using (None before it did).
    pub applied_structure: Option<crate::pipeline::Structure>,
}

impl Default for TrainingRun {
    fn default() -> Self {
        TrainingRun {
            thread: None,
            run: 0,
            state: RunState::Idle,
            iters: TrainConfig::default().iters,
            built: None,
            iteration: 0,
            stage: 1,
            gaussians: None,
            backend: None,
            history: Vec::new(),
            step_times: VecDeque::new(),
            shown: None,
            policy: SharingPolicy::default(),
            device: crate::train::Device::Auto,
            pose_refine: false,
            structure: Default::default(),
            applied_structure: None,
        }
    }
}

/// What the app must take over after a poll.
pub enum RunUpdate {
    Snapshot(Box<PreparedSnapshot>),
    /// The trainer's state for a project save that waits for it.
    Checkpoint(Result<Arc<Vec<u8>>, String>),
    /// The structure re-observed from the trained model, for the assembly that waits for it.
    Observed(Result<Box<crate::observe::Reobserved>, String>),
    Error(String),
}

impl TrainingRun {
    pub fn has_thread(&self) -> bool {
        self.thread.is_some()
    }

    /// Whether the trainer thread has sent something the UI has not taken yet.
    pub fn pending(&self) -> bool {
        self.thread.as_ref().is_some_and(|w| w.pending())
    }

    /// Whether the iterations setting may still change (nothing has run since the last Reset,
    /// and no trainer is being built for the current setting).
    pub fn can_set_iters(&self) -> bool {
        self.iteration == 0 && !self.state.is_running() && !self.state.is_building()
    }

    /// Nothing in flight: not building, not running.
    pub fn is_idle(&self) -> bool {
        !self.state.is_building() && !self.state.is_running()
    }

    /// The schedule length of the built trainer (0 before one is built).
    pub fn total(&self) -> u32 {
        self.built.as_ref().map_or(0, |c| c.iters)
    }

    pub fn config(&self) -> TrainConfig {
        TrainConfig {
            iters: self.iters.max(1),
            device: self.device,
            pose_refine: self.pose_refine,
            ..Default::default()
        }
    }

    /// Whether the built trainer was made for other settings than the panel's now.
    fn built_for_other(&self, config: &TrainConfig) -> bool {
        self.built
            .as_ref()
            .is_some_and(|b| b.iters != config.iters || b.pose_refine != config.pose_refine)
    }

    /// Starts the thread (building a trainer, or resuming one from a project's checkpoint)
    /// unless one exists; a trainer built for another length that has not run yet is rebuilt.
    pub fn ensure_thread(
        &mut self,
        ctx: &GpuContext,
        dataset: &Arc<Dataset>,
        init: &Arc<InitResult>,
        repaint: Option<egui::Context>,
        resume: Option<Arc<Vec<u8>>>,
    ) {
        let config = self.config();
        let building = self.state.is_building();
        match &self.thread {
            None => {
                self.thread = Some(TrainerThread::spawn(
                    ctx.clone(),
                    dataset.clone(),
                    init.clone(),
                    RunSetup {
                        config,
                        resume,
                        structure: self.structure.clone(),
                    },
                    self.policy.clone(),
                    repaint,
                ));
                self.state = RunState::Building { then_run: false };
            }
            Some(w) if self.iteration == 0 && !building && self.built_for_other(&config) => {
                self.run += 1;
                w.send(TrainerCommand::Reset(Box::new(config)));
                self.state = RunState::Building { then_run: false };
            }
            Some(_) => {}
        }
    }

    pub fn send(&mut self, c: TrainerCommand) {
        let Some(w) = &self.thread else { return };
        match &c {
            TrainerCommand::Start | TrainerCommand::Step => match self.state {
                RunState::Building { .. } => self.state = RunState::Building { then_run: true },
                // The thread answers a finished schedule with Paused at once.
                RunState::Finished => {}
                _ => self.state = RunState::Running,
            },
            TrainerCommand::Reset(_) => {
                self.run += 1;
                self.state = RunState::Building { then_run: false };
                self.iteration = 0;
                self.stage = 1;
                self.gaussians = None;
                self.history.clear();
                self.step_times.clear();
                self.shown = None;
            }
            TrainerCommand::Pause
            | TrainerCommand::Stop
            | TrainerCommand::Checkpoint
            | TrainerCommand::Observe(_)
            | TrainerCommand::SetStructure(_) => {}
        }
        w.send(c);
    }

    /// Ends the run of the previous document without waiting for it.
    pub fn discard(&mut self) {
        if let Some(w) = self.thread.take() {
            w.detach();
        }
        *self = TrainingRun {
            iters: self.iters,
            policy: self.policy.clone(),
            device: self.device,
            pose_refine: self.pose_refine,
            structure: self.structure.clone(),
            ..Default::default()
        };
    }

    /// Iterations per second over the last steps (None before two steps).
    pub fn iterations_per_second(&self) -> Option<f64> {
        let (a, b) = (self.step_times.front()?, self.step_times.back()?);
        let dt = b.duration_since(*a).as_secs_f64();
        (self.step_times.len() > 1 && dt > 0.0).then(|| (self.step_times.len() - 1) as f64 / dt)
    }

    /// Takes every event that has arrived; returns what the app must take over.
    pub fn poll(&mut self) -> Vec<RunUpdate> {
        let mut out = Vec::new();
        loop {
            let received = match &self.thread {
                None => break,
                Some(w) => w.try_recv(),
            };
            let (run, e) = match received {
                Ok(Some(e)) => e,
                Ok(None) => break,
                Err(ThreadEnded) => {
                    let e = "the trainer thread ended unexpectedly".to_string();
                    self.thread = None;
                    self.state = RunState::Failed(e.clone());
                    out.push(RunUpdate::Error(e));
                    break;
                }
            };
            if run < self.run {
                continue;
            }
            match e {
                TrainerEvent::Ready {
                    config,
                    gaussians,
                    iteration,
                    backend,
                } => {
                    let iters = config.iters;
                    self.backend = Some(backend);
                    self.built = Some(*config);
                    self.gaussians = Some(gaussians);
                    if iteration > 0 {
                        // Resumed: the run goes on with the checkpoint's schedule.
                        self.iters = iters;
                        self.iteration = iteration;
                    }
                    self.state = match self.state {
                        RunState::Building { then_run: true } => RunState::Running,
                        _ if iteration >= iters => RunState::Finished,
                        _ if iteration > 0 => RunState::Paused,
                        _ => RunState::Idle,
                    };
                }
                TrainerEvent::Checkpoint(bytes) => out.push(RunUpdate::Checkpoint(bytes)),
                TrainerEvent::Observed(r) => out.push(RunUpdate::Observed(r)),
                TrainerEvent::Step { stats, finished_at } => {
                    self.iteration = stats.iteration + 1;
                    self.stage = stats.stage;
                    self.gaussians = Some(stats.gaussians);
                    self.history.push((stats.iteration, stats.losses));
                    self.step_times.push_back(finished_at);
                    while self.step_times.len() > 20 {
                        self.step_times.pop_front();
                    }
                }
                TrainerEvent::Structure(s) => self.applied_structure = Some(*s),
                TrainerEvent::Snapshot(s) => {
                    self.shown = Some(s.iteration);
                    out.push(RunUpdate::Snapshot(s));
                }
                TrainerEvent::Paused { iteration, done } => {
                    self.iteration = iteration;
                    // A failure stays on screen until the user does something else.
                    if !matches!(self.state, RunState::Failed(_)) {
                        self.state = if done {
                            RunState::Finished
                        } else {
                            RunState::Paused
                        };
                    }
                }
                TrainerEvent::Error(e) => {
                    self.state = RunState::Failed(e.clone());
                    out.push(RunUpdate::Error(e));
                }
            }
        }
        out
    }
}

impl TopoApp {
    pub(super) fn apply_optimize(&mut self, a: OptimizeAction) {
        let Some(doc) = &self.doc else { return };
        match a {
            OptimizeAction::SetIterations(n) => {
                if self.training.can_set_iters() {
                    self.training.iters = n.max(1);
                }
            }
            OptimizeAction::SetPoseRefine(on) => {
                // Like the length, a setting of the trainer to build: fixed once it ran.
                if self.training.can_set_iters() {
                    self.training.pose_refine = on;
                }
            }
            OptimizeAction::SetStructure(s) => {
                self.training.structure = (*s).clone();
                self.training.send(TrainerCommand::SetStructure(s));
            }
            OptimizeAction::SetTrainShare(share) => {
                self.training.policy.interaction.set_share(share);
            }
            OptimizeAction::Start | OptimizeAction::Step => {
                let Some(gpu) = &self.gpu else {
                    self.error = Some("training needs the wgpu renderer's device".into());
                    return;
                };
                self.training.ensure_thread(
                    gpu,
                    &doc.dataset,
                    &doc.init,
                    self.repaint.clone(),
                    doc.resume.clone(),
                );
                self.training.send(if a == OptimizeAction::Start {
                    TrainerCommand::Start
                } else {
                    TrainerCommand::Step
                });
            }
            OptimizeAction::Pause => self.training.send(TrainerCommand::Pause),
            OptimizeAction::Reset => {
                let config = self.training.config();
                self.training.send(TrainerCommand::Reset(Box::new(config)));
                if let Some(d) = &mut self.doc {
                    d.set_trained(None);
                }
                self.scene = self.base_scene.clone();
            }
        }
    }

    /// Takes over what the trainer thread sent since the last frame.
    pub(super) fn poll_training(&mut self) {
        for p in self.training.poll() {
            match p {
                RunUpdate::Snapshot(s) => {
                    let s = *s;
                    self.generation += 1;
                    let mut scene = s.scene;
                    scene.generation = self.generation;
                    self.scene = Some(Arc::new(scene));
                    if let Some(d) = &mut self.doc {
                        d.set_trained(Some(s.trained));
                    }
                }
                RunUpdate::Observed(r) => {
                    let pending = std::mem::take(&mut self.assembly_waits);
                    match r {
                        Ok(r) => {
                            if let Some(d) = &mut self.doc {
                                d.observed = Some(*r);
                            }
                            if pending {
                                self.start_assembly();
                            }
                        }
                        Err(e) => {
                            self.error = Some(format!("re-observing the trained model: {e}"));
                        }
                    }
                }
                RunUpdate::Checkpoint(bytes) => match bytes {
                    Ok(b) => self.finish_save(Some(b)),
                    Err(e) => {
                        let dir = self.pending_save.take().unwrap_or_default();
                        self.error = Some(format!(
                            "could not save the project into {}: {e}",
                            dir.display()
                        ));
                    }
                },
                RunUpdate::Error(e) => {
                    self.error = Some(e);
                    // A thread that ended cannot answer an Assemble: assemble what the UI has.
                    if !self.training.has_thread() && std::mem::take(&mut self.assembly_waits) {
                        self.start_assembly();
                    }
                    // A thread that ended cannot answer a save; save what the UI has.
                    if !self.training.has_thread() && self.pending_save.is_some() {
                        self.finish_save(None);
                    }
                }
            }
        }
    }
}

pub fn toolbar(
    ui: &mut egui::Ui,
    t: &TrainingRun,
    has_doc: bool,
    view: &super::ViewState,
    actions: &mut Vec<UiAction>,
) {
    let show_timings = view.show_timings;
    ui.horizontal(|ui| {
        ui.strong("Optimize");
        if ui
            .selectable_label(view.optimize_settings, "Settings")
            .on_hover_text(
                "Pose refinement, what L_topo and Assemble read, merging tolerances, and how                  training shares the machine with the viewport",
            )
            .clicked()
        {
            actions.push(UiAction::ShowOptimizeSettings(!view.optimize_settings));
        }
        let can_run = has_doc && !t.state.is_running() && t.state != RunState::Finished;
        if ui
            .add_enabled(can_run, egui::Button::new("Start"))
            .on_hover_text("Run the joint optimization on its own thread")
            .clicked()
        {
            actions.push(UiAction::Optimize(OptimizeAction::Start));
        }
        if ui
            .add_enabled(t.state.is_running(), egui::Button::new("Pause"))
            .clicked()
        {
            actions.push(UiAction::Optimize(OptimizeAction::Pause));
        }
        if ui
            .add_enabled(can_run, egui::Button::new("Step"))
            .on_hover_text("One iteration")
            .clicked()
        {
            actions.push(UiAction::Optimize(OptimizeAction::Step));
        }
        if ui
            .add_enabled(
                t.has_thread() && (t.iteration > 0 || t.state.is_running()),
                egui::Button::new("Reset"),
            )
            .on_hover_text("Back to the initialization's planes and Gaussians")
            .clicked()
        {
            actions.push(UiAction::Optimize(OptimizeAction::Reset));
        }
        ui.separator();
        let label = ui.label("iterations");
        let mut n = t.iters;
        let r = ui
            .add_enabled(
                t.can_set_iters(),
                egui::DragValue::new(&mut n).range(1..=100_000).speed(10),
            )
            .labelled_by(label.id)
            .on_hover_text("Length of the run; every schedule count follows it");
        if r.changed() && n != t.iters {
            actions.push(UiAction::Optimize(OptimizeAction::SetIterations(n)));
        }
        ui.separator();
        let total = if t.total() > 0 { t.total() } else { t.iters };
        ui.label(format!("iteration {} / {total}", t.iteration));
        ui.separator();
        let stage2 = t.config().stage2_start();
        ui.label(if t.stage == 2 {
            "stage 2 (topo on)".to_string()
        } else {
            format!("stage 1 (topo from {stage2})")
        });
        if show_timings {
            if let Some(r) = t.iterations_per_second() {
                ui.separator();
                ui.label(format!("{r:.2} it/s"));
            }
        }
        if let Some(b) = t.backend {
            ui.separator();
            ui.label(format!("on {b}")).on_hover_text(
                "Where training runs: cpu is the native CPU rasterizer (chosen where the only \
                 adapter is a CPU one), gpu the wgpu kernels",
            );
        }
        if let Some(g) = t.gaussians {
            ui.separator();
            ui.label(format!("{g} Gaussians"));
        }
        match &t.state {
            RunState::Building { .. } => {
                ui.separator();
                ui.spinner();
                ui.label("building the trainer");
            }
            // Not a spinner: that repaints every frame, and on a shared device each frame
            // queues behind the trainer's GPU work, which would keep the UI thread waiting
            // instead of free for input. The trainer wakes the UI after every step.
            RunState::Running => {
                ui.separator();
                ui.label("running");
            }
            RunState::Finished => {
                ui.separator();
                ui.label("done");
            }
            RunState::Failed(_) => {
                ui.separator();
                ui.colored_label(egui::Color32::from_rgb(255, 110, 110), "failed");
            }
            RunState::Idle | RunState::Paused => {}
        }
    });
}
