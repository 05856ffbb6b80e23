//! The built-in stand-in for SAM masks: Felzenszwalb-Huttenlocher graph segmentation (IJCV
//! 2004) on the 8-connected pixel grid, with an edge weight that mixes the normal angle, the
//! relative depth jump and (weakly) the colour difference. Used only for views without
//! masks, so that any posed RGB-D dataset initializes; `segment` subdivides its output by
//! normals exactly as it does masks.

use crate::init::params::InitParams;
use crate::init::segment::valid;
use crate::init::unionfind::UnionFind;
use crate::init::ViewInput;

/// Coarse segment per pixel, numbered from 1 (-1 where priors are missing).
pub fn segment(input: &ViewInput, params: &InitParams) -> Vec<i32> {
    let (w, h) = (input.width as usize, input.height as usize);
    let mut edges = grid_edges(input, params, w, h);
    edges.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));

    let n = w * h;
    let mut uf = UnionFind::new(n);
    // Internal difference of each component: the largest MST edge inside it (the paper's Int).
    let mut internal = vec![0f32; n];
    let k = params.fh_k as f32;
    for &(weight, a, b) in &edges {
        let (ra, rb) = (uf.find(a as usize), uf.find(b as usize));
        if ra == rb {
            continue;
        }
        let ta = internal[ra] + k / uf.size_of(ra) as f32;
        let tb = internal[rb] + k / uf.size_of(rb) as f32;
        if weight <= ta.min(tb) {
            if let Some(r) = uf.union(ra, rb) {
                internal[r] = weight.max(internal[ra]).max(internal[rb]);
            }
        }
    }

    let mut id_from_root = vec![-1i32; n];
    let mut next = 1;
    (0..n)
        .map(|p| {
            if !valid(input, p) {
                return -1;
            }
            let r = uf.find(p);
            if id_from_root[r] < 0 {
                id_from_root[r] = next;
                next += 1;
            }
            id_from_root[r]
        })
        .collect()
}

fn grid_edges(input: &ViewInput, params: &InitParams, w: usize, h: usize) -> Vec<(f32, u32, u32)> {
    let has_rgb = input.rgb.len() >= 3 * w * h;
    let weight = |a: usize, b: usize| -> f32 {
        let cos = input.normals[a].dot(input.normals[b]).clamp(-1.0, 1.0);
        let (da, db) = (input.depth[a], input.depth[b]);
        let jump = ((da - db).abs() / da.min(db)) as f64;
        let colour = if has_rgb {
            let d: f64 = (0..3)
                .map(|c| {
                    let x = input.rgb[3 * a + c] as f64 - input.rgb[3 * b + c] as f64;
                    x * x
                })
                .sum();
            d.sqrt() / (255.0 * 3f64.sqrt())
        } else {
            0.0
        };
        (params.fh_normal_weight * cos.acos()
            + params.fh_depth_weight * jump
            + params.fh_colour_weight * colour) as f32
    };
    let mut edges = Vec::with_capacity(4 * w * h);
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if !valid(input, p) {
                continue;
            }
            let mut push = |q: usize| {
                if valid(input, q) {
                    edges.push((weight(p, q), p as u32, q as u32));
                }
            };
            if x + 1 < w {
                push(p + 1);
            }
            if y + 1 < h {
                push(p + w);
                if x + 1 < w {
                    push(p + w + 1);
                }
                if x > 0 {
                    push(p + w - 1);
                }
            }
        }
    }
    edges
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::tests_support::flat_view;
    use glam::DVec3;

    #[test]
    fn a_normal_crease_and_a_depth_jump_bound_segments() {
        let (w, h) = (60u32, 40u32);
        let mut v = flat_view(w, h, 2.0);
        for p in 0..v.pixel_count() {
            let (x, y) = (p % 60, p / 60);
            if x >= 30 {
                v.normals[p] = DVec3::X;
            }
            if x < 30 && y >= 20 {
                v.depth[p] = 2.6;
            }
        }
        let labels = segment(&v, &InitParams::default());
        let at = |x: usize, y: usize| labels[y * 60 + x];
        assert_eq!(at(0, 0), at(29, 19));
        assert_ne!(at(0, 0), at(0, 39));
        assert_ne!(at(0, 0), at(59, 0));
        assert_eq!(at(30, 0), at(59, 39));
    }
}
