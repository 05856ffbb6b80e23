//! The CPU rasterizer's binning: the visible splats, sorted by depth, into the lists of the
//! tiles their rectangles cover (`isect`, each tile's front to back), and each Gaussian's
//! slots in those lists in tile order (`isect_of`, the order the backward sums them in).
//! It reads the splats' rectangles and depth bits that the projection wrote beside them (20
//! bytes a Gaussian), not the splats: walked in depth order, the 80-byte splats were a cache
//! miss a Gaussian, twice, and most of this stage's time. The fill runs in parallel over
//! parts of the depth order, each with its own first slot in every tile.

use std::sync::atomic::{AtomicU32, Ordering::Relaxed};

use rayon::prelude::*;

use super::project::View;
use super::{depth_sort, CpuRasterizer};

/// Gaussians per task of the counting pass.
const COUNT_CHUNK: usize = 4096;

/// Fewest splats (in depth order) a part of the fill takes.
const FILL_CHUNK: usize = 2048;

/// `s` as atomics, for the fill's parts, which write disjoint slots of one list in parallel
/// (relaxed stores: plain stores on x86-64 and aarch64; the pool's join orders them before
/// any read).
#[allow(unsafe_code)]
fn as_atomic(s: &mut [u32]) -> &[AtomicU32] {
    // SAFETY: AtomicU32 has the size and alignment of u32 (std documents both), and the
    // exclusive borrow of `s` is held for the returned slice's lifetime, so no plain access
    // aliases the atomic ones (what the unstable `AtomicU32::from_mut_slice` does).
    unsafe { &*(s as *mut [u32] as *const [AtomicU32]) }
}

impl CpuRasterizer {
    /// The depth sort of the visible Gaussians and their binning into tiles in that order.
    pub(super) fn sort_and_bin(&mut self, view: &View) {
        let num_tiles = (view.tiles_x * view.tiles_y) as usize;
        let tiles_x = view.tiles_x;
        let n = self.splats.len();
        let Self {
            rects,
            visible,
            depth_order,
            depth_scratch,
            tile_start,
            gauss_start,
            isect,
            isect_of,
            cursor,
            ..
        } = self;
        // Positive floats order like their bit patterns.
        // A pass over 4 bytes a Gaussian: serial (rayon's collect of a filter cost more).
        depth_order.clear();
        depth_order.extend(
            visible
                .iter()
                .enumerate()
                .filter(|&(_, &bits)| bits != 0)
                .map(|(i, &bits)| ((bits as u64) << 32) | i as u64),
        );
        depth_sort::sort_depth_keys(depth_order, depth_scratch);
        // Each Gaussian's slot count, in index order.
        gauss_start.clear();
        gauss_start.resize(n + 1, 0);
        gauss_start[1..]
            .par_chunks_mut(COUNT_CHUNK)
            .zip(rects.par_chunks(COUNT_CHUNK))
            .for_each(|(own, rects)| {
                for (o, &[x0, y0, x1, y1]) in own.iter_mut().zip(rects) {
                    *o = (x1 - x0) * (y1 - y0);
                }
            });
        for i in 0..n {
            gauss_start[i + 1] += gauss_start[i];
        }
        // The depth order cut into parts, each part's slots per tile counted apart: part q's
        // splats take, in each tile, the slots after those of the parts before it, so the
        // parts fill in parallel and every slot is the one the walk front to back gives it
        // (the same on any number of parts; the fill in one walk was a serial tenth of the
        // forward).
        let parts = 4 * rayon::current_num_threads().max(1);
        let chunk = depth_order.len().div_ceil(parts).max(FILL_CHUNK);
        let parts = depth_order.len().div_ceil(chunk);
        let next = cursor;
        next.clear();
        next.resize(parts * num_tiles, 0);
        depth_order
            .par_chunks(chunk)
            .zip(next.par_chunks_mut(num_tiles.max(1)))
            .for_each(|(keys, count)| {
                for &key in keys {
                    let [x0, y0, x1, y1] = rects[key as u32 as usize];
                    for ty in y0..y1 {
                        let row = (ty * tiles_x) as usize;
                        for c in &mut count[row + x0 as usize..row + x1 as usize] {
                            *c += 1;
                        }
                    }
                }
            });
        tile_start.clear();
        tile_start.push(0);
        let mut sum = 0;
        for t in 0..num_tiles {
            // Each part's count becomes its first slot in the tile.
            for part in next.chunks_exact_mut(num_tiles) {
                (part[t], sum) = (sum, sum + part[t]);
            }
            tile_start.push(sum);
        }
        let total = tile_start[num_tiles] as usize;
        isect.resize(total, 0);
        isect_of.resize(total, 0);
        let (slots, owners) = (as_atomic(isect), as_atomic(isect_of));
        let gauss_start = &gauss_start[..];
        depth_order
            .par_chunks(chunk)
            .zip(next.par_chunks_mut(num_tiles.max(1)))
            .for_each(|(keys, next)| {
                for &key in keys {
                    let id = key as u32;
                    let [x0, y0, x1, y1] = rects[id as usize];
                    // Rows outer, columns inner: the Gaussian's slots in increasing tile order.
                    let mut own = gauss_start[id as usize] as usize;
                    for ty in y0..y1 {
                        for tx in x0..x1 {
                            let t = (ty * tiles_x + tx) as usize;
                            slots[next[t] as usize].store(id, Relaxed);
                            owners[own].store(next[t], Relaxed);
                            own += 1;
                            next[t] += 1;
                        }
                    }
                }
            });
    }
}
