//! Depth-only plane segmentation of one view, for views without masks (the built-in stand-in
//! for SAM on real RGB-D frames), after PEAC (Feng et al., ICRA 2014):
//! 1. the image is cut into square cells; a cell with enough depth whose points lie on one
//!    plane within the noise model is a planar cell;
//! 2. planar cells are merged agglomeratively, lowest error first, each with the neighbour
//!    whose joint plane fits best, while that plane explains the points within
//!    `merge_max_sigmas` of each point's own depth noise (weights 1 / sigma(z)^2, so a floor
//!    seen from 1 to 5 m is one plane although its far end is 25 times noisier);
//! 3. the resulting planes grow pixel by pixel from their inner cells, cheapest pixel first
//!    (a priority flood on the distance to the plane in sigmas), so that where two planes meet
//!    each pixel goes to the plane it lies closest to and the boundary follows the crease;
//! 4. touching regions whose joint plane still fits are merged;
//! 5. the regions' planes are refit, regions with no core (slivers along creases) dropped, and
//!    the flood runs again from the cores.
//!
//! The noise model is scaled per view by the spread measured in its flattest cells
//! (`estimate_noise_scale`), so sensors and depth networks of other quality need no retuning.
//! It owns labels only; world-space plane parameters are `plane_fit`'s.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use glam::DVec3;

use super::flood::{cores, grow, inner_cell_pixels, merge_regions};
use crate::init::integral::{view_table, PointIntegral};
use crate::init::params::{DepthNoise, InitParams};
use crate::init::planes::plane_fit::Moments;
use crate::scene::Camera;

/// Labels (plane index per pixel, -1 for none) and the noise model the view was judged by.
pub struct CellSegmentation {
    pub labels: Vec<i32>,
    pub noise: DepthNoise,
}

/// An f64 that orders totally, for the heaps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Key(pub(super) f64);
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Key {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// One view's points and what every step reads of them.
pub(super) struct Grid<'a> {
    pub(super) w: usize,
    pub(super) h: usize,
    pub(super) cell: usize,
    pub(super) depth: &'a [f32],
    pub(super) points: Vec<DVec3>,
    pub(super) sigma: Vec<f64>,
}

impl Grid<'_> {
    pub(super) fn cols(&self) -> usize {
        self.w / self.cell
    }
    pub(super) fn rows(&self) -> usize {
        self.h / self.cell
    }
    pub(super) fn cell_pixels(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        let (cx, cy) = (c % self.cols(), c / self.cols());
        let (x0, y0) = (cx * self.cell, cy * self.cell);
        (y0..y0 + self.cell)
            .flat_map(move |y| (x0..x0 + self.cell).map(move |x| y * self.w + x))
            .filter(|&p| self.depth[p] > 0.0)
    }
}

/// Per cell, the ratio of its points' RMS distance to their plane over the model's sigma at
/// its mean depth (None for cells with too little depth), from the summed-area table.
fn cell_ratios(
    table: &PointIntegral,
    cell: usize,
    model: &DepthNoise,
    min_valid: f64,
) -> Vec<Option<(f64, f64)>> {
    let (cols, rows) = (table.width() / cell, table.height() / cell);
    (0..cols * rows)
        .map(|c| {
            let (x0, y0) = ((c % cols) * cell, (c / cols) * cell);
            let m = table.rect(x0, y0, x0 + cell, y0 + cell);
            if m.weight < (min_valid * (cell * cell) as f64).max(3.0) {
                return None;
            }
            let (_, _, rms) = m.plane_fast()?;
            let z = m.mean().z;
            Some((rms / model.sigma(z), z))
        })
        .collect()
}

/// The factor by which this view's depth is noisier than `model`: the lower quartile of the
/// cells' RMS over sigma (most cells of an indoor view are planar; the lower quartile keeps
/// creases and clutter out), clamped to [1, 8]. The model is a floor: a cell of quantized
/// sensor depth often lies within one disparity level, so its RMS says little about the
/// terraces that a larger region spans. 1 when no cell has depth.
pub fn estimate_noise_scale(camera: &Camera, depth: &[f32], params: &InitParams) -> f64 {
    scale_from_table(&view_table(camera, depth).1, params)
}

fn scale_from_table(table: &PointIntegral, params: &InitParams) -> f64 {
    let cell = params.cell_size(table.width() as u32);
    let mut ratios: Vec<f64> = cell_ratios(table, cell, &params.depth_noise, params.cell_min_valid)
        .into_iter()
        .flatten()
        .map(|(r, _)| r)
        .collect();
    if ratios.is_empty() {
        return 1.0;
    }
    ratios.sort_by(f64::total_cmp);
    ratios[ratios.len() / 4].clamp(1.0, 8.0)
}

pub fn segment(camera: &Camera, depth: &[f32], params: &InitParams) -> CellSegmentation {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let (points, table) = view_table(camera, depth);
    let noise = if params.estimate_noise {
        params.depth_noise.scaled(scale_from_table(&table, params))
    } else {
        params.depth_noise
    };
    let sigma: Vec<f64> = depth.iter().map(|&z| noise.sigma(z as f64)).collect();
    let grid = Grid {
        w,
        h,
        cell: params.cell_size(w as u32),
        depth,
        points,
        sigma,
    };
    let cells = planar_cells(&grid, &table, &noise, params);
    let min_area = (params.min_region_frac * (w * h) as f64).ceil().max(1.0);
    let seeds = merge_cells(&grid, &cells, params, min_area);
    let planes: Vec<(DVec3, f64)> = seeds.iter().map(|(_, n, d)| (*n, *d)).collect();
    let labels = grow(&grid, &planes, &inner_cell_pixels(&grid, &seeds), params);
    let labels = merge_regions(&grid, labels, params);
    // A second flood from the regions' cores with their refit planes: slivers go, and each
    // boundary settles against planes fitted to whole regions rather than to cells.
    let core_px = grid.cell.max(2) as u32;
    let (planes, seeds) = cores(&grid, &labels, core_px, (min_area / 4.0).ceil() as usize);
    let labels = grow(&grid, &planes, &seeds, params);
    CellSegmentation { labels, noise }
}

/// A planar cell's statistics.
#[derive(Clone, Copy)]
struct Cell {
    normal: DVec3,
    /// Expected spread of its normal (radians) from the noise and its metric size.
    normal_spread: f64,
}

fn planar_cells(
    grid: &Grid,
    table: &PointIntegral,
    noise: &DepthNoise,
    params: &InitParams,
) -> Vec<Option<Cell>> {
    let cell = grid.cell;
    let cols = grid.cols();
    (0..cols * grid.rows())
        .map(|c| {
            let (x0, y0) = ((c % cols) * cell, (c / cols) * cell);
            let m = table.rect(x0, y0, x0 + cell, y0 + cell);
            if m.weight < (params.cell_min_valid * (cell * cell) as f64).max(3.0) {
                return None;
            }
            let (normal, _, rms) = m.plane_fast()?;
            let z = m.mean().z;
            if rms > params.cell_max_sigmas * noise.sigma(z) {
                return None;
            }
            // Slope error of a least-squares plane over N points spread over a square of
            // side L: sigma sqrt(12) / (L sqrt(N)).
            let side = (m.outer.x_axis.x / m.weight - m.mean().x.powi(2))
                .max(1e-12)
                .sqrt()
                * 12f64.sqrt();
            let normal_spread = noise.sigma(z) * 12f64.sqrt() / (side * m.weight.sqrt());
            Some(Cell {
                normal,
                normal_spread,
            })
        })
        .collect()
}

/// Weighted moments (w = 1 / sigma^2) and the point count of a set of pixels.
#[derive(Clone, Copy, Default)]
pub(super) struct Stats {
    pub(super) m: Moments,
    pub(super) count: f64,
    /// Sum of each point's sigma, for the mean noise level.
    sigma_sum: f64,
    pub(super) sigma_at_mean: f64,
}

impl Stats {
    /// Pixels without depth (filled holes) add nothing.
    pub(super) fn add(&mut self, grid: &Grid, p: usize) {
        if grid.depth[p] <= 0.0 {
            return;
        }
        let s = grid.sigma[p];
        self.m.add(grid.points[p], 1.0 / (s * s));
        self.count += 1.0;
        self.sigma_sum += s;
        self.sigma_at_mean = self.sigma_sum / self.count;
    }

    fn merged(&self, other: &Stats) -> Stats {
        let mut m = self.m;
        m.merge(&other.m);
        let count = self.count + other.count;
        let sigma_sum = self.sigma_sum + other.sigma_sum;
        Stats {
            m,
            count,
            sigma_sum,
            sigma_at_mean: sigma_sum / count.max(1.0),
        }
    }

    /// Mean squared distance to the joint plane in units of each point's sigma, and the plane.
    pub(super) fn fit(&self) -> Option<(f64, DVec3, f64)> {
        let (n, d, rms) = self.m.plane_fast()?;
        Some((rms * rms * self.m.weight / self.count, n, d))
    }

    /// The error of joining `other` to `self`: the larger of the joint plane's error and each
    /// part's own error against that plane. The joint error alone would let a huge floor
    /// swallow a strip of the wall beside it, since the strip's residuals are averaged over
    /// all of the floor's points.
    pub(super) fn join(&self, other: &Stats) -> Option<(f64, Stats)> {
        let joint = self.merged(other);
        let (e, n, d) = joint.fit()?;
        let part = |s: &Stats| s.m.mean_sq_distance(n, d) * s.m.weight / s.count.max(1.0);
        Some((e.max(part(self)).max(part(other)), joint))
    }
}

struct Node {
    stats: Stats,
    cells: Vec<u32>,
    neighbours: Vec<u32>,
    alive: bool,
}

/// Agglomerative merging of the planar cells (PEAC's AHC): per region, its cells and plane.
fn merge_cells(
    grid: &Grid,
    cells: &[Option<Cell>],
    params: &InitParams,
    min_area: f64,
) -> Vec<(Vec<u32>, DVec3, f64)> {
    let cols = grid.cols();
    let rows = grid.rows();
    let limit = params.merge_max_sigmas * params.merge_max_sigmas;
    let mut nodes: Vec<Node> = Vec::with_capacity(2 * cells.len());
    let mut node_of_cell = vec![u32::MAX; cells.len()];
    for (c, cell) in cells.iter().enumerate() {
        if cell.is_none() {
            continue;
        }
        let mut stats = Stats::default();
        for p in grid.cell_pixels(c) {
            stats.add(grid, p);
        }
        node_of_cell[c] = nodes.len() as u32;
        nodes.push(Node {
            stats,
            cells: vec![c as u32],
            neighbours: Vec::new(),
            alive: true,
        });
    }
    let link = |a: &Cell, b: &Cell| {
        let spread = 3.0 * a.normal_spread.max(b.normal_spread);
        let limit = params
            .cell_link_angle_deg
            .to_radians()
            .max(spread)
            .min(1.05);
        a.normal.dot(b.normal).abs() >= limit.cos()
    };
    for c in 0..cells.len() {
        let Some(a) = &cells[c] else { continue };
        let (x, y) = (c % cols, c / cols);
        let mut right_and_down = Vec::new();
        if x + 1 < cols {
            right_and_down.push(c + 1);
        }
        if y + 1 < rows {
            right_and_down.push(c + cols);
        }
        for o in right_and_down {
            if let Some(b) = &cells[o] {
                if link(a, b) {
                    let (na, nb) = (node_of_cell[c], node_of_cell[o]);
                    nodes[na as usize].neighbours.push(nb);
                    nodes[nb as usize].neighbours.push(na);
                }
            }
        }
    }
    let mut heap: BinaryHeap<Reverse<(Key, u32)>> = nodes
        .iter()
        .enumerate()
        .filter_map(|(i, n)| n.stats.fit().map(|(e, _, _)| Reverse((Key(e), i as u32))))
        .collect();
    let mut retired = Vec::new();
    while let Some(Reverse((_, a))) = heap.pop() {
        let a = a as usize;
        if !nodes[a].alive {
            continue;
        }
        let best = nodes[a]
            .neighbours
            .iter()
            .filter(|&&b| nodes[b as usize].alive)
            .filter_map(|&b| {
                let (e, s) = nodes[a].stats.join(&nodes[b as usize].stats)?;
                Some((e, b as usize, s))
            })
            .min_by(|x, y| x.0.total_cmp(&y.0));
        match best {
            Some((e, b, stats)) if e <= limit => {
                let c = nodes.len() as u32;
                nodes[a].alive = false;
                nodes[b].alive = false;
                let mut neighbours: Vec<u32> = nodes[a]
                    .neighbours
                    .iter()
                    .chain(&nodes[b].neighbours)
                    .copied()
                    .filter(|&x| x as usize != a && x as usize != b && nodes[x as usize].alive)
                    .collect();
                neighbours.sort_unstable();
                neighbours.dedup();
                for &x in &neighbours {
                    let list = &mut nodes[x as usize].neighbours;
                    list.retain(|&y| y as usize != a && y as usize != b);
                    list.push(c);
                }
                let mut member_cells = std::mem::take(&mut nodes[a].cells);
                member_cells.append(&mut nodes[b].cells);
                nodes.push(Node {
                    stats,
                    cells: member_cells,
                    neighbours,
                    alive: true,
                });
                heap.push(Reverse((Key(e), c)));
            }
            _ => {
                nodes[a].alive = false;
                let neighbours = std::mem::take(&mut nodes[a].neighbours);
                for x in neighbours {
                    nodes[x as usize].neighbours.retain(|&y| y as usize != a);
                }
                retired.push(a);
            }
        }
    }
    let mut seeds = Vec::new();
    for i in retired {
        if nodes[i].stats.count < min_area || nodes[i].cells.len() < 3 {
            continue;
        }
        if let Some((_, n, d)) = nodes[i].stats.fit() {
            seeds.push((std::mem::take(&mut nodes[i].cells), n, d));
        }
    }
    seeds
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::geometry::Plane;
    use crate::scene::Intrinsics;
    use rand::{Rng, SeedableRng};

    /// Depth of a camera at the origin looking along +z into a corner: a floor below, a
    /// wall ahead and a wall on the right, with Kinect-like noise and 5 mm steps.
    fn corner_depth(camera: &Camera, seed: u64) -> Vec<f32> {
        let planes = [
            // The floor 0.6 m below (y down) from row 88, the wall 3 m ahead, the wall 1 m to
            // the right from column 126.
            (DVec3::new(0.0, -1.0, 0.0), 0.6),
            (DVec3::new(0.0, 0.0, -1.0), 3.0),
            (DVec3::new(-1.0, 0.0, 0.0), 1.0),
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let k = camera.intrinsics;
        (0..k.pixel_count())
            .map(|p| {
                let px = crate::model::geometry::pixel_centre_at(p, k.width as usize);
                let ray = camera.ray_camera(px);
                let z = planes
                    .iter()
                    .filter_map(|&(n, d)| {
                        let t = Plane::new(n, d).ray_param(DVec3::ZERO, ray)?;
                        (t > 0.0).then_some(t)
                    })
                    .fold(f64::INFINITY, f64::min);
                let noisy = z + 1.425e-3 * z * z * (rng.random::<f64>() * 2.0 - 1.0) * 1.7;
                ((noisy / 0.005).round() * 0.005) as f32
            })
            .collect()
    }

    #[test]
    fn a_noisy_corner_segments_into_its_three_planes() {
        let camera = Camera::new(Intrinsics::from_fov(160, 120, 60.0), glam::DMat4::IDENTITY);
        let depth = corner_depth(&camera, 2);
        let params = InitParams::default();
        let seg = segment(&camera, &depth, &params);
        let n = seg.labels.iter().copied().max().unwrap() + 1;
        assert_eq!(n, 3, "{n} regions");
        let labelled = seg.labels.iter().filter(|&&l| l >= 0).count();
        assert!(
            labelled as f64 > 0.9 * depth.len() as f64,
            "{labelled} labelled"
        );
        // One label per surface, at the centre of each.
        let at = |x: usize, y: usize| seg.labels[y * 160 + x];
        assert_ne!(at(60, 110), at(60, 50));
        assert_ne!(at(150, 50), at(60, 50));
    }
}
