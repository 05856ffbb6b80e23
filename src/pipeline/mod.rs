//! The reconstruction's sequence, once, for every driver: initialization with its pose
//! refinement applied, the trainer on the backend the config asks for, training to the end of
//! the schedule with stage 2's re-observation, and the assembly of the trained state. The CLI's
//! `reconstruct` and `bench`, the app's trainer thread and `batch` (through `reconstruct`)
//! all run these functions, so they behave alike; each keeps only its own presentation
//! (progress bars, log lines, events to the UI).

use std::time::Instant;

use crate::assemble::state::AssembleState;
use crate::assemble::{assemble, AssembleError, AssembleParams, Assembly, Decisions};
use crate::gpu::{GpuContext, GpuError, GpuOptions};
use crate::init::{self, InitError, InitParams, InitProgress, InitResult};
use crate::observe::{FuseParams, MergeParams, Observe, Reobserved};
use crate::scene::Dataset;
use crate::train::{
    plane_params, Device, StepStats, StepTimings, TrainConfig, TrainError, Trainer,
};

/// What a stage of the sequence failed with, naming the stage.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("initializing {dataset}: {source}")]
    Init {
        dataset: String,
        #[source]
        source: InitError,
    },
    #[error("--device gpu: no GPU adapter opened: {0}")]
    NoGpu(#[source] GpuError),
    #[error("training: {0}")]
    Train(#[from] TrainError),
    #[error("rendering the trained planes' labels: {0}")]
    Labels(#[source] TrainError),
    #[error("training {dataset} produced a NaN or infinite parameter")]
    NonFinite { dataset: String },
    #[error("assembling the trained planes: {0}")]
    Assemble(#[from] AssembleError),
}

/// How the trained structure is taken from the model: what assembly reads, what L_topo reads
/// in stage 2, how duplicates merge and what of initialization's evidence is kept.
#[derive(Clone, Debug, PartialEq)]
pub struct Structure {
    pub observe: Observe,
    pub topo_observe: Observe,
    pub merge: MergeParams,
    pub fuse: FuseParams,
}

/// What L_topo fits to in stage 2 unless a driver says otherwise.
pub const TOPO_OBSERVE_DEFAULT: Observe = Observe::Init;

impl Default for Structure {
    fn default() -> Self {
        Structure {
            observe: Observe::Trained,
            topo_observe: TOPO_OBSERVE_DEFAULT,
            merge: MergeParams::default(),
            fuse: FuseParams::default(),
        }
    }
}

/// Initialization of `ds` with its planar pose refinement written into `ds`'s cameras, which
/// every later stage then uses (the files on disk keep the originals).
pub fn initialize(
    ds: &mut Dataset,
    params: &InitParams,
    progress: &(dyn Fn(InitProgress) + Sync),
) -> Result<InitResult, PipelineError> {
    let init = init::run(ds, params, progress).map_err(|source| PipelineError::Init {
        dataset: ds.name.clone(),
        source,
    })?;
    init.apply_poses(ds);
    Ok(init)
}

/// The GPU a trainer on `device` may use: none for `cpu` (no adapter is even opened), the
/// headless adapter for `gpu` (its error if none opens), and for `auto` the adapter if one
/// opens, else none (the CPU backend).
pub fn gpu_for(device: Device) -> Result<Option<GpuContext>, PipelineError> {
    Ok(match device {
        Device::Cpu => None,
        Device::Gpu => {
            Some(GpuContext::headless(GpuOptions::default()).map_err(PipelineError::NoGpu)?)
        }
        Device::Auto => GpuContext::headless(GpuOptions::default()).ok(),
    })
}

/// A trainer on the backend `config.device` picks (see [`gpu_for`]).
pub fn trainer(
    ds: &Dataset,
    init: &InitResult,
    config: TrainConfig,
) -> Result<Trainer, PipelineError> {
    let gpu = gpu_for(config.device)?;
    Ok(Trainer::new(gpu, ds, init, config)?)
}

/// The structure `t`'s model renders now, over `init`'s plane ids, seen from the cameras
/// training holds (pose refinement's, where it ran).
pub fn reobserve(
    t: &Trainer,
    init: &InitResult,
    structure: &Structure,
) -> Result<Reobserved, PipelineError> {
    let labels = t.plane_images().map_err(PipelineError::Labels)?;
    Ok(crate::observe::reobserve_with(
        init,
        &plane_params(t.planes()),
        &labels,
        &t.cameras(),
        &InitParams::default(),
        &structure.merge,
        &structure.fuse,
    ))
}

/// A finished training run with its clocks.
pub struct TrainRun {
    pub trainer: Trainer,
    /// Seconds in stage 1 and in stage 2.
    pub stage_seconds: [f64; 2],
    /// Seconds per part of the step, summed over the run.
    pub parts: StepTimings,
    pub last: Option<StepStats>,
    pub seconds: f64,
}

/// Where a training run stands, handed to the driver after every step.
pub struct TrainProgress<'a> {
    pub step: &'a StepStats,
    /// Seconds since the run started.
    pub elapsed: f64,
}

/// The sequence inside a run, one step at a time, for a driver that interleaves other work
/// (the app's trainer thread): call [`Training::before_step`] before each `Trainer::step`.
pub struct Training {
    restructure_at: Option<u32>,
}

impl Training {
    pub fn new(config: &TrainConfig, structure: &Structure) -> Self {
        // Where the boundaries L_topo reads are taken again from the model's renders.
        let restructure_at = (config.topo && structure.topo_observe == Observe::Trained)
            .then(|| config.stage2_start());
        Training { restructure_at }
    }

    /// Re-observes the structure for L_topo when `t` reaches stage 2's start; true when it did.
    pub fn before_step(
        &mut self,
        t: &mut Trainer,
        init: &InitResult,
        structure: &Structure,
    ) -> Result<bool, PipelineError> {
        if Some(t.iteration()) != self.restructure_at {
            return Ok(false);
        }
        let r = reobserve(t, init, structure)?;
        t.set_observations(&r.init);
        Ok(true)
    }
}

/// Trains `t` to the end of its schedule; stage 2's L_topo reads the structure
/// `structure.topo_observe` names. `on_step` sees every step (progress bars, logs).
pub fn train(
    mut t: Trainer,
    ds: &Dataset,
    init: &InitResult,
    structure: &Structure,
    on_step: &mut dyn FnMut(&Trainer, TrainProgress),
) -> Result<TrainRun, PipelineError> {
    let t1 = Instant::now();
    let mut training = Training::new(t.config(), structure);
    let mut stage_seconds = [0.0; 2];
    let mut parts = StepTimings::default();
    let mut last = None;
    while !t.done() {
        training.before_step(&mut t, init, structure)?;
        let s0 = Instant::now();
        let s = t.step()?;
        stage_seconds[(s.stage - 1) as usize] += s0.elapsed().as_secs_f64();
        let p = &mut parts;
        p.render += s.timings.render;
        p.losses += s.timings.losses;
        p.backward += s.timings.backward;
        p.update += s.timings.update;
        p.structure += s.timings.structure;
        on_step(
            &t,
            TrainProgress {
                step: &s,
                elapsed: t1.elapsed().as_secs_f64(),
            },
        );
        last = Some(s);
    }
    if !t.all_finite() {
        return Err(PipelineError::NonFinite {
            dataset: ds.name.clone(),
        });
    }
    Ok(TrainRun {
        trainer: t,
        stage_seconds,
        parts,
        last,
        seconds: t1.elapsed().as_secs_f64(),
    })
}

/// The trained planes assembled from the structure `structure.observe` names (`Trained`:
/// re-observed from what the trained Gaussians render), and the state `topogs assemble` can
/// redo it from. `ds`'s cameras are the ones assembly measures in.
pub fn assemble_trained(
    t: &Trainer,
    ds: &Dataset,
    init: &InitResult,
    structure: &Structure,
) -> Result<(Assembly, AssembleState), PipelineError> {
    let cameras: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let planes = plane_params(t.planes());
    let trained = reobserve(t, init, structure)?;
    let state = AssembleState {
        init: init.clone(),
        cameras,
        planes: Some(planes),
        trained: Some(trained),
    };
    let (observed, planes) = state.observed(structure.observe);
    let asm = assemble(
        &planes,
        observed,
        &state.cameras,
        &Decisions::new(),
        &AssembleParams::default(),
    )?;
    Ok((asm, state))
}
