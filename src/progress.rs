//! Progress reporting for long work: an indicatif bar on a terminal, and plain lines for a log
//! when the output goes to a file or a pipe (the bar is hidden there), at least every
//! [`LOG_EVERY_STEPS`] steps or [`LOG_EVERY`], whichever comes first, so that a long run's log
//! always says where it is.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressStyle};

/// Off a terminal, a progress line at least this many steps apart...
pub const LOG_EVERY_STEPS: u64 = 25;
/// ...or this long apart, whichever comes first.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

/// A bar for `len` steps of `what`; hidden when stderr is not a terminal, and then (or when
/// stdout is redirected) it writes log lines instead.
pub fn bar(len: u64, what: &str) -> Progress {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg:>12} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    Progress {
        bar,
        log: LogLines::detect(len).quiet_start(),
        what: what.to_string(),
    }
}

/// A spinner for work of unknown length.
pub fn spinner(what: &str) -> ProgressBar {
    let bar = ProgressBar::new_spinner();
    bar.set_style(
        ProgressStyle::with_template("{spinner} {msg} {elapsed}").expect("static template"),
    );
    bar.set_message(what.to_string());
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    bar
}

/// A bar and, off a terminal, its log lines (`what: done/len, rate, ETA`).
pub struct Progress {
    bar: ProgressBar,
    log: LogLines,
    what: String,
}

impl Progress {
    pub fn set_position(&self, done: u64) {
        self.bar.set_position(done);
        self.log_at(done);
    }

    /// Safe from several threads at once: the bar's own counter adds, so no step is lost.
    pub fn inc(&self, by: u64) {
        self.bar.inc(by);
        self.log_at(self.bar.position());
    }

    fn log_at(&self, done: u64) {
        if self.log.due(done) {
            self.log
                .line(&format!("{}: {}", self.what, self.log.counts(done, "/s")));
        }
    }

    /// The underlying bar, for a caller that styles it or sets its message.
    pub fn bar(&self) -> &ProgressBar {
        &self.bar
    }

    pub fn finish_and_clear(&self) {
        self.bar.finish_and_clear();
    }
}

/// Where log lines go: stderr when it is redirected (`cmd > log.txt 2>&1`, `2> err.txt`),
/// so that stdout keeps only results; else stdout when it is (`cmd > log.txt`, the bar showing
/// on the terminal meanwhile); none when both are terminals (the bar shows the progress).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Sink {
    Stdout,
    Stderr,
}

/// When to print a progress line for a log, and where.
pub struct LogLines {
    sink: Option<Sink>,
    len: u64,
    /// A line at the first step (training: it says the run started and how fast it goes);
    /// off for work that is often done in a second (a few views), which then prints nothing.
    eager: bool,
    start: Instant,
    /// The step of the last line (0: none yet) and when it was printed.
    state: Mutex<(u64, Instant)>,
}

impl LogLines {
    /// Lines for `len` steps, if stdout or stderr is not a terminal.
    pub fn detect(len: u64) -> Self {
        let sink = if !std::io::stderr().is_terminal() {
            Some(Sink::Stderr)
        } else if !std::io::stdout().is_terminal() {
            Some(Sink::Stdout)
        } else {
            None
        };
        Self::new(sink, len)
    }

    fn new(sink: Option<Sink>, len: u64) -> Self {
        let now = Instant::now();
        LogLines {
            sink,
            len,
            eager: true,
            start: now,
            state: Mutex::new((0, now)),
        }
    }

    /// No line at the first step, and none at the end unless one came before: short work
    /// stays silent, long work still says where it is every [`LOG_EVERY_STEPS`] or
    /// [`LOG_EVERY`].
    pub fn quiet_start(mut self) -> Self {
        self.eager = false;
        self
    }

    /// Whether lines are written at all.
    pub fn enabled(&self) -> bool {
        self.sink.is_some()
    }

    /// True (and the clock restarted) when `done` steps call for a line: the first step
    /// (unless `quiet_start`), [`LOG_EVERY_STEPS`] or [`LOG_EVERY`] since the last line, or
    /// the last step (for `quiet_start`, only after an earlier line).
    pub fn due(&self, done: u64) -> bool {
        self.sink.is_some() && self.due_at(done, Instant::now())
    }

    fn due_at(&self, done: u64, now: Instant) -> bool {
        let mut s = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let (last, at) = *s;
        let started = last > 0 || self.eager;
        let due = done > last
            && ((last == 0 && self.eager)
                || (done >= self.len && started)
                || done - last >= LOG_EVERY_STEPS
                || now.duration_since(at) >= LOG_EVERY);
        if due {
            *s = (done, now);
        }
        due
    }

    /// `done/len`, the rate so far (`rate_unit` names its unit: `" it/s"`, `"/s"`) and the time
    /// left at that rate.
    pub fn counts(&self, done: u64, rate_unit: &str) -> String {
        let secs = self.start.elapsed().as_secs_f64();
        let rate = done as f64 / secs.max(1e-9);
        let left = self.len.saturating_sub(done) as f64 / rate.max(1e-9);
        format!(
            "{done}/{} | {rate:.2}{rate_unit} | {:.0} s elapsed, eta {}",
            self.len,
            secs,
            eta(left)
        )
    }

    pub fn line(&self, text: &str) {
        match self.sink {
            Some(Sink::Stdout) => {
                let mut o = std::io::stdout().lock();
                let _ = writeln!(o, "{text}");
                let _ = o.flush();
            }
            Some(Sink::Stderr) => eprintln!("{text}"),
            None => {}
        }
    }
}

/// Seconds as `42 s`, `3 min 05 s` or `2 h 07 min`.
fn eta(secs: f64) -> String {
    if !secs.is_finite() {
        return "unknown".into();
    }
    let s = secs.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_come_every_25_steps_or_10_seconds_and_at_the_end() {
        let log = LogLines::new(Some(Sink::Stdout), 60);
        let t0 = log.start;
        let due: Vec<u64> = (1..=60).filter(|&d| log.due_at(d, t0)).collect();
        assert_eq!(due, vec![1, 26, 51, 60]);

        let log = LogLines::new(Some(Sink::Stdout), 1000);
        let t0 = log.start;
        assert!(log.due_at(1, t0));
        assert!(!log.due_at(2, t0 + Duration::from_secs(9)));
        assert!(log.due_at(3, t0 + Duration::from_secs(10)));
        assert!(
            !log.due_at(3, t0 + Duration::from_secs(30)),
            "no step since"
        );
        assert!(!LogLines::new(None, 10).due(10));

        // Quiet start: nothing for short work, a line every 25 steps and then at the end.
        let log = LogLines::new(Some(Sink::Stderr), 5).quiet_start();
        assert!((1..=5).all(|d| !log.due_at(d, log.start)));
        let log = LogLines::new(Some(Sink::Stderr), 60).quiet_start();
        let due: Vec<u64> = (1..=60).filter(|&d| log.due_at(d, log.start)).collect();
        assert_eq!(due, vec![25, 50, 60]);
    }

    #[test]
    fn the_eta_reads_in_the_unit_that_fits() {
        assert_eq!(eta(42.4), "42 s");
        assert_eq!(eta(185.0), "3 min 05 s");
        assert_eq!(eta(7620.0), "2 h 07 min");
        assert_eq!(eta(f64::INFINITY), "unknown");
    }
}
