//! The headless app: the real `TopoApp` driven by egui_kittest's wgpu renderer with no window,
//! for `topogs screenshot` (optionally after some optimization iterations, or measuring the UI
//! thread's frame times while the trainer runs) and the UI tests.

use std::time::{Duration, Instant};

use egui_kittest::Harness;

use super::frame_times::summary_ms;
use super::{OptimizeAction, TopoApp, UiAction};

#[derive(Clone, Debug, Default)]
pub struct ShotOptions {
    pub size: (f32, f32),
    pub view: Option<usize>,
    pub select: Option<(usize, usize)>,
    /// Optimize for this many iterations (the run's whole schedule) before the picture.
    pub iters: Option<u32>,
    /// Press "Fit view" (after `view`): the whole of what the views see, about its middle.
    pub fit: bool,
    /// Press "Assemble" (after training, if any) and wait for the model: the viewport then
    /// draws its edges and vertices.
    pub assemble: bool,
    /// After assembling: turn the measure tool on, record the room summary (where the model
    /// has one) and measure the model's longest edge between its two vertices, as clicks
    /// would, so that the picture shows the Measure panel and the distance drawn.
    pub measure: bool,
}

/// A harness on `source` that has finished loading (or failed to, with the error shown). Its
/// bars leave out timings (frame time, iterations/s) so that the same state gives the same
/// picture.
pub fn harness(source: &str, size: (f32, f32)) -> Harness<'static, TopoApp> {
    let source = source.to_string();
    let mut h = Harness::builder()
        .with_size(egui::vec2(size.0, size.1))
        .wgpu_setup(super::wgpu_setup())
        .build_eframe(move |cc| TopoApp::new(cc, &source));
    h.state_mut().view_state().show_timings = false;
    // A load that never ends is an error in the window, which `topogs screenshot` reports.
    if let Err(e) = wait_idle(&mut h) {
        h.state_mut().error = Some(e);
    }
    h
}

/// How long loading, initialization or a save may take before the wait fails.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(600);

/// Steps the app until its background work is done (loading, initialization, saving);
/// an error when it is still busy after `IDLE_TIMEOUT`.
pub fn wait_idle(h: &mut Harness<'static, TopoApp>) -> Result<(), String> {
    let start = std::time::Instant::now();
    while !h.state().is_idle() {
        if start.elapsed() > IDLE_TIMEOUT {
            return Err(format!(
                "the app was still busy after {} s (loading, initializing or saving)",
                IDLE_TIMEOUT.as_secs()
            ));
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        h.step();
    }
    // A few more frames so that panels settle their sizes.
    for _ in 0..3 {
        h.step();
    }
    Ok(())
}

/// Steps the app until the trainer has stopped (schedule done, paused or failed) and its last
/// snapshot is shown, or `timeout` passed; returns whether it stopped.
pub fn wait_training(h: &mut Harness<'static, TopoApp>, timeout: Duration) -> bool {
    let start = Instant::now();
    loop {
        h.step();
        let t = h.state().training();
        let settled = t.is_idle() && (t.iteration == 0 || t.shown == Some(t.iteration));
        if settled || h.state().error().is_some() {
            break;
        }
        if start.elapsed() > timeout {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    for _ in 0..3 {
        h.step();
    }
    true
}

/// Runs a whole schedule of `iters` iterations through the Optimize panel's actions.
pub fn train(h: &mut Harness<'static, TopoApp>, iters: u32) -> Result<(), String> {
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::SetIterations(iters)));
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::Start));
    if !wait_training(h, Duration::from_secs(3600)) {
        return Err(format!("{iters} iterations did not finish within an hour"));
    }
    match h.state().error() {
        Some(e) => Err(e.to_string()),
        None => Ok(()),
    }
}

/// kittest panics when wgpu finds no adapter; `topogs screenshot` says what is missing instead.
fn check_adapter() -> Result<(), String> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
    // The same backends as `wgpu_setup`.
    desc.backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    let instance = wgpu::Instance::new(desc);
    pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        .map(|_| ())
        .map_err(|e| {
            format!(
                "no GPU adapter for the app's renderer ({e}); without a GPU, install Mesa's \
                 lavapipe (apt-get install mesa-vulkan-drivers libvulkan1)"
            )
        })
}

fn prepare(source: &str, opts: &ShotOptions) -> Result<Harness<'static, TopoApp>, String> {
    check_adapter()?;
    let mut h = harness(source, opts.size);
    if let Some(e) = h.state().error() {
        return Err(e.to_string());
    }
    let app = h.state_mut();
    if let Some(v) = opts.view {
        let n = app.document().map_or(0, |d| d.dataset.views.len());
        if v >= n {
            return Err(format!("--view {v}: the dataset has {n} views"));
        }
        app.apply(UiAction::SnapToView(v));
    }
    if opts.fit {
        app.apply(UiAction::FitView);
    }
    if let Some((a, b)) = opts.select {
        let id = app
            .document()
            .and_then(|d| {
                d.init
                    .adjacencies
                    .iter()
                    .find(|x| x.planes == [a.min(b), a.max(b)])
                    .map(|x| x.id)
            })
            .ok_or_else(|| format!("--select {a},{b}: no adjacency between planes {a} and {b}"))?;
        app.apply(UiAction::Select(Some(id)));
    }
    Ok(h)
}

pub fn render(source: &str, opts: &ShotOptions) -> Result<image::RgbaImage, String> {
    let mut h = prepare(source, opts)?;
    if let Some(n) = opts.iters {
        train(&mut h, n)?;
    }
    if opts.assemble {
        h.state_mut().apply(UiAction::Assemble);
        wait_idle(&mut h)?;
        if let Some(e) = h.state().error() {
            return Err(format!("assembling: {e}"));
        }
    }
    if opts.measure {
        measure(&mut h);
    }
    for _ in 0..3 {
        h.step();
    }
    h.render()
}

/// The measure tool's rows on the assembled model: the room summary and the longest edge.
fn measure(h: &mut Harness<'static, TopoApp>) {
    use crate::model::measure::{room_summary, summary_rows, Pick};
    h.state_mut().apply(UiAction::MeasureTool(true));
    let Some(doc) = h.state().document() else {
        return;
    };
    let Some(model) = doc.model.clone() else {
        return;
    };
    let up = h.state_mut().view_state().up;
    if let Some(room) = room_summary(&model, up) {
        let mut rows = h
            .state()
            .document()
            .map(|d| d.measurements.clone())
            .unwrap_or_default();
        rows.extend(summary_rows(&room));
        h.state_mut()
            .apply(UiAction::Doc(super::document::Command::SetMeasurements(
                rows,
            )));
    }
    let ends = |e: &crate::model::ModelEdge| {
        let v = |id| model.vertex_index(id).map(|i| &model.vertices[i]);
        Some((v(e.vertices[0])?, v(e.vertices[1])?))
    };
    let longest = model.edges.iter().filter_map(ends).max_by(|a, b| {
        let len = |(p, q): &(&crate::model::ModelVertex, &crate::model::ModelVertex)| {
            glam::DVec3::from(p.position).distance(q.position.into())
        };
        len(a).total_cmp(&len(b))
    });
    if let Some((a, b)) = longest {
        for v in [a, b] {
            h.state_mut().apply(UiAction::MeasurePick(Pick::Vertex {
                id: v.id,
                position: v.position,
            }));
        }
    }
}

/// UI frame times measured headless while the trainer runs.
#[derive(Clone, Debug)]
pub struct FrameReport {
    pub frames: usize,
    pub seconds: f64,
    /// Mean, p95 and max of the time inside the app's `frame` (building the UI), ms.
    pub ui_ms: (f64, f64, f64),
    /// The same of a whole frame: the UI, then rendering it (viewport splats included) and
    /// reading the picture back, ms.
    pub frame_ms: (f64, f64, f64),
    /// Rendering and read-back alone, of the frames that showed a new snapshot (the viewport
    /// rasterizes it) and of the others (egui's own drawing and the last splat image), ms.
    /// Both wait for the trainer's GPU work queued before them: the device is shared.
    pub render_new_snapshot_ms: (f64, f64, f64),
    pub render_other_ms: (f64, f64, f64),
    /// Whole frames before training started, with a still and an orbiting camera, ms.
    pub idle_frame_ms: (f64, f64, f64),
    pub idle_orbit_frame_ms: (f64, f64, f64),
    /// Iterations and speed while frames ran back to back.
    pub iterations: u32,
    pub iterations_per_second: f64,
    /// Frames drawn only when the trainer sent something (an idle window), their whole-frame
    /// times, and the training speed meanwhile.
    pub event_frames: usize,
    pub event_frame_ms: (f64, f64, f64),
    pub iterations_per_second_events: f64,
    pub gaussians: usize,
}

/// Times frames before training (still, then orbiting camera), then starts training (a
/// schedule of `iters`, or the default) and for `seconds` produces frames back to back (as
/// while the user keeps interacting), then for `seconds` only when the trainer sent something
/// (as an untouched window); the image is the last frame.
pub fn measure_frames(
    source: &str,
    opts: &ShotOptions,
    seconds: f64,
) -> Result<(FrameReport, image::RgbaImage), String> {
    let mut h = prepare(source, opts)?;
    h.state_mut().view_state().show_timings = true;
    // Frames with no training, for comparison: still (the viewport image is reused), then
    // orbiting (the viewport rasterizes every frame, as while the user drags it).
    let (mut idle, mut orbit) = (Vec::new(), Vec::new());
    for orbiting in [false, true] {
        let t0 = Instant::now();
        while t0.elapsed().as_secs_f64() < seconds.min(3.0) {
            if orbiting {
                h.state_mut().view_state().orbit.yaw += 0.01;
            }
            let f0 = Instant::now();
            h.step();
            h.render()?;
            if orbiting { &mut orbit } else { &mut idle }.push(f0.elapsed());
        }
    }
    if let Some(n) = opts.iters {
        h.state_mut()
            .apply(UiAction::Optimize(OptimizeAction::SetIterations(n)));
    }
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::Start));
    // The trainer's build is not part of the measurement: wait for its first step.
    let start = Instant::now();
    while h.state().training().iteration == 0 && start.elapsed().as_secs() < 600 {
        if let Some(e) = h.state().error() {
            return Err(e.to_string());
        }
        h.step();
        std::thread::sleep(Duration::from_millis(20));
    }
    let it0 = h.state().training().iteration;
    let (mut ui, mut whole, mut new_snap, mut other) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        let shown = h.state().training().shown;
        let f0 = Instant::now();
        h.step();
        let r0 = Instant::now();
        h.render()?;
        let render = r0.elapsed();
        whole.push(f0.elapsed());
        if h.state().training().shown != shown {
            new_snap.push(render);
        } else {
            other.push(render);
        }
        if let Some(d) = h.state().frame_times().last() {
            ui.push(d);
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let iterations = h.state().training().iteration - it0;
    // Then as the window runs while nobody touches it: a frame only when the trainer sent
    // something (it wakes the UI), none in between.
    let it1 = h.state().training().iteration;
    let mut on_events = Vec::new();
    let t1 = Instant::now();
    while t1.elapsed().as_secs_f64() < seconds {
        if h.state().training().pending() {
            let f0 = Instant::now();
            h.step();
            h.render()?;
            on_events.push(f0.elapsed());
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    let elapsed_events = t1.elapsed().as_secs_f64();
    let t = h.state().training();
    let iterations_events = t.iteration - it1;
    let report = FrameReport {
        frames: whole.len(),
        seconds: elapsed,
        ui_ms: summary_ms(&ui),
        frame_ms: summary_ms(&whole),
        idle_frame_ms: summary_ms(&idle),
        idle_orbit_frame_ms: summary_ms(&orbit),
        render_new_snapshot_ms: summary_ms(&new_snap),
        render_other_ms: summary_ms(&other),
        iterations,
        iterations_per_second: iterations as f64 / elapsed,
        event_frames: on_events.len(),
        event_frame_ms: summary_ms(&on_events),
        iterations_per_second_events: iterations_events as f64 / elapsed_events,
        gaussians: t.gaussians.unwrap_or(0),
    };
    h.state_mut()
        .apply(UiAction::Optimize(OptimizeAction::Pause));
    wait_training(&mut h, Duration::from_secs(600));
    let image = h.render()?;
    Ok((report, image))
}
