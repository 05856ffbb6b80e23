//! Time-slicing of the two tile passes (forward compositing and its backward) for a queue that
//! is shared with a UI: the rows of tiles are dispatched in chunks, each submitted on its own
//! and waited for, so that another thread's submission (the app's frame) waits behind at most
//! one chunk instead of a whole pass. The chunk height follows the measured time per tile row,
//! so a fast GPU still takes each pass in one chunk and a CPU adapter (lavapipe) in several.

use std::time::Duration;

/// Which tile pass a measurement belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TilePass {
    Forward = 0,
    Backward = 1,
}

#[derive(Clone, Debug)]
pub(crate) struct Slicing {
    budget: Duration,
    /// Seconds per tile row of each pass, smoothed over chunks (None before the first).
    per_row: [Option<f64>; 2],
}

impl Slicing {
    pub fn new(budget: Duration) -> Self {
        Slicing {
            budget,
            per_row: [None, None],
        }
    }

    /// Rows of tiles for the next chunk of `pass`, at most `left`. One row until a chunk has
    /// been timed: the first measurement is then cheap wherever the pass is slow.
    pub fn rows(&self, pass: TilePass, left: u32) -> u32 {
        let rows = match self.per_row[pass as usize] {
            None => 1,
            Some(s) if s > 0.0 => {
                (self.budget.as_secs_f64() / s).floor().min(u32::MAX as f64) as u32
            }
            Some(_) => left,
        };
        rows.clamp(1, left.max(1))
    }

    /// Records that `rows` rows of `pass` took `elapsed` (submit to completion).
    pub fn record(&mut self, pass: TilePass, rows: u32, elapsed: Duration) {
        let s = elapsed.as_secs_f64() / rows.max(1) as f64;
        let slot = &mut self.per_row[pass as usize];
        // Halfway towards the newest: views differ in cost, and a chunk that waited behind
        // another thread's work reads slow once without halving every later chunk.
        *slot = Some(slot.map_or(s, |old| 0.5 * (old + s)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_follow_the_measured_time_per_row() {
        let mut s = Slicing::new(Duration::from_millis(40));
        assert_eq!(s.rows(TilePass::Forward, 15), 1);
        // 10 ms a row: four rows fit in 40 ms.
        s.record(TilePass::Forward, 1, Duration::from_millis(10));
        assert_eq!(s.rows(TilePass::Forward, 15), 4);
        assert_eq!(s.rows(TilePass::Forward, 3), 3);
        // The backward pass is timed on its own.
        assert_eq!(s.rows(TilePass::Backward, 15), 1);
        // A fast device takes the whole pass at once.
        s.record(TilePass::Backward, 1, Duration::from_micros(10));
        assert_eq!(s.rows(TilePass::Backward, 15), 15);
        // A row slower than the budget still makes progress, one row at a time.
        s.record(TilePass::Forward, 1, Duration::from_millis(200));
        s.record(TilePass::Forward, 1, Duration::from_millis(200));
        assert_eq!(s.rows(TilePass::Forward, 15), 1);
    }
}
