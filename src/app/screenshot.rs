//! The headless app: the real `TopoApp` driven by egui_kittest's wgpu renderer with no window,
//! for `topogs screenshot` and the UI tests.

use egui_kittest::Harness;

use super::TopoApp;

#[derive(Clone, Debug, Default)]
pub struct ShotOptions {
    pub size: (f32, f32),
    pub view: Option<usize>,
    pub select: Option<(usize, usize)>,
}

/// A harness on `source` that has finished loading (or failed to, with the error shown).
pub fn harness(source: &str, size: (f32, f32)) -> Harness<'static, TopoApp> {
    let source = source.to_string();
    let mut h = Harness::builder()
        .with_size(egui::vec2(size.0, size.1))
        .wgpu_setup(super::wgpu_setup())
        .build_eframe(move |cc| TopoApp::new(cc, &source));
    wait_idle(&mut h);
    h
}

/// Steps the app until its background work is done (loading, initialization).
pub fn wait_idle(h: &mut Harness<'static, TopoApp>) {
    let start = std::time::Instant::now();
    while !h.state().is_idle() && start.elapsed().as_secs() < 600 {
        std::thread::sleep(std::time::Duration::from_millis(50));
        h.step();
    }
    // A few more frames so that panels settle their sizes.
    for _ in 0..3 {
        h.step();
    }
}

pub fn render(source: &str, opts: &ShotOptions) -> Result<image::RgbaImage, String> {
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
        app.apply(super::UiAction::SnapToView(v));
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
        app.apply(super::UiAction::Select(Some(id)));
    }
    for _ in 0..3 {
        h.step();
    }
    h.render()
}
