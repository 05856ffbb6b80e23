//! The trainer thread: one `train::Trainer` on the app's own wgpu device. `TrainerThread` is
//! the UI's handle to it; `TrainerLoop` is what runs on it. The UI sends `TrainerCommand`s
//! (Start, Pause, Step, Reset, Checkpoint, Observe, SetStructure, Stop) over a channel and the thread answers with
//! `TrainerEvent`s: every step's statistics (for the loss curves and iterations/s) and, now and
//! then, a `PreparedSnapshot` (Gaussians, planes, per-adjacency statistics) already turned into
//! what the UI shows, so that the UI thread only swaps pointers. The UI never blocks on this
//! thread: it sends and `try_recv`s. The UI's record of the run (`optimize::TrainingRun`) holds
//! the handle.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::document::OptimizerOutput;
use super::splat_view::SplatScene;
use super::topology::EdgeStats;
use crate::gpu::GpuContext;
use crate::init::InitResult;
use crate::scene::Dataset;
use crate::train::{Losses, Snapshot, StepStats, TrainConfig, Trainer};

/// What the UI asks of the trainer thread.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainerCommand {
    /// Run until the schedule is done or a Pause.
    Start,
    /// Stop running after the step in flight; answered with `Paused`.
    Pause,
    /// One iteration, then pause.
    Step,
    /// Rebuild the trainer from the dataset and initialization with this configuration.
    Reset(Box<TrainConfig>),
    /// Send the trainer's resumable state (for a project save), after the step in flight.
    Checkpoint,
    /// Re-observe the structure from what the trained Gaussians render (`observe`), for
    /// Assemble; answered with `Observed`. The pairs (initialization's plane ids) the user
    /// accepted keep their observations whatever the renders show (`FuseParams::keep`).
    Observe(Vec<[usize; 2]>),
    /// How the structure is taken from the model from now on: what L_topo reads in stage 2
    /// and how the re-observation for Assemble merges duplicates; answered with `Structure`.
    SetStructure(Box<crate::pipeline::Structure>),
    /// End the thread.
    Stop,
}

/// The trainer's `train::Snapshot` turned into what the UI shows, on the trainer thread.
pub struct PreparedSnapshot {
    pub iteration: u32,
    pub stage: u8,
    pub losses: Losses,
    pub trained: OptimizerOutput,
    /// The Gaussians with plane colours; the UI sets the generation.
    pub scene: SplatScene,
}

/// What the trainer thread tells the UI.
pub enum TrainerEvent {
    /// The trainer was built (again): its configuration (schedule length and loss weights),
    /// Gaussian count and iteration (not 0 when it resumed from a checkpoint).
    Ready {
        config: Box<TrainConfig>,
        gaussians: usize,
        iteration: u32,
        /// The backend it trains on ("cpu" or "gpu"), for the status bar.
        backend: &'static str,
    },
    /// The answer to `Checkpoint`: the bytes `Trainer::save` would write.
    Checkpoint(Result<Arc<Vec<u8>>, String>),
    /// The answer to `Observe`.
    Observed(Result<Box<crate::observe::Reobserved>, String>),
    Step {
        stats: StepStats,
        finished_at: Instant,
    },
    Snapshot(Box<PreparedSnapshot>),
    /// The structure settings the thread now uses (after a build or a `SetStructure`).
    Structure(Box<crate::pipeline::Structure>),
    /// Not running any more, at this iteration: after a Pause or a Step, or the schedule ended.
    Paused {
        iteration: u32,
        done: bool,
    },
    Error(String),
}

/// How the trainer thread shares the machine with the UI. It sends a snapshot no sooner than
/// both `every_iters` iterations and `min_interval` after the last one, so that copying the
/// Gaussians never dominates training, and the viewport still moves. With `time_slice`, the
/// rasterizer's tile passes run in chunks of about that much GPU time
/// (`Trainer::set_time_slice`), so that a frame waits behind one chunk on the shared queue,
/// not behind a whole pass. While the user moves the view, training takes the share of the
/// time that `interaction` says (see `Interaction`).
#[derive(Clone, Debug)]
pub struct SharingPolicy {
    pub every_iters: u32,
    pub min_interval: Duration,
    pub time_slice: Option<Duration>,
    pub interaction: Interaction,
}

/// What the UI and the trainer thread share about the user's interaction: when the view
/// last moved, and the share of the time training takes while it moves (1: all of it).
/// After each step that took `d` within `RECENT` of a move, the trainer sleeps
/// `d (1 - share) / share`, so that the viewport's renders find the cores free.
#[derive(Clone, Debug)]
pub struct Interaction(Arc<InteractionState>);

#[derive(Debug)]
struct InteractionState {
    epoch: Instant,
    /// Milliseconds after `epoch` of the last move, plus one (0: never).
    last_move_ms: AtomicU64,
    share_bits: std::sync::atomic::AtomicU32,
}

/// The default share of training while the user moves the view.
pub const DEFAULT_TRAIN_SHARE: f32 = 1.0;

impl Default for Interaction {
    fn default() -> Self {
        Interaction(Arc::new(InteractionState {
            epoch: Instant::now(),
            last_move_ms: AtomicU64::new(0),
            share_bits: DEFAULT_TRAIN_SHARE.to_bits().into(),
        }))
    }
}

impl Interaction {
    /// How long after a move training still yields.
    pub const RECENT: Duration = Duration::from_millis(400);

    pub fn mark(&self) {
        let ms = self.0.epoch.elapsed().as_millis() as u64 + 1;
        self.0.last_move_ms.store(ms, Ordering::Relaxed);
    }

    pub fn share(&self) -> f32 {
        f32::from_bits(self.0.share_bits.load(Ordering::Relaxed))
    }

    /// Sets the share, clamped to [0.1, 1].
    pub fn set_share(&self, share: f32) {
        let s = if share.is_finite() { share } else { 1.0 };
        self.0
            .share_bits
            .store(s.clamp(0.1, 1.0).to_bits(), Ordering::Relaxed);
    }

    fn moving(&self) -> bool {
        match self.0.last_move_ms.load(Ordering::Relaxed) {
            0 => false,
            ms => {
                let since = self.0.epoch.elapsed().as_millis() as u64 + 1 - ms;
                since < Self::RECENT.as_millis() as u64
            }
        }
    }

    /// How long the trainer waits after a step that took `step`.
    pub fn pause_after(&self, step: Duration) -> Duration {
        let share = self.share();
        if share >= 1.0 || !self.moving() {
            return Duration::ZERO;
        }
        step.mul_f32((1.0 - share) / share)
            .min(Duration::from_millis(200))
    }
}

/// The default GPU time slice: a frame that waits behind one chunk still stays well under
/// 100 ms on lavapipe, and on a real GPU a whole pass is shorter than this anyway.
pub const DEFAULT_TIME_SLICE: Duration = Duration::from_millis(25);

impl Default for SharingPolicy {
    fn default() -> Self {
        SharingPolicy {
            every_iters: 5,
            min_interval: Duration::from_millis(200),
            time_slice: Some(DEFAULT_TIME_SLICE),
            interaction: Interaction::default(),
        }
    }
}

/// The thread ended without being asked to (it only ends on Stop): a panic in the trainer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ThreadEnded;

/// The UI's handle of a trainer thread. Dropping it stops the thread and waits for the step
/// in flight; `detach` stops it without waiting.
pub struct TrainerThread {
    commands: Sender<TrainerCommand>,
    events: Receiver<(u64, TrainerEvent)>,
    thread: Option<JoinHandle<()>>,
    /// Events sent by the thread and taken by `try_recv`, so that a caller can tell whether
    /// a frame would find something new without taking it.
    sent: Arc<AtomicU64>,
    taken: AtomicU64,
}

/// What a trainer thread starts with: the configuration of its trainer (or a checkpoint to
/// resume, which brings its own) and the structure settings of its pipeline.
#[derive(Clone, Debug, Default)]
pub struct RunSetup {
    pub config: TrainConfig,
    pub resume: Option<Arc<Vec<u8>>>,
    pub structure: crate::pipeline::Structure,
}

impl TrainerThread {
    /// Starts the thread, which builds a trainer (run 0: from `setup.resume`, a checkpoint,
    /// when given, else from `setup.config`) and waits for commands. `repaint` wakes the UI
    /// when an event arrives.
    pub fn spawn(
        ctx: GpuContext,
        dataset: Arc<Dataset>,
        init: Arc<InitResult>,
        setup: RunSetup,
        policy: SharingPolicy,
        repaint: Option<egui::Context>,
    ) -> Self {
        let RunSetup {
            config,
            resume,
            structure,
        } = setup;
        let (commands, rx) = mpsc::channel();
        let (tx, events) = mpsc::channel();
        let sent = Arc::new(AtomicU64::new(0));
        let counter = sent.clone();
        let thread = std::thread::Builder::new()
            .name("trainer".into())
            .spawn(move || {
                let mut w = TrainerLoop {
                    ctx,
                    dataset,
                    init,
                    policy,
                    events: tx,
                    repaint,
                    sent: counter,
                    run: 0,
                    trainer: None,
                    structure,
                };
                match resume {
                    Some(bytes) => w.resume(&bytes),
                    None => w.build(config),
                }
                w.serve(rx);
            })
            .expect("spawning the trainer thread");
        TrainerThread {
            commands,
            events,
            thread: Some(thread),
            sent,
            taken: AtomicU64::new(0),
        }
    }

    /// Whether an event is waiting.
    pub fn pending(&self) -> bool {
        self.sent.load(Ordering::Acquire) > self.taken.load(Ordering::Relaxed)
    }

    pub fn send(&self, c: TrainerCommand) {
        // A thread that ended (it only ends on Stop) has nothing left to do with commands.
        let _ = self.commands.send(c);
    }

    /// The next event, tagged with the run (the number of Resets before it); Ok(None) when
    /// there is none yet.
    pub fn try_recv(&self) -> Result<Option<(u64, TrainerEvent)>, ThreadEnded> {
        match self.events.try_recv() {
            Ok(e) => {
                self.taken.fetch_add(1, Ordering::Relaxed);
                Ok(Some(e))
            }
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => Err(ThreadEnded),
        }
    }

    /// Stops the thread without waiting for it (it ends after its step in flight).
    pub fn detach(mut self) {
        self.send(TrainerCommand::Stop);
        self.thread.take();
    }
}

impl Drop for TrainerThread {
    fn drop(&mut self) {
        if let Some(t) = self.thread.take() {
            self.send(TrainerCommand::Stop);
            let _ = t.join();
        }
    }
}

/// The trainer thread's own state: the trainer (None until built, or after a failed build)
/// and the run number its events carry.
struct TrainerLoop {
    ctx: GpuContext,
    dataset: Arc<Dataset>,
    init: Arc<InitResult>,
    policy: SharingPolicy,
    events: Sender<(u64, TrainerEvent)>,
    repaint: Option<egui::Context>,
    sent: Arc<AtomicU64>,
    run: u64,
    trainer: Option<Trainer>,
    /// What L_topo reads and how Observe merges (the Optimize settings).
    structure: crate::pipeline::Structure,
}

impl TrainerLoop {
    fn emit(&self, e: TrainerEvent) {
        // Counted first, so that `pending` never misses an event that is already there.
        self.sent.fetch_add(1, Ordering::Release);
        let _ = self.events.send((self.run, e));
        if let Some(c) = &self.repaint {
            c.request_repaint();
        }
    }

    fn build(&mut self, config: TrainConfig) {
        self.trainer = None;
        let t = Trainer::new(self.ctx.clone(), &self.dataset, &self.init, config);
        self.take(t, "could not start training");
        self.emit(TrainerEvent::Structure(Box::new(self.structure.clone())));
    }

    /// Builds the trainer from a project's checkpoint, and shows its state at once.
    fn resume(&mut self, bytes: &[u8]) {
        let path = std::path::Path::new(crate::project::CHECKPOINT_FILE);
        let t = Trainer::from_checkpoint(self.ctx.clone(), &self.dataset, &self.init, bytes, path);
        self.take(t, "could not resume training");
        self.snapshot();
    }

    fn take(&mut self, t: Result<Trainer, crate::train::TrainError>, failed: &str) {
        match t {
            Ok(mut t) => {
                t.set_time_slice(self.policy.time_slice);
                self.emit(TrainerEvent::Ready {
                    config: Box::new(t.config().clone()),
                    gaussians: t.gaussians().len(),
                    iteration: t.iteration(),
                    backend: t.backend_kind(),
                });
                self.trainer = Some(t);
            }
            Err(e) => self.emit(TrainerEvent::Error(format!("{failed}: {e}"))),
        }
    }

    /// The structure re-observed from `t`'s renders (the library's `pipeline::reobserve`, as
    /// `reconstruct` does it), keeping the pairs the user accepted.
    fn observe(
        &self,
        t: &Trainer,
        keep: Vec<[usize; 2]>,
    ) -> Result<Box<crate::observe::Reobserved>, String> {
        let mut structure = self.structure.clone();
        structure.fuse.keep = keep;
        crate::pipeline::reobserve(t, &self.init, &structure)
            .map(Box::new)
            .map_err(|e| e.to_string())
    }

    fn snapshot(&self) {
        if let Some(t) = &self.trainer {
            self.emit(TrainerEvent::Snapshot(Box::new(prepare(t.snapshot()))));
        }
    }

    fn serve(&mut self, commands: Receiver<TrainerCommand>) {
        let mut running = false;
        let mut last_snapshot = (0u32, Instant::now());
        loop {
            // Block while paused; while running, only look.
            let cmd = if running {
                match commands.try_recv() {
                    Ok(c) => Some(c),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return,
                }
            } else {
                match commands.recv() {
                    Ok(c) => Some(c),
                    Err(_) => return,
                }
            };
            let mut once = false;
            match cmd {
                None => {}
                Some(TrainerCommand::Stop) => return,
                Some(TrainerCommand::Start) => running = true,
                Some(TrainerCommand::Step) => {
                    running = false;
                    once = true;
                }
                Some(TrainerCommand::Pause) => {
                    running = false;
                    self.pause_report(&mut last_snapshot);
                }
                Some(TrainerCommand::Checkpoint) => {
                    // The planes saved beside the checkpoint come from this snapshot.
                    self.snapshot();
                    let bytes = match &self.trainer {
                        Some(t) => t.checkpoint_bytes().map(Arc::new),
                        None => Err("no trainer (see the error before)".to_string()),
                    };
                    self.emit(TrainerEvent::Checkpoint(bytes));
                }
                Some(TrainerCommand::Observe(keep)) => {
                    let r = match &self.trainer {
                        Some(t) => self.observe(t, keep),
                        None => Err("no trainer (see the error before)".to_string()),
                    };
                    self.emit(TrainerEvent::Observed(r));
                }
                Some(TrainerCommand::SetStructure(s)) => {
                    self.structure = *s;
                    self.emit(TrainerEvent::Structure(Box::new(self.structure.clone())));
                }
                Some(TrainerCommand::Reset(config)) => {
                    running = false;
                    self.run += 1;
                    self.build(*config);
                    last_snapshot = (0, Instant::now());
                }
            }
            if !(running || once) {
                continue;
            }
            let Some(t) = &mut self.trainer else {
                running = false;
                self.emit(TrainerEvent::Error(
                    "no trainer to run (see the error before)".into(),
                ));
                continue;
            };
            if t.done() {
                running = false;
                self.pause_report(&mut last_snapshot);
                continue;
            }
            // What happens between steps is the library pipeline's (stage 2's re-observation
            // where L_topo reads the trained structure), as on the command line.
            let structure = &self.structure;
            let between = crate::pipeline::Training::new(t.config(), structure)
                .before_step(t, &self.init, structure);
            if let Err(e) = between {
                running = false;
                self.emit(TrainerEvent::Error(format!(
                    "re-observing the structure: {e}"
                )));
                self.pause_report(&mut last_snapshot);
                continue;
            }
            let Some(t) = &mut self.trainer else {
                continue;
            };
            let started = Instant::now();
            match t.step() {
                Ok(stats) => {
                    self.emit(TrainerEvent::Step {
                        stats,
                        finished_at: Instant::now(),
                    });
                    let pause = self.policy.interaction.pause_after(started.elapsed());
                    if !pause.is_zero() {
                        std::thread::sleep(pause);
                    }
                }
                Err(e) => {
                    running = false;
                    self.emit(TrainerEvent::Error(format!("training step failed: {e}")));
                    self.pause_report(&mut last_snapshot);
                    continue;
                }
            }
            let t = self.trainer.as_ref().expect("stepped above");
            let it = t.iteration();
            if once || t.done() {
                running = false;
                self.pause_report(&mut last_snapshot);
            } else if it >= last_snapshot.0 + self.policy.every_iters
                && last_snapshot.1.elapsed() >= self.policy.min_interval
            {
                self.snapshot();
                last_snapshot = (it, Instant::now());
            }
        }
    }

    /// A snapshot if the state moved since the last one, then `Paused`.
    fn pause_report(&self, last_snapshot: &mut (u32, Instant)) {
        let Some(t) = &self.trainer else { return };
        let it = t.iteration();
        if it != last_snapshot.0 {
            self.snapshot();
            *last_snapshot = (it, Instant::now());
        }
        self.emit(TrainerEvent::Paused {
            iteration: it,
            done: t.done(),
        });
    }
}

fn prepare(s: Snapshot) -> PreparedSnapshot {
    let adjacencies: BTreeMap<usize, EdgeStats> = s
        .adjacencies
        .iter()
        .map(|a| {
            (
                a.id,
                EdgeStats {
                    mu: a.mu,
                    sigma2: a.sigma2,
                    w: a.w,
                },
            )
        })
        .collect();
    PreparedSnapshot {
        iteration: s.iteration,
        stage: s.stage,
        losses: s.losses,
        trained: OptimizerOutput {
            iteration: s.iteration,
            planes: crate::train::plane_params(&s.planes),
            adjacencies,
        },
        scene: SplatScene::new(s.gaussians, &s.plane_ids, 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::GpuOptions;
    use crate::model::geometry::Plane;
    use crate::train::PlaneState;
    use glam::DVec3;

    fn plane(id: usize, d: f64, active: bool, merged_into: Option<usize>) -> PlaneState {
        PlaneState {
            id,
            plane: Plane::new(DVec3::Z, d),
            active,
            merged_into,
        }
    }

    #[test]
    fn a_merged_plane_takes_its_keepers_parameters_and_a_pruned_one_keeps_its_own() {
        let planes = [
            plane(0, 1.0, true, None),
            plane(1, 2.0, false, Some(0)),
            plane(2, 3.0, false, None),
        ];
        let d: Vec<f64> = crate::train::plane_params(&planes)
            .iter()
            .map(|p| p.d)
            .collect();
        assert_eq!(d, [1.0, 1.0, 3.0]);
    }

    fn next_event(w: &TrainerThread) -> TrainerEvent {
        let start = Instant::now();
        loop {
            if let Some((_, e)) = w.try_recv().expect("the thread is alive") {
                return e;
            }
            assert!(start.elapsed().as_secs() < 60, "no event from the trainer");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn a_trainer_that_cannot_be_built_reports_errors_and_the_thread_still_stops() {
        let ctx = GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe)");
        let empty = Dataset {
            name: "empty".into(),
            root: None,
            views: Vec::new(),
            gt: None,
            notes: Vec::new(),
        };
        let w = TrainerThread::spawn(
            ctx,
            Arc::new(empty),
            Arc::new(InitResult::default()),
            RunSetup::default(),
            SharingPolicy::default(),
            None,
        );
        match next_event(&w) {
            TrainerEvent::Error(e) => assert!(e.contains("empty"), "{e}"),
            _ => panic!("expected the build error first"),
        }
        // The structure settings it runs with follow the build, whether or not it failed.
        assert!(matches!(next_event(&w), TrainerEvent::Structure(_)));
        w.send(TrainerCommand::Start);
        assert!(matches!(next_event(&w), TrainerEvent::Error(_)));
        // Dropping joins the thread: this returns.
        drop(w);
    }
}
