//! Hierarchical segmentation of one view into planar regions (paper 3.1, first paragraph):
//! coarse segments (the view's SAM-like masks, or the built-in Felzenszwalb-Huttenlocher
//! segmentation when it has none), then mean-shift on the normal prior inside each coarse
//! segment, then 4-connected components that never cross a depth jump, then a minimum area.
//! It owns pixels and labels only; plane parameters are `plane_fit`'s.

use glam::DVec3;

use super::ViewInput;
use crate::init::masks::felzenszwalb;
use crate::init::masks::meanshift::{mean_shift_modes, nearest_mode};
use crate::init::params::{DepthNoise, InitParams, SegmentationMethod};
use crate::init::sensor::cells;

/// Planar-region candidates of one view: `labels[pixel]` is the region index or -1.
#[derive(Clone, Debug, Default)]
pub struct Segmentation {
    pub labels: Vec<i32>,
    pub regions: Vec<SegRegion>,
    /// The depth noise model of this view (scaled to its measured spread when
    /// `InitParams::estimate_noise`), which plane fitting's tolerance follows.
    pub noise: DepthNoise,
}

#[derive(Clone, Debug, Default)]
pub struct SegRegion {
    /// Row-major pixel indices, ascending.
    pub pixels: Vec<u32>,
    /// The coarse segment it came from: the mask id, or the FH segment index + 1.
    pub segment: u32,
}

pub fn segment(input: &ViewInput, params: &InitParams) -> Segmentation {
    let min_area = (params.min_region_frac * input.pixel_count() as f64)
        .ceil()
        .max(1.0) as usize;
    if uses_cells(input.mask.is_some(), params) {
        let cells = cells::segment(&input.camera, &input.depth, params);
        // Cell regions are planes already; numbered from 1 as coarse segments.
        let coarse: Vec<i32> = cells.labels.iter().map(|&l| l.max(-1) + 1).collect();
        let mut seg = connected_regions(
            &cells.labels,
            &coarse,
            input,
            params.depth_jump_rel,
            min_area,
        );
        seg.noise = cells.noise;
        return seg;
    }
    let coarse = coarse_segments(input, params);
    let fine = subdivide_by_normals(&coarse, input, params);
    let mut seg = connected_regions(&fine, &coarse, input, params.depth_jump_rel, min_area);
    seg.noise = if params.estimate_noise {
        let s = cells::estimate_noise_scale(&input.camera, &input.depth, params);
        params.depth_noise.scaled(s)
    } else {
        params.depth_noise
    };
    seg
}

/// Whether a view is segmented by the depth-only planar cells (no masks and that method),
/// in which case it needs no normals.
pub fn uses_cells(has_mask: bool, params: &InitParams) -> bool {
    !has_mask && params.segmentation == SegmentationMethod::Cells
}

/// Whether a pixel has the priors every later step needs.
pub fn valid(input: &ViewInput, p: usize) -> bool {
    input.depth[p] > 0.0 && input.normals.get(p).is_some_and(|n| *n != DVec3::ZERO)
}

/// Coarse segment id per pixel (-1 where priors are missing): mask ids as they are (0, the
/// unlabelled area, is a segment too, so nothing unmasked is lost), else FH segments from 1.
fn coarse_segments(input: &ViewInput, params: &InitParams) -> Vec<i32> {
    match input.mask {
        Some(mask) => (0..input.pixel_count())
            .map(|p| if valid(input, p) { mask[p] as i32 } else { -1 })
            .collect(),
        None => felzenszwalb::segment(input, params),
    }
}

/// Fine label per pixel: one per (coarse segment, normal mode), -1 where invalid.
fn subdivide_by_normals(coarse: &[i32], input: &ViewInput, params: &InitParams) -> Vec<i32> {
    let n_coarse = coarse.iter().copied().max().unwrap_or(-1) + 1;
    let mut pixels_of: Vec<Vec<u32>> = vec![Vec::new(); n_coarse.max(0) as usize];
    for (p, &c) in coarse.iter().enumerate() {
        if c >= 0 {
            pixels_of[c as usize].push(p as u32);
        }
    }
    let mut fine = vec![-1i32; coarse.len()];
    let mut next = 0i32;
    for pixels in pixels_of.iter().filter(|p| !p.is_empty()) {
        let normals: Vec<DVec3> = pixels.iter().map(|&p| input.normals[p as usize]).collect();
        let modes = mean_shift_modes(
            &normals,
            params.mean_shift_bandwidth_deg,
            params.normal_bin_deg,
            params.mean_shift_max_iters,
        );
        for (&p, n) in pixels.iter().zip(&normals) {
            fine[p as usize] = next + nearest_mode(&modes, *n) as i32;
        }
        next += modes.len().max(1) as i32;
    }
    fine
}

/// Depth-continuity test shared with the built-in segmentation.
pub fn depth_continuous(a: f32, b: f32, jump_rel: f64) -> bool {
    ((a - b).abs() as f64) <= jump_rel * a.min(b) as f64
}

fn connected_regions(
    fine: &[i32],
    coarse: &[i32],
    input: &ViewInput,
    jump_rel: f64,
    min_area: usize,
) -> Segmentation {
    let (w, h) = (input.width as usize, input.height as usize);
    let mut labels = vec![-1i32; fine.len()];
    let mut seen = vec![false; fine.len()];
    let mut regions = Vec::new();
    let mut stack = Vec::new();
    for start in 0..fine.len() {
        if seen[start] || fine[start] < 0 {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut pixels = Vec::new();
        while let Some(p) = stack.pop() {
            pixels.push(p as u32);
            let mut visit = |q: usize| {
                // A pixel without depth (a filled hole) joins whatever surrounds it.
                let (dp, dq) = (input.depth[p], input.depth[q]);
                if !seen[q]
                    && fine[q] == fine[p]
                    && (dp <= 0.0 || dq <= 0.0 || depth_continuous(dp, dq, jump_rel))
                {
                    seen[q] = true;
                    stack.push(q);
                }
            };
            for q in super::neighbours4(p, w, h) {
                visit(q);
            }
        }
        if pixels.len() >= min_area {
            pixels.sort_unstable();
            let id = regions.len() as i32;
            for &p in &pixels {
                labels[p as usize] = id;
            }
            regions.push(SegRegion {
                segment: coarse[start].max(0) as u32,
                pixels,
            });
        }
    }
    Segmentation {
        labels,
        regions,
        noise: DepthNoise::default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::tests_support::flat_view;

    #[test]
    fn one_mask_with_two_normal_clusters_splits_into_two_regions() {
        // Left half faces +x, right half faces -z: one mask, as SAM gives for two walls.
        let (w, h) = (40u32, 30u32);
        let mut v = flat_view(w, h, 2.0);
        for p in 0..v.pixel_count() {
            v.normals[p] = if p % w as usize <= 19 {
                DVec3::X
            } else {
                -DVec3::Z
            };
        }
        let mask = vec![1u16; v.pixel_count()];
        v.mask = Some(&mask);
        let seg = segment(&v, &InitParams::default());
        assert_eq!(seg.regions.len(), 2);
        assert_eq!(seg.labels[0], seg.labels[19]);
        assert_ne!(seg.labels[19], seg.labels[20]);
    }

    #[test]
    fn a_depth_jump_separates_same_normal_pixels() {
        let (w, h) = (40u32, 30u32);
        let mut v = flat_view(w, h, 2.0);
        for p in 0..v.pixel_count() {
            if p / w as usize >= 15 {
                v.depth[p] = 3.0;
            }
        }
        let mask = vec![1u16; v.pixel_count()];
        v.mask = Some(&mask);
        let seg = segment(&v, &InitParams::default());
        assert_eq!(seg.regions.len(), 2);
    }

    #[test]
    fn regions_under_the_minimum_area_are_dropped() {
        let (w, h) = (100u32, 100u32);
        let mut v = flat_view(w, h, 2.0);
        let mut mask = vec![1u16; v.pixel_count()];
        // A 3x3 mask is 0.09% of the view, under the 0.2% default.
        for y in 10..13 {
            for x in 10..13 {
                mask[y * 100 + x] = 2;
            }
        }
        v.mask = Some(&mask);
        let seg = segment(&v, &InitParams::default());
        assert_eq!(seg.regions.len(), 1);
        assert_eq!(seg.labels[11 * 100 + 11], -1);
    }
}
