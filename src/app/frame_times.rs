//! A rolling record of how long the UI thread spends per frame, for the status bar, the
//! window's periodic report (`topogs gui --frame-stats`) and the headless measurement
//! (`topogs screenshot --measure-frames`). It measures and shows; nothing depends on it.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use super::splat_view::ImageShown;

/// Frame durations of the last `window`, newest last.
pub struct FrameTimes {
    window: Duration,
    frames: VecDeque<(Instant, Duration)>,
}

impl Default for FrameTimes {
    fn default() -> Self {
        FrameTimes {
            window: Duration::from_secs(1),
            frames: VecDeque::new(),
        }
    }
}

impl FrameTimes {
    pub fn record(&mut self, end: Instant, took: Duration) {
        self.frames.push_back((end, took));
        while self
            .frames
            .front()
            .is_some_and(|(t, _)| end.duration_since(*t) > self.window)
        {
            self.frames.pop_front();
        }
    }

    /// The longest frame of the window (None before the first).
    pub fn max(&self) -> Option<Duration> {
        self.frames.iter().map(|(_, d)| *d).max()
    }

    pub fn last(&self) -> Option<Duration> {
        self.frames.back().map(|(_, d)| *d)
    }
}

/// Frame times collected in a window and summed up every few seconds.
pub struct FrameLog {
    every: Duration,
    since: Instant,
    whole: Vec<Duration>,
    ui: Vec<Duration>,
    /// Time from one frame's start to the next: what a user dragging the view waits.
    intervals: Vec<Duration>,
    last_frame: Option<Instant>,
    /// Time from one new viewport image to the next: what a user watching the splats sees.
    image_intervals: Vec<Duration>,
    last_image: Option<Instant>,
    /// Render time and pixel count of each image.
    renders: Vec<Duration>,
    pixels: Vec<f64>,
    reduced: usize,
    iteration: u32,
}

impl FrameLog {
    pub fn new(every: Duration) -> Self {
        FrameLog {
            every,
            since: Instant::now(),
            whole: Vec::new(),
            ui: Vec::new(),
            intervals: Vec::new(),
            last_frame: None,
            image_intervals: Vec::new(),
            last_image: None,
            renders: Vec::new(),
            pixels: Vec::new(),
            reduced: 0,
            iteration: 0,
        }
    }

    /// Adds a frame (eframe's whole-frame CPU time where known, and the UI build time); every
    /// `every` returns a line summing up the frames since the last line and the training
    /// speed, given the trainer's iteration now.
    pub fn push(
        &mut self,
        whole: Option<Duration>,
        ui: Option<Duration>,
        images: &[ImageShown],
        iteration: u32,
    ) -> Option<String> {
        self.whole.extend(whole);
        self.ui.extend(ui);
        for im in images {
            if let Some(t) = self.last_image.replace(im.at) {
                self.image_intervals
                    .push(im.at.saturating_duration_since(t));
            }
            self.renders.push(im.took);
            self.pixels.push(im.size.0 as f64 * im.size.1 as f64);
            self.reduced += im.reduced as usize;
        }
        let now = Instant::now();
        if let Some(t) = self.last_frame.replace(now) {
            self.intervals.push(now - t);
        }
        let dt = self.since.elapsed();
        if dt < self.every {
            return None;
        }
        let f = |(mean, p95, max): (f64, f64, f64)| {
            format!("mean {mean:.1} / p95 {p95:.1} / max {max:.1} ms")
        };
        let its = iteration.saturating_sub(self.iteration) as f64 / dt.as_secs_f64();
        let mean_pixels = self.pixels.iter().sum::<f64>() / self.pixels.len().max(1) as f64;
        let line = format!(
            "frames: {} in {:.1} s; frame to frame {}; whole frame (eframe CPU time, without vsync) {}; UI build {}; \
             viewport images: {}, image to image {}, render {}, {:.0} kpixels on average, {} reduced; \
             iteration {iteration}, {its:.2} it/s",
            self.ui.len(),
            dt.as_secs_f64(),
            f(summary_ms(&self.intervals)),
            f(summary_ms(&self.whole)),
            f(summary_ms(&self.ui)),
            self.renders.len(),
            f(summary_ms(&self.image_intervals)),
            f(summary_ms(&self.renders)),
            mean_pixels / 1e3,
            self.reduced,
        );
        self.since = Instant::now();
        self.whole.clear();
        self.ui.clear();
        self.intervals.clear();
        self.image_intervals.clear();
        self.renders.clear();
        self.pixels.clear();
        self.reduced = 0;
        self.iteration = iteration;
        Some(line)
    }
}

/// Mean, 95th percentile and maximum of a set of durations, in milliseconds.
pub fn summary_ms(samples: &[Duration]) -> (f64, f64, f64) {
    if samples.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let mut ms: Vec<f64> = samples.iter().map(|d| d.as_secs_f64() * 1e3).collect();
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    let p95 = ms[((ms.len() as f64 * 0.95).ceil() as usize).clamp(1, ms.len()) - 1];
    (mean, p95, ms[ms.len() - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_keeps_only_the_last_second() {
        let mut f = FrameTimes::default();
        let t0 = Instant::now();
        f.record(t0, Duration::from_millis(90));
        f.record(t0 + Duration::from_millis(500), Duration::from_millis(10));
        assert_eq!(f.max(), Some(Duration::from_millis(90)));
        f.record(t0 + Duration::from_millis(1600), Duration::from_millis(20));
        assert_eq!(f.max(), Some(Duration::from_millis(20)));
    }

    #[test]
    fn summary_of_one_to_hundred_ms() {
        let d: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        let (mean, p95, max) = summary_ms(&d);
        assert!((mean - 50.5).abs() < 1e-9);
        assert!((p95 - 95.0).abs() < 1e-9);
        assert!((max - 100.0).abs() < 1e-9);
    }
}
