//! The Optimize panel: Start / Pause / Step / Reset, the iterations setting, the run's
//! iteration, stage, speed and Gaussian count, and the loss curves (egui_plot, log10 y axis).
//! `Training` is the UI side of a run: the trainer thread's handle and what the panel shows;
//! it does not change the document. `TopoApp` carries out the training actions here and takes
//! over what `Training::poll` hands it (the viewport's Gaussians, the document's current
//! planes and statistics).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use egui::Color32;
use egui_plot::{Corner, HoverPosition, Legend, Line, Plot, PlotPoints};

use super::training::{TrainCommand, TrainEvent, TrainSnapshot, TrainerWorker, WorkerPolicy};
use super::{TopoApp, UiAction};
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::scene::Dataset;
use crate::train::{Losses, TrainConfig};

/// What the Optimize panel asks for.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainAction {
    Start,
    Pause,
    /// One iteration.
    Step,
    /// Back to iteration 0: the document's own planes and Gaussians, the trainer rebuilt.
    Reset,
    SetIterations(u32),
}

/// The UI side of a run: the worker handle and what the Optimize panel shows.
pub struct Training {
    worker: Option<TrainerWorker>,
    /// Run number the UI expects (events of earlier runs, i.e. before a Reset, are dropped).
    run: u64,
    /// Iterations of the next run; editable until the run starts.
    pub iters: u32,
    /// The schedule length of the built trainer (0 before one is built).
    pub total: u32,
    pub iteration: u32,
    pub stage: u8,
    pub gaussians: Option<usize>,
    /// Asked to run and not yet reported paused.
    pub running: bool,
    /// A trainer is being built (first Start, or after Reset).
    pub building: bool,
    pub done: bool,
    /// (iteration, losses) of every step of this run, for the curves.
    pub history: Vec<(u32, Losses)>,
    step_times: VecDeque<Instant>,
    /// Iteration of the last snapshot shown (None: the document's own state).
    pub shown: Option<u32>,
    /// How the next trainer thread shares the device with the UI.
    pub policy: WorkerPolicy,
}

impl Default for Training {
    fn default() -> Self {
        Training {
            worker: None,
            run: 0,
            iters: TrainConfig::default().iters,
            total: 0,
            iteration: 0,
            stage: 1,
            gaussians: None,
            running: false,
            building: false,
            done: false,
            history: Vec::new(),
            step_times: VecDeque::new(),
            shown: None,
            policy: WorkerPolicy::default(),
        }
    }
}

/// What the app must do with the document after a poll.
pub enum Polled {
    Snapshot(Box<TrainSnapshot>),
    /// The trainer's state for a project save that waits for it.
    Checkpoint(Result<Arc<Vec<u8>>, String>),
    Error(String),
}

impl Training {
    pub fn has_worker(&self) -> bool {
        self.worker.is_some()
    }

    /// Whether the trainer thread has sent something the UI has not taken yet.
    pub fn pending(&self) -> bool {
        self.worker.as_ref().is_some_and(|w| w.pending())
    }

    /// Whether the iterations setting may still change (nothing has run since the last Reset,
    /// and no trainer is being built for the current setting).
    pub fn can_set_iters(&self) -> bool {
        self.iteration == 0 && !self.running && !self.building
    }

    /// Nothing in flight: not building, not running.
    pub fn is_idle(&self) -> bool {
        !self.building && !self.running
    }

    pub fn config(&self) -> TrainConfig {
        TrainConfig {
            iters: self.iters.max(1),
            ..Default::default()
        }
    }

    /// Starts the thread (building a trainer, or resuming one from a project's checkpoint)
    /// unless one exists; a trainer built for another length that has not run yet is rebuilt.
    pub fn ensure_worker(
        &mut self,
        ctx: &GpuContext,
        dataset: &Arc<Dataset>,
        init: &Arc<InitResult>,
        repaint: Option<egui::Context>,
        resume: Option<Arc<Vec<u8>>>,
    ) {
        let config = self.config();
        match &self.worker {
            None => {
                self.worker = Some(TrainerWorker::spawn(
                    ctx.clone(),
                    dataset.clone(),
                    init.clone(),
                    config,
                    self.policy,
                    repaint,
                    resume,
                ));
                self.building = true;
            }
            Some(w) if self.iteration == 0 && !self.building && self.total != config.iters => {
                self.run += 1;
                w.send(TrainCommand::Reset(Box::new(config)));
                self.building = true;
            }
            Some(_) => {}
        }
    }

    pub fn send(&mut self, c: TrainCommand) {
        let Some(w) = &self.worker else { return };
        match &c {
            TrainCommand::Start => self.running = !self.done,
            TrainCommand::Step => self.running = !self.done,
            TrainCommand::Reset(_) => {
                self.run += 1;
                self.building = true;
                self.running = false;
                self.done = false;
                self.iteration = 0;
                self.stage = 1;
                self.gaussians = None;
                self.history.clear();
                self.step_times.clear();
                self.shown = None;
            }
            TrainCommand::Pause | TrainCommand::Stop | TrainCommand::Checkpoint => {}
        }
        w.send(c);
    }

    /// Ends the run of the previous document without waiting for it.
    pub fn discard(&mut self) {
        if let Some(w) = self.worker.take() {
            w.detach();
        }
        *self = Training {
            iters: self.iters,
            policy: self.policy,
            ..Default::default()
        };
    }

    /// Iterations per second over the last steps (None before two steps).
    pub fn iterations_per_second(&self) -> Option<f64> {
        let (a, b) = (self.step_times.front()?, self.step_times.back()?);
        let dt = b.duration_since(*a).as_secs_f64();
        (self.step_times.len() > 1 && dt > 0.0).then(|| (self.step_times.len() - 1) as f64 / dt)
    }

    /// Takes every event that has arrived; returns what the document must take over.
    pub fn poll(&mut self) -> Vec<Polled> {
        let mut out = Vec::new();
        while let Some((run, e)) = self.worker.as_ref().and_then(|w| w.try_recv()) {
            if run < self.run {
                continue;
            }
            match e {
                TrainEvent::Ready {
                    iters,
                    gaussians,
                    iteration,
                } => {
                    self.total = iters;
                    self.gaussians = Some(gaussians);
                    self.building = false;
                    if iteration > 0 {
                        // Resumed: the run goes on with the checkpoint's schedule.
                        self.iters = iters;
                        self.iteration = iteration;
                        self.done = iteration >= iters;
                    }
                }
                TrainEvent::Checkpoint(bytes) => out.push(Polled::Checkpoint(bytes)),
                TrainEvent::Step { stats, finished_at } => {
                    self.iteration = stats.iteration + 1;
                    self.stage = stats.stage;
                    self.gaussians = Some(stats.gaussians);
                    self.history.push((stats.iteration, stats.losses));
                    self.step_times.push_back(finished_at);
                    while self.step_times.len() > 20 {
                        self.step_times.pop_front();
                    }
                }
                TrainEvent::Snapshot(s) => {
                    self.shown = Some(s.iteration);
                    out.push(Polled::Snapshot(s));
                }
                TrainEvent::Paused { iteration, done } => {
                    self.iteration = iteration;
                    self.done = done;
                    self.running = false;
                }
                TrainEvent::Error(e) => {
                    self.running = false;
                    self.building = false;
                    if run == u64::MAX {
                        self.worker = None;
                    }
                    out.push(Polled::Error(e));
                }
            }
        }
        out
    }
}

type Curve = (&'static str, Color32, fn(&Losses) -> f32);

/// The curves, each with a fixed colour so that they keep it when one is empty.
const CURVES: [Curve; 4] = [
    ("total", Color32::from_rgb(240, 240, 240), |l| l.total),
    ("rgb", Color32::from_rgb(240, 90, 90), |l| l.rgb),
    ("geo", Color32::from_rgb(90, 200, 110), |l| l.geo),
    ("topo", Color32::from_rgb(90, 160, 255), |l| l.topo),
];

pub fn toolbar(
    ui: &mut egui::Ui,
    t: &Training,
    has_doc: bool,
    show_timings: bool,
    actions: &mut Vec<UiAction>,
) {
    ui.horizontal(|ui| {
        ui.strong("Optimize");
        let can_run = has_doc && !t.running && !t.done;
        if ui
            .add_enabled(can_run, egui::Button::new("Start"))
            .on_hover_text("Run the joint optimization on its own thread")
            .clicked()
        {
            actions.push(UiAction::Train(TrainAction::Start));
        }
        if ui
            .add_enabled(t.running, egui::Button::new("Pause"))
            .clicked()
        {
            actions.push(UiAction::Train(TrainAction::Pause));
        }
        if ui
            .add_enabled(can_run, egui::Button::new("Step"))
            .on_hover_text("One iteration")
            .clicked()
        {
            actions.push(UiAction::Train(TrainAction::Step));
        }
        if ui
            .add_enabled(
                t.has_worker() && (t.iteration > 0 || t.running),
                egui::Button::new("Reset"),
            )
            .on_hover_text("Back to the initialization's planes and Gaussians")
            .clicked()
        {
            actions.push(UiAction::Train(TrainAction::Reset));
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
            actions.push(UiAction::Train(TrainAction::SetIterations(n)));
        }
        ui.separator();
        let total = if t.total > 0 { t.total } else { t.iters };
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
        if let Some(g) = t.gaussians {
            ui.separator();
            ui.label(format!("{g} Gaussians"));
        }
        if t.building {
            ui.separator();
            ui.spinner();
            ui.label("building the trainer");
        } else if t.running {
            // Not a spinner: that repaints every frame, and on a shared device each frame
            // queues behind the trainer's GPU work, which would keep the UI thread waiting
            // instead of free for input. The trainer wakes the UI after every step.
            ui.separator();
            ui.label("running");
        } else if t.done {
            ui.separator();
            ui.label("done");
        }
    });
}

/// log10 of the positive finite values (a log axis: the losses span decades, and L_topo is
/// zero in stage 1, which a log axis leaves out).
fn log_points(history: &[(u32, Losses)], f: fn(&Losses) -> f32) -> PlotPoints<'static> {
    history
        .iter()
        .filter_map(|(it, l)| {
            let v = f(l) as f64;
            (v.is_finite() && v > 0.0).then(|| [*it as f64, v.log10()])
        })
        .collect()
}

pub fn loss_plot(ui: &mut egui::Ui, t: &Training) {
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
            for (name, colour, f) in CURVES {
                plot.line(Line::new(name, log_points(&t.history, f)).color(colour));
            }
        });
}

impl TopoApp {
    pub(super) fn apply_train(&mut self, a: TrainAction) {
        let Some(doc) = &self.doc else { return };
        match a {
            TrainAction::SetIterations(n) => {
                if self.training.can_set_iters() {
                    self.training.iters = n.max(1);
                }
            }
            TrainAction::Start | TrainAction::Step => {
                let Some(gpu) = &self.gpu else {
                    self.error = Some("training needs the wgpu renderer's device".into());
                    return;
                };
                self.training.ensure_worker(
                    gpu,
                    &doc.dataset,
                    &doc.init,
                    self.repaint.clone(),
                    doc.resume.clone(),
                );
                self.training.send(if a == TrainAction::Start {
                    TrainCommand::Start
                } else {
                    TrainCommand::Step
                });
            }
            TrainAction::Pause => self.training.send(TrainCommand::Pause),
            TrainAction::Reset => {
                let config = self.training.config();
                self.training.send(TrainCommand::Reset(Box::new(config)));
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
                Polled::Snapshot(s) => {
                    let s = *s;
                    self.generation += 1;
                    let mut scene = s.scene;
                    scene.generation = self.generation;
                    self.scene = Some(Arc::new(scene));
                    if let Some(d) = &mut self.doc {
                        d.set_trained(Some(s.trained));
                    }
                }
                Polled::Checkpoint(bytes) => match bytes {
                    Ok(b) => self.finish_save(Some(b)),
                    Err(e) => {
                        self.pending_save = None;
                        self.error = Some(format!("could not save the project: {e}"));
                    }
                },
                Polled::Error(e) => {
                    self.error = Some(e);
                    // A thread that ended cannot answer a save; save what the UI has.
                    if !self.training.has_worker() && self.pending_save.is_some() {
                        self.finish_save(None);
                    }
                }
            }
        }
    }
}
