//! The flood of the sensor path (steps 3 to 5 of `cells`' list): the merged cells' planes
//! grown into regions pixel by pixel, cheapest pixel first, touching regions whose joint plane
//! fits merged, and the regions' cores re-flooded with their refit planes. Labels only.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::DVec3;

use super::cells::{Grid, Key, Stats};
use crate::init::params::InitParams;
use crate::init::unionfind::UnionFind;

/// Pixels of the seeds' inner cells (cells whose four neighbours belong to the same seed):
/// cells on a seed's border may hold another surface's pixels, so they are left to the flood.
pub(super) fn inner_cell_pixels(grid: &Grid, seeds: &[(Vec<u32>, DVec3, f64)]) -> Vec<Vec<u32>> {
    let cols = grid.cols();
    let rows = grid.rows();
    let mut seed_of_cell = vec![-1i32; cols * rows];
    for (k, (cells, _, _)) in seeds.iter().enumerate() {
        for &c in cells {
            seed_of_cell[c as usize] = k as i32;
        }
    }
    let mut out = vec![Vec::new(); seeds.len()];
    for (c, &k) in seed_of_cell.iter().enumerate() {
        if k < 0 {
            continue;
        }
        let (x, y) = (c % cols, c / cols);
        let same = |o: usize| seed_of_cell[o] == k;
        let inner = (x == 0 || same(c - 1))
            && (x + 1 == cols || same(c + 1))
            && (y == 0 || same(c - cols))
            && (y + 1 == rows || same(c + cols));
        if inner {
            out[k as usize].extend(grid.cell_pixels(c).map(|p| p as u32));
        }
    }
    out
}

/// Priority flood: each pixel goes to the first plane that reaches it from its seed pixels
/// through pixels within `grow_max_sigmas` of it, cheapest first, so that where two planes
/// meet a pixel goes to the one it lies closer to.
///
/// Pixels without depth inside a plane (dark or glossy material, speckle) are filled with the
/// label that reaches them, at the cost of the pixel it came from, but only up to
/// `hole_px` steps from a pixel with depth: a hole larger than that (a shadow band, the sky
/// through a window) is left unlabelled. Filled pixels carry no depth into plane fitting.
pub(super) fn grow(
    grid: &Grid,
    planes: &[(DVec3, f64)],
    seeds: &[Vec<u32>],
    params: &InitParams,
) -> Vec<i32> {
    let (w, h) = (grid.w, grid.h);
    let hole_px = params.hole_fill_px(grid.cell) as u16;
    let mut hops = vec![0u16; w * h];
    let residual = |k: usize, p: usize| {
        let (n, d) = &planes[k];
        (n.dot(grid.points[p]) + d).abs() / grid.sigma[p]
    };
    let max = params.grow_max_sigmas;
    let mut heap: BinaryHeap<Reverse<(Key, u32, u32)>> = BinaryHeap::new();
    for (k, pixels) in seeds.iter().enumerate() {
        for &p in pixels {
            let r = residual(k, p as usize);
            if r <= max {
                heap.push(Reverse((Key(r), p, k as u32)));
            }
        }
    }
    let mut labels = vec![-1i32; w * h];
    while let Some(Reverse((key, p, k))) = heap.pop() {
        let p = p as usize;
        if labels[p] >= 0 {
            continue;
        }
        labels[p] = k as i32;
        let here = hops[p];
        let mut visit = |q: usize| {
            if labels[q] >= 0 {
                return;
            }
            if grid.depth[q] > 0.0 {
                let r = residual(k as usize, q);
                if r <= max {
                    heap.push(Reverse((Key(r), q as u32, k)));
                }
            } else if here < hole_px && (hops[q] == 0 || hops[q] > here + 1) {
                hops[q] = here + 1;
                heap.push(Reverse((key, q as u32, k)));
            }
        };
        for q in crate::init::neighbours4(p, w, h) {
            visit(q);
        }
    }
    labels
}

/// Per pixel, the chessboard distance to the nearest pixel where two regions touch. Neither
/// the image border nor pixels of no region count as a boundary: a wall cut by the border is
/// not thin, and noisy depth leaves isolated unlabelled pixels inside every plane.
fn distance_to_other_label(labels: &[i32], w: usize, h: usize) -> Vec<u32> {
    let touches = |p: usize| {
        let (x, l) = (p % w, labels[p]);
        let other = |q: usize| labels[q] >= 0 && labels[q] != l;
        l >= 0
            && ((x > 0 && other(p - 1))
                || (x + 1 < w && other(p + 1))
                || (p >= w && other(p - w))
                || (p + w < labels.len() && other(p + w)))
    };
    let mut dist: Vec<u32> = (0..labels.len())
        .map(|p| if touches(p) { 0 } else { u32::MAX })
        .collect();
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let mut d = dist[p];
            let mut look = |q: usize| d = d.min(dist[q].saturating_add(1));
            if x > 0 {
                look(p - 1);
            }
            if y > 0 {
                look(p - w);
                if x > 0 {
                    look(p - w - 1);
                }
                if x + 1 < w {
                    look(p - w + 1);
                }
            }
            dist[p] = d;
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let p = y * w + x;
            let mut d = dist[p];
            let mut look = |q: usize| d = d.min(dist[q].saturating_add(1));
            if x + 1 < w {
                look(p + 1);
            }
            if y + 1 < h {
                look(p + w);
                if x + 1 < w {
                    look(p + w + 1);
                }
                if x > 0 {
                    look(p + w - 1);
                }
            }
            dist[p] = d;
        }
    }
    dist
}

/// Whether a region's points span two directions clearly beyond the noise: a strip whose
/// points are nearly collinear in 3D (a face seen edge-on, a row of terraces of quantized
/// depth) fits planes of any tilt about its axis. The middle principal spread must exceed
/// three sigmas of the noise at its mean depth, measured on the unweighted moments.
fn wide_enough(stats: &Stats) -> bool {
    if stats.m.weight <= 0.0 {
        return false;
    }
    let mean = stats.m.mean();
    let cov =
        stats.m.outer * (1.0 / stats.m.weight) - crate::init::planes::plane_fit::outer(mean, mean);
    let (mut values, _) = crate::init::planes::plane_fit::symmetric_eigen(cov);
    values.sort_by(f64::total_cmp);
    // Weighted moments: the spread is a weighted one, fine for a yes/no on width.
    values[1].max(0.0).sqrt() >= 3.0 * stats.sigma_at_mean
}

/// The regions' planes refit on their pixels, and the pixels at least `core_px` from any
/// other label; regions whose core is smaller than `min_core` (slivers along creases, where
/// a row of cells that straddle the crease fits a plane between the two) are dropped.
pub(super) fn cores(
    grid: &Grid,
    labels: &[i32],
    core_px: u32,
    min_core: usize,
) -> (Vec<(DVec3, f64)>, Vec<Vec<u32>>) {
    let n = labels.iter().copied().max().map_or(0, |m| (m + 1) as usize);
    let mut stats = vec![Stats::default(); n];
    for (p, &l) in labels.iter().enumerate() {
        if l >= 0 {
            stats[l as usize].add(grid, p);
        }
    }
    let dist = distance_to_other_label(labels, grid.w, grid.h);
    let mut core = vec![Vec::new(); n];
    for (p, &l) in labels.iter().enumerate() {
        if l >= 0 && dist[p] >= core_px {
            core[l as usize].push(p as u32);
        }
    }
    let mut planes = Vec::new();
    let mut seeds = Vec::new();
    for (k, pixels) in core.into_iter().enumerate() {
        if pixels.len() < min_core || !wide_enough(&stats[k]) {
            continue;
        }
        if let Some((_, n, d)) = stats[k].fit() {
            planes.push((n, d));
            seeds.push(pixels);
        }
    }
    (planes, seeds)
}

/// Joins touching regions whose joint plane still fits (the greedy cell merging can leave
/// one surface in two pieces), best fit first; returns compact labels.
pub(super) fn merge_regions(grid: &Grid, labels: Vec<i32>, params: &InitParams) -> Vec<i32> {
    let n = labels.iter().copied().max().map_or(0, |m| (m + 1) as usize);
    if n == 0 {
        return labels;
    }
    let mut stats = vec![Stats::default(); n];
    for (p, &l) in labels.iter().enumerate() {
        if l >= 0 {
            stats[l as usize].add(grid, p);
        }
    }
    let mut touching = std::collections::BTreeSet::new();
    for p in 0..labels.len() {
        let (x, a) = (p % grid.w, labels[p]);
        if a < 0 {
            continue;
        }
        for q in [p + 1, p + grid.w] {
            if (q == p + 1 && x + 1 == grid.w) || q >= labels.len() {
                continue;
            }
            let b = labels[q];
            if b >= 0 && b != a {
                touching.insert((a.min(b) as usize, a.max(b) as usize));
            }
        }
    }
    let limit = params.merge_max_sigmas * params.merge_max_sigmas;
    let mut pairs: Vec<(f64, usize, usize)> = touching
        .into_iter()
        .filter_map(|(a, b)| {
            let (e, _) = stats[a].join(&stats[b])?;
            (e <= limit).then_some((e, a, b))
        })
        .collect();
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut uf = UnionFind::new(n);
    for (_, a, b) in pairs {
        let (ra, rb) = (uf.find(a), uf.find(b));
        if ra == rb {
            continue;
        }
        let Some((e, joint)) = stats[ra].join(&stats[rb]) else {
            continue;
        };
        if e <= limit {
            if let Some(r) = uf.union(ra, rb) {
                stats[r] = joint;
            }
        }
    }
    let mut compact = vec![-1i32; n];
    let mut next = 0;
    labels
        .iter()
        .map(|&l| {
            if l < 0 {
                return -1;
            }
            let r = uf.find(l as usize);
            if compact[r] < 0 {
                compact[r] = next;
                next += 1;
            }
            compact[r]
        })
        .collect()
}
