//! The CPU rasterizer's binning: the visible splats, sorted by depth, into the lists of the
//! tiles their rectangles cover (`isect`, each tile's front to back), and each Gaussian's
//! slots in those lists in tile order (`isect_of`, the order the backward sums them in).
//! It reads the splats' rectangles that the projection wrote beside them (16 bytes a
//! Gaussian), not the splats: walked in depth order, the 80-byte splats were a cache miss
//! a Gaussian, twice, and most of this stage's time.

use rayon::prelude::*;

use super::project::View;
use super::{depth_sort, CpuRasterizer};

/// Gaussians per task of the counting pass.
const COUNT_CHUNK: usize = 4096;

impl CpuRasterizer {
    /// The depth sort of the visible Gaussians and their binning into tiles in that order.
    pub(super) fn sort_and_bin(&mut self, view: &View) {
        let num_tiles = (view.tiles_x * view.tiles_y) as usize;
        let tiles_x = view.tiles_x;
        let n = self.splats.len();
        let Self {
            splats,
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
        // Positive floats order like their bit patterns; depth > near > 0 for every visible one.
        depth_order.clear();
        depth_order.par_extend(
            visible
                .par_iter()
                .enumerate()
                .filter(|&(_, &v)| v)
                .map(|(i, _)| ((splats[i].depth.to_bits() as u64) << 32) | i as u64),
        );
        depth_sort::sort_depth_keys(depth_order, depth_scratch);
        // How many slots each tile and each Gaussian takes does not depend on the order:
        // counted in index order, in parallel (whole numbers: the same on any split).
        gauss_start.clear();
        gauss_start.resize(n + 1, 0);
        let per_tile = gauss_start[1..]
            .par_chunks_mut(COUNT_CHUNK)
            .zip(rects.par_chunks(COUNT_CHUNK))
            .fold(
                || vec![0u32; num_tiles],
                |mut count, (own, rects)| {
                    for (o, &[x0, y0, x1, y1]) in own.iter_mut().zip(rects) {
                        for ty in y0..y1 {
                            let row = (ty * tiles_x) as usize;
                            for c in &mut count[row + x0 as usize..row + x1 as usize] {
                                *c += 1;
                            }
                        }
                        *o = (x1 - x0) * (y1 - y0);
                    }
                    count
                },
            )
            .reduce(
                || vec![0u32; num_tiles],
                |mut a, b| {
                    a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                    a
                },
            );
        tile_start.clear();
        tile_start.push(0);
        let mut sum = 0;
        tile_start.extend(per_tile.iter().map(|&c| {
            sum += c;
            sum
        }));
        for i in 0..n {
            gauss_start[i + 1] += gauss_start[i];
        }
        let total = tile_start[num_tiles] as usize;
        isect.resize(total, 0);
        isect_of.resize(total, 0);
        // The next free slot of each tile, walking the Gaussians front to back.
        let next = cursor;
        next.clear();
        next.extend_from_slice(&tile_start[..num_tiles]);
        for &key in depth_order.iter() {
            let id = key as u32;
            let [x0, y0, x1, y1] = rects[id as usize];
            // Rows outer, columns inner: the Gaussian's slots in increasing tile order.
            let mut own = gauss_start[id as usize] as usize;
            for ty in y0..y1 {
                for tx in x0..x1 {
                    let t = (ty * tiles_x + tx) as usize;
                    isect[next[t] as usize] = id;
                    isect_of[own] = next[t];
                    own += 1;
                    next[t] += 1;
                }
            }
        }
    }
}
