//! Region borders at pixel accuracy. The sensor path grows regions from 10 px cells, and near
//! a border a cell's pixels follow the cell grid, not the depth edge: the overlays show a
//! saw-tooth along creases, chairs and curtains. Here every pixel within a band of a region
//! border (its own label, a neighbour's or none) goes to the plane among the regions around
//! it that its own depth fits best, within `max_sigmas` of the view's depth noise, or to no
//! plane when none fits; pixels without depth near the image edge (a depth camera's
//! unregistered strip) are left out instead of filled. Labels only: the caller refits.

use glam::DVec3;

use crate::init::params::DepthNoise;
use crate::init::planes::plane_fit::{back_project, RegionFit};
use crate::init::segment::Segmentation;
use crate::init::ViewInput;

/// How many pixels changed, for the report and the tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BorderChanges {
    pub moved: usize,
    pub dropped: usize,
    pub added: usize,
}

/// Reassigns the border band's pixels of `seg` (see the module doc). `fits[r]` is region r's
/// plane where it is planar; `band` the band's half width in pixels.
pub fn refine(
    input: &ViewInput,
    seg: &mut Segmentation,
    fits: &[Option<&RegionFit>],
    noise: &DepthNoise,
    band: usize,
    max_sigmas: f64,
) -> BorderChanges {
    let (w, h) = (input.width as usize, input.height as usize);
    let old = seg.labels.clone();
    let distance = distance_to_border(&old, w, h, band);
    let band_i = band as isize;
    let half = (band_i / 2).max(1);
    // Where to look for the regions around a pixel: itself, and eight directions at half the
    // band and at the band.
    let mut offsets = vec![(0isize, 0isize)];
    for r in [half, band_i] {
        for (dx, dy) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            offsets.push((dx * r, dy * r));
        }
    }
    let mut changes = BorderChanges::default();
    let mut labels = old.clone();
    for p in 0..w * h {
        if distance[p] > band as u16 {
            continue;
        }
        let (x, y) = ((p % w) as isize, (p / w) as isize);
        let z = input.depth[p] as f64;
        if z <= 0.0 {
            // A hole the flood filled is kept inside a region, but not at the image's edge,
            // where it is the depth camera's unregistered strip.
            let near_edge =
                x < band_i || y < band_i || x >= w as isize - band_i || y >= h as isize - band_i;
            if near_edge && old[p] >= 0 {
                labels[p] = -1;
                changes.dropped += 1;
            }
            continue;
        }
        let point: DVec3 = back_project(&input.camera, x as u32, y as u32, z);
        let sigma = noise.sigma(z).max(1e-4);
        let mut best: Option<(f64, i32)> = None;
        for &(dx, dy) in &offsets {
            let (qx, qy) = (x + dx, y + dy);
            if qx < 0 || qy < 0 || qx >= w as isize || qy >= h as isize {
                continue;
            }
            let l = old[qy as usize * w + qx as usize];
            let Some(fit) = usize::try_from(l)
                .ok()
                .and_then(|r| fits.get(r).copied().flatten())
            else {
                continue;
            };
            let r = fit.plane.signed_distance(point).abs() / sigma;
            if best.is_none_or(|(b, _)| r < b) {
                best = Some((r, l));
            }
        }
        let own_planar = usize::try_from(old[p])
            .ok()
            .is_some_and(|r| fits.get(r).copied().flatten().is_some());
        let next = match best {
            Some((r, l)) if r <= max_sigmas => l,
            // A pixel of a non-planar region keeps it unless a plane fits it.
            _ if old[p] >= 0 && !own_planar => old[p],
            _ => -1,
        };
        if next != old[p] {
            labels[p] = next;
            match (old[p] >= 0, next >= 0) {
                (true, true) => changes.moved += 1,
                (true, false) => changes.dropped += 1,
                _ => changes.added += 1,
            }
        }
    }
    for region in &mut seg.regions {
        region.pixels.clear();
    }
    for (p, &l) in labels.iter().enumerate() {
        if let Some(region) = usize::try_from(l).ok().and_then(|r| seg.regions.get_mut(r)) {
            region.pixels.push(p as u32);
        }
    }
    // A region that lost every pixel goes, and the labels are renumbered.
    let mut new_from_old = vec![-1i32; seg.regions.len()];
    let mut next = 0;
    for (r, region) in seg.regions.iter().enumerate() {
        if !region.pixels.is_empty() {
            new_from_old[r] = next;
            next += 1;
        }
    }
    seg.regions.retain(|r| !r.pixels.is_empty());
    for l in &mut labels {
        if *l >= 0 {
            *l = new_from_old[*l as usize];
        }
    }
    seg.labels = labels;
    changes
}

/// City-block distance of each pixel to the nearest pixel whose 4-neighbour has another
/// label, capped at `cap + 1` (two passes).
fn distance_to_border(labels: &[i32], w: usize, h: usize, cap: usize) -> Vec<u16> {
    let far = (cap + 1).min(u16::MAX as usize) as u16;
    let mut d = vec![far; w * h];
    for p in 0..w * h {
        if crate::init::neighbours4(p, w, h).any(|q| labels[q] != labels[p]) {
            d[p] = 0;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x > 0 {
                d[p] = d[p].min(d[p - 1].saturating_add(1));
            }
            if y > 0 {
                d[p] = d[p].min(d[p - w].saturating_add(1));
            }
        }
    }
    for y in (0..h).rev() {
        for x in (0..w).rev() {
            let p = y * w + x;
            if x + 1 < w {
                d[p] = d[p].min(d[p + 1].saturating_add(1));
            }
            if y + 1 < h {
                d[p] = d[p].min(d[p + w].saturating_add(1));
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::segment::SegRegion;
    use crate::init::tests_support::flat_view;
    use crate::model::geometry::Plane;

    /// A wall at 2 m whose right third steps back to 2.3 m, labelled with the step 4 px too
    /// far right (as a cell grid would): the border pixels go to the plane their depth fits.
    #[test]
    fn border_pixels_follow_the_depth_edge_not_the_labels() {
        let (w, h) = (60u32, 20u32);
        let mut v = flat_view(w, h, 2.0);
        for p in 0..v.pixel_count() {
            if p % 60 >= 40 {
                v.depth[p] = 2.3;
            }
        }
        let labels: Vec<i32> = (0..v.pixel_count())
            .map(|p| i32::from(p % 60 >= 44))
            .collect();
        let mut seg = Segmentation {
            regions: (0..2)
                .map(|r| SegRegion {
                    pixels: (0..v.pixel_count() as u32)
                        .filter(|&p| labels[p as usize] == r)
                        .collect(),
                    segment: r as u32,
                })
                .collect(),
            labels,
            noise: DepthNoise::default(),
        };
        let near = RegionFit {
            plane: Plane::new(-DVec3::Z, 2.0),
            inliers: vec![],
            inlier_ratio: 1.0,
            rms_m: 0.0,
        };
        let far = RegionFit {
            plane: Plane::new(-DVec3::Z, 2.3),
            inliers: vec![],
            inlier_ratio: 1.0,
            rms_m: 0.0,
        };
        let changes = refine(
            &v,
            &mut seg,
            &[Some(&near), Some(&far)],
            &DepthNoise::default(),
            6,
            2.5,
        );
        for y in 0..20 {
            for x in 0..60 {
                assert_eq!(seg.labels[y * 60 + x], i32::from(x >= 40), "pixel {x},{y}");
            }
        }
        assert_eq!(changes.moved, 4 * 20);
        assert_eq!(seg.regions[1].pixels.len(), 20 * 20);
    }
}
