//! Time-slicing of the two tile passes (forward compositing and its backward) for a queue that
//! is shared with a UI: the rows of tiles are dispatched in chunks, each submitted on its own
//! and waited for, so that another thread's submission (the app's frame) waits behind at most
//! one chunk instead of a whole pass. The chunk height follows the measured time per tile row,
//! so a fast GPU still takes each pass in one chunk and a CPU adapter (lavapipe) in several.

use std::time::Duration;

use super::bindings::tile;
use super::kernels::{bind, FrameUniform};
use super::timing::Timed;
use super::{RasterError, Rasterizer};
use crate::gpu::Binding;

/// Which tile pass a measurement belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TilePass {
    Forward = 0,
    Backward = 1,
}

impl TilePass {
    fn timed(self) -> Timed {
        match self {
            TilePass::Forward => Timed::Rasterize,
            TilePass::Backward => Timed::RasterizeBackward,
        }
    }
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

impl Rasterizer {
    /// With a budget, the tile passes run in chunks of tile rows of about that much GPU time,
    /// each waited for, so that a UI sharing the queue gets a frame in between (module
    /// `splat::slicing`); None (the default) dispatches each pass at once and does not
    /// block. Ignored while profiling, whose timestamps cover whole passes.
    pub fn set_time_slice(&mut self, budget: Option<std::time::Duration>) {
        self.slicing = budget.map(Slicing::new);
    }

    /// What both tile passes read (the `tile` bindings but the frame): tile ranges, the
    /// tile-sorted Gaussian ids, the projected Gaussians, the image and the per-pixel state.
    /// Handles (cheap clones), so that `tile_pass` can take `&mut self`.
    fn tile_buffers(&self, isect_in_b: bool) -> [wgpu::Buffer; 5] {
        let (_, ids) = self.isect.sorted(isect_in_b);
        [
            self.tile_ranges.buffer.clone(),
            ids.clone(),
            self.projected.buffer.clone(),
            self.image.buffer.clone(),
            self.raster_state.buffer.clone(),
        ]
    }

    /// Records a tile pass (`pipeline` over the frame's tiles, bound to the tile buffers and
    /// `extra`) into `enc` and returns the encoder that holds its last chunk, for the caller
    /// to finish and submit.
    /// When slicing, the work already in `enc` and every chunk but the last are submitted and
    /// waited for here, and each chunk is timed.
    pub(super) fn tile_pass(
        &mut self,
        mut enc: wgpu::CommandEncoder,
        uniform: &FrameUniform,
        isect_in_b: bool,
        which: TilePass,
        pipeline: &wgpu::ComputePipeline,
        extra: &[(Binding, &wgpu::Buffer)],
    ) -> Result<wgpu::CommandEncoder, RasterError> {
        let [ranges, isect_ids, projected, image, state] = self.tile_buffers(isect_in_b);
        let mut buffers = vec![
            (tile::TILE_RANGES, &ranges),
            (tile::ISECT_GAUSSIANS, &isect_ids),
            (tile::PROJECTED, &projected),
            (tile::IMAGE, &image),
            (tile::RASTER_STATE, &state),
        ];
        buffers.extend_from_slice(extra);
        let (tiles_x, tiles_y) = (uniform.tiles_x, uniform.tiles_y);
        let sliced = self.slicing.is_some() && self.timer.is_none();
        if sliced {
            // What came before is not part of the first chunk's time.
            self.arena.flush(&self.ctx.queue);
            self.ctx.queue.submit([enc.finish()]);
            self.ctx.wait()?;
            enc = self.ctx.device.create_command_encoder(&Default::default());
        }
        let mut row = 0;
        while row < tiles_y {
            let left = tiles_y - row;
            let rows = match &self.slicing {
                Some(s) if sliced => s.rows(which, left),
                _ => left,
            };
            let slot = self.arena.push(&FrameUniform {
                tile_row0: row,
                ..*uniform
            });
            {
                let mut pass = self.pass(&mut enc, which.timed());
                let params = (tile::FRAME, slot);
                let bg = bind(&self.ctx, pipeline, &self.arena, params, &buffers);
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(tiles_x, rows, 1);
            }
            row += rows;
            if sliced && row < tiles_y {
                let started = std::time::Instant::now();
                self.arena.flush(&self.ctx.queue);
                self.ctx.queue.submit([enc.finish()]);
                self.ctx.wait()?;
                if let Some(s) = &mut self.slicing {
                    s.record(which, rows, started.elapsed());
                }
                enc = self.ctx.device.create_command_encoder(&Default::default());
            }
        }
        Ok(enc)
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
