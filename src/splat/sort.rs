//! GPU exclusive scan and stable LSD radix sort (host side: buffer sizing and the sequence of
//! dispatches; the kernels are `shaders/scan.wgsl` and `shaders/sort.wgsl`).

use super::bindings as b;
use super::kernels::{bind, dispatch_groups, ParamArena, Pipelines, ScanParams, SortParams};
use crate::gpu::{GpuContext, GrowBuffer, RADIX_BITS, SCAN_PER_THREAD, SORT_BLOCK, WORKGROUP_SIZE};

const SCAN_BLOCK: u32 = WORKGROUP_SIZE * SCAN_PER_THREAD;
const BUCKETS: u32 = 1 << RADIX_BITS;

/// Scratch buffers of the scan and the sort, grown on demand and reused.
pub(crate) struct SortScratch {
    /// Block sums of each scan level (level k scans level k-1's sums).
    levels: Vec<GrowBuffer>,
    hist: GrowBuffer,
}

impl SortScratch {
    pub fn new(device: &wgpu::Device) -> Self {
        SortScratch {
            levels: (0..4)
                .map(|_| GrowBuffer::storage(device, "scan block sums"))
                .collect(),
            hist: GrowBuffer::storage(device, "radix histogram"),
        }
    }

    /// Sizes everything for scans of up to `n` elements and sorts of up to `n` keys. Must run
    /// before bind groups are made, as growth replaces buffers.
    pub fn reserve(&mut self, device: &wgpu::Device, n: u32) {
        let mut len = n.max(1);
        for level in &mut self.levels {
            len = len.div_ceil(SCAN_BLOCK);
            level.ensure(device, 4 * len as u64);
        }
        let hist_len = BUCKETS * n.max(1).div_ceil(SORT_BLOCK);
        self.hist.ensure(device, 4 * hist_len as u64);
        let mut len = hist_len;
        for level in &mut self.levels {
            len = len.div_ceil(SCAN_BLOCK);
            level.ensure(device, 4 * len as u64);
        }
    }
}

/// The two (keys, values) buffer pairs a radix sort ping-pongs between. The sort reads `a`;
/// which pair holds its result depends on its number of passes, which `radix_sort` returns.
pub(crate) struct PingPong {
    a: (GrowBuffer, GrowBuffer),
    b: (GrowBuffer, GrowBuffer),
}

impl PingPong {
    pub fn new(device: &wgpu::Device, label_a: &'static str, label_b: &'static str) -> Self {
        let pair = |label| {
            (
                GrowBuffer::storage(device, label),
                GrowBuffer::storage(device, label),
            )
        };
        PingPong {
            a: pair(label_a),
            b: pair(label_b),
        }
    }

    /// Sizes all four buffers for `bytes`. Must run before bind groups are made, as growth
    /// replaces buffers.
    pub fn ensure(&mut self, device: &wgpu::Device, bytes: u64) {
        for b in [&mut self.a.0, &mut self.a.1, &mut self.b.0, &mut self.b.1] {
            b.ensure(device, bytes);
        }
    }

    /// The keys and values to sort, for the kernel that writes them.
    pub fn unsorted(&self) -> (&wgpu::Buffer, &wgpu::Buffer) {
        (&self.a.0.buffer, &self.a.1.buffer)
    }

    /// The sorted keys and values, after a `radix_sort` that returned `in_b`.
    pub fn sorted(&self, in_b: bool) -> (&wgpu::Buffer, &wgpu::Buffer) {
        let pair = if in_b { &self.b } else { &self.a };
        (&pair.0.buffer, &pair.1.buffer)
    }
}

/// Records an in-place exclusive scan of the first `n` u32 of `data`.
pub(crate) fn scan(
    ctx: &GpuContext,
    pass: &mut wgpu::ComputePass,
    p: &Pipelines,
    arena: &mut ParamArena,
    scratch: &SortScratch,
    data: &wgpu::Buffer,
    n: u32,
) {
    scan_level(ctx, pass, p, arena, &scratch.levels, data, n);
}

fn scan_level(
    ctx: &GpuContext,
    pass: &mut wgpu::ComputePass,
    p: &Pipelines,
    arena: &mut ParamArena,
    levels: &[GrowBuffer],
    data: &wgpu::Buffer,
    n: u32,
) {
    let blocks = n.div_ceil(SCAN_BLOCK);
    assert!(!levels.is_empty(), "scan of {n} elements needs more levels");
    let slot = arena.push(&ScanParams {
        n,
        ..Default::default()
    });
    let sums = &levels[0].buffer;
    let params = (b::scan::PARAMS, slot);
    let buffers = [(b::scan::DATA, data), (b::scan::BLOCK_SUMS, sums)];
    let bg = bind(ctx, &p.scan_blocks, arena, params, &buffers);
    dispatch_groups(pass, &p.scan_blocks, &bg, blocks);
    if blocks > 1 {
        scan_level(ctx, pass, p, arena, &levels[1..], sums, blocks);
        let bg = bind(ctx, &p.add_block_sums, arena, params, &buffers);
        dispatch_groups(pass, &p.add_block_sums, &bg, blocks);
    }
}

/// Records a stable sort of the first `n` (key, value) pairs of `buffers` by the low `bits`
/// bits of the key. Returns true when the result is in `b` (see [`PingPong::sorted`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn radix_sort(
    ctx: &GpuContext,
    pass: &mut wgpu::ComputePass,
    p: &Pipelines,
    arena: &mut ParamArena,
    scratch: &SortScratch,
    pairs: &PingPong,
    n: u32,
    bits: u32,
) -> bool {
    let (pair_a, pair_b) = (pairs.sorted(false), pairs.sorted(true));
    let passes = bits.div_ceil(RADIX_BITS);
    let num_blocks = n.div_ceil(SORT_BLOCK);
    if n == 0 {
        return false;
    }
    for k in 0..passes {
        let (src, dst) = if k % 2 == 0 {
            (pair_a, pair_b)
        } else {
            (pair_b, pair_a)
        };
        let slot = arena.push(&SortParams {
            n,
            shift: k * RADIX_BITS,
            num_blocks,
            _pad0: 0,
        });
        let hist = &scratch.hist.buffer;
        let params = (b::sort::PARAMS, slot);
        let buffers = [(b::sort::KEYS_IN, src.0), (b::sort::HIST, hist)];
        let bg = bind(ctx, &p.sort_count, arena, params, &buffers);
        dispatch_groups(pass, &p.sort_count, &bg, num_blocks);
        scan(ctx, pass, p, arena, scratch, hist, BUCKETS * num_blocks);
        let buffers = [
            (b::sort::KEYS_IN, src.0),
            (b::sort::VALS_IN, src.1),
            (b::sort::KEYS_OUT, dst.0),
            (b::sort::VALS_OUT, dst.1),
            (b::sort::HIST, hist),
        ];
        let bg = bind(ctx, &p.sort_scatter, arena, params, &buffers);
        dispatch_groups(pass, &p.sort_scatter, &bg, num_blocks);
    }
    passes % 2 == 1
}

/// Bits needed to represent every value below `n`.
pub(crate) fn bits_for(n: u32) -> u32 {
    32 - n.saturating_sub(1).leading_zeros()
}
