//! Per-stage GPU timestamps (benchmarks, `--verbose`): which compute passes are timed, the
//! query slots each writes, and their times read back as [`StageTimes`].

use super::{RasterError, Rasterizer};
use crate::gpu::read_buffer;

/// GPU time per stage of the last forward and backward, in milliseconds.
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    pub projection: f64,
    pub sort: f64,
    pub forward: f64,
    pub backward: f64,
}

/// The timed compute passes. A pass writes its beginning and end timestamps into query slots
/// `2 * pass` and `2 * pass + 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Timed {
    Project = 0,
    DepthSort = 1,
    TileSort = 2,
    Rasterize = 3,
    RasterizeBackward = 4,
    ProjectBackward = 5,
}

impl Timed {
    const ALL: [Timed; 6] = [
        Timed::Project,
        Timed::DepthSort,
        Timed::TileSort,
        Timed::Rasterize,
        Timed::RasterizeBackward,
        Timed::ProjectBackward,
    ];

    /// The pass's label, as GPU debuggers show it.
    fn label(self) -> &'static str {
        match self {
            Timed::Project => "project",
            Timed::DepthSort => "depth sort",
            Timed::TileSort => "tile sort",
            Timed::Rasterize => "rasterize",
            Timed::RasterizeBackward => "backward",
            Timed::ProjectBackward => "project backward",
        }
    }
}

// The query set is sized from `ALL`: it must list every pass, in slot order.
const _: () = {
    let mut i = 0;
    while i < Timed::ALL.len() {
        assert!(Timed::ALL[i] as usize == i);
        i += 1;
    }
};

const QUERIES: u32 = 2 * Timed::ALL.len() as u32;

pub(super) struct Timer {
    queries: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    period_ns: f64,
}

impl Rasterizer {
    /// Turns per-stage GPU timestamps on (where the device has them); see [`Self::stage_times`].
    pub fn set_profiling(&mut self, on: bool) {
        self.timer = (on && self.ctx.caps.timestamps).then(|| Timer {
            queries: self.ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: QUERIES,
            }),
            resolve: self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 8 * QUERIES as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }),
            period_ns: self.ctx.queue.get_timestamp_period() as f64,
        });
    }

    /// A compute pass that writes the timestamps of `timed` when profiling.
    pub(super) fn pass<'e>(
        &self,
        enc: &'e mut wgpu::CommandEncoder,
        timed: Timed,
    ) -> wgpu::ComputePass<'e> {
        let slot = 2 * timed as u32;
        let timestamp_writes = self
            .timer
            .as_ref()
            .map(|t| wgpu::ComputePassTimestampWrites {
                query_set: &t.queries,
                beginning_of_pass_write_index: Some(slot),
                end_of_pass_write_index: Some(slot + 1),
            });
        enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(timed.label()),
            timestamp_writes,
        })
    }

    /// GPU times of the stages of the last forward and backward (None without timestamps or
    /// profiling). Blocks.
    pub fn stage_times(&self) -> Result<Option<StageTimes>, RasterError> {
        let Some(t) = &self.timer else {
            return Ok(None);
        };
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        enc.resolve_query_set(&t.queries, 0..QUERIES, &t.resolve, 0);
        self.ctx.queue.submit([enc.finish()]);
        let raw: Vec<u64> = bytemuck::pod_collect_to_vec(&read_buffer(
            &self.ctx,
            &t.resolve,
            0,
            8 * QUERIES as u64,
        )?);
        let ms = |timed: Timed| {
            let q = 2 * timed as usize;
            raw[q + 1].saturating_sub(raw[q]) as f64 * t.period_ns * 1e-6
        };
        Ok(Some(StageTimes {
            projection: ms(Timed::Project),
            sort: ms(Timed::DepthSort) + ms(Timed::TileSort),
            forward: ms(Timed::Rasterize),
            backward: ms(Timed::RasterizeBackward) + ms(Timed::ProjectBackward),
        }))
    }
}
