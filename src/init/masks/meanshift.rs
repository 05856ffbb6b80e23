//! Mean-shift clustering of unit normals (the second level of the paper's hierarchical
//! segmentation). It runs on a histogram of the sphere rather than on pixels: each occupied
//! cell is a weighted sample at the mean direction of its normals, so the cost depends on how
//! spread the normals are, not on how many pixels a mask has. Flat kernel of a given angular
//! bandwidth; seeds are all cells; converged seeds closer than the bandwidth are one mode.

use std::collections::HashMap;

use glam::DVec3;

/// One cluster centre on the sphere and the number of normals whose seed converged to it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mode {
    pub direction: DVec3,
    pub weight: f64,
}

/// Modes of `normals` (unit vectors; zero vectors are ignored), strongest first.
pub fn mean_shift_modes(
    normals: &[DVec3],
    bandwidth_deg: f64,
    bin_deg: f64,
    max_iters: usize,
) -> Vec<Mode> {
    let cells = histogram(normals, bin_deg.max(0.1).to_radians());
    if cells.is_empty() {
        return Vec::new();
    }
    let cos_bw = bandwidth_deg.to_radians().cos();
    let mut converged: Vec<Mode> = Vec::new();
    for &(seed, w) in &cells {
        let m = shift_to_mode(seed, &cells, cos_bw, max_iters);
        // Seeds that reach the same mode stop a little apart, so join within the bandwidth.
        match converged.iter_mut().find(|c| c.direction.dot(m) >= cos_bw) {
            Some(c) => {
                let total = c.weight + w;
                c.direction = (c.direction * c.weight + m * w).normalize();
                c.weight = total;
            }
            None => converged.push(Mode {
                direction: m,
                weight: w,
            }),
        }
    }
    converged.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    converged
}

/// Index of the mode nearest to `n` in angle.
pub fn nearest_mode(modes: &[Mode], n: DVec3) -> usize {
    let mut best = 0;
    let mut best_dot = f64::NEG_INFINITY;
    for (i, m) in modes.iter().enumerate() {
        let d = m.direction.dot(n);
        if d > best_dot {
            best_dot = d;
            best = i;
        }
    }
    best
}

fn histogram(normals: &[DVec3], cell: f64) -> Vec<(DVec3, f64)> {
    let mut bins: HashMap<[i32; 3], (DVec3, f64)> = HashMap::new();
    for n in normals {
        let len = n.length();
        // NaN lengths fail the comparison and are skipped too.
        if len.is_nan() || len <= 0.5 {
            continue;
        }
        let n = *n / len;
        // On the unit sphere a chord of length `cell` spans about `cell` radians.
        let key = [
            (n.x / cell).round() as i32,
            (n.y / cell).round() as i32,
            (n.z / cell).round() as i32,
        ];
        let e = bins.entry(key).or_insert((DVec3::ZERO, 0.0));
        e.0 += n;
        e.1 += 1.0;
    }
    let mut cells: Vec<(DVec3, f64)> = bins
        .into_values()
        .map(|(s, w)| (s.normalize(), w))
        .collect();
    // HashMap order is random; a fixed order makes the result reproducible.
    cells.sort_by(|a, b| {
        b.1.total_cmp(&a.1)
            .then(a.0.x.total_cmp(&b.0.x))
            .then(a.0.y.total_cmp(&b.0.y))
    });
    cells
}

fn shift_to_mode(seed: DVec3, cells: &[(DVec3, f64)], cos_bw: f64, max_iters: usize) -> DVec3 {
    let mut m = seed;
    for _ in 0..max_iters {
        let mut sum = DVec3::ZERO;
        for &(c, w) in cells {
            if c.dot(m) >= cos_bw {
                sum += c * w;
            }
        }
        let next = sum.normalize_or_zero();
        if next == DVec3::ZERO {
            break;
        }
        let moved = next.dot(m);
        m = next;
        if moved > 1.0 - 1e-10 {
            break;
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn jitter(rng: &mut ChaCha8Rng, n: DVec3, sigma_deg: f64) -> DVec3 {
        let s = sigma_deg.to_radians();
        let g = |rng: &mut ChaCha8Rng| {
            // Box-Muller: normal noise keeps the cluster shape realistic.
            let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        (n + DVec3::new(g(rng), g(rng), g(rng)) * s).normalize()
    }

    #[test]
    fn three_noisy_normal_clusters_give_three_modes_at_their_centres() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let centres = [DVec3::Z, DVec3::X, DVec3::new(0.0, -1.0, 1.0).normalize()];
        let counts = [3000, 2000, 1000];
        let mut normals = Vec::new();
        for (c, k) in centres.iter().zip(counts) {
            normals.extend((0..k).map(|_| jitter(&mut rng, *c, 4.0)));
        }
        let modes = mean_shift_modes(&normals, 12.0, 2.0, 30);
        assert_eq!(modes.len(), 3, "modes: {modes:?}");
        for (c, m) in centres.iter().zip(&modes) {
            let err = c.dot(m.direction).clamp(-1.0, 1.0).acos().to_degrees();
            assert!(err < 1.0, "mode {m:?} is {err} deg from {c}");
        }
        assert!(modes[0].weight > modes[1].weight && modes[1].weight > modes[2].weight);
    }

    #[test]
    fn clusters_closer_than_the_bandwidth_merge_into_one_mode() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let a = DVec3::Z;
        let b = DVec3::new(5f64.to_radians().sin(), 0.0, 5f64.to_radians().cos());
        let normals: Vec<DVec3> = (0..2000)
            .map(|i| jitter(&mut rng, if i % 2 == 0 { a } else { b }, 2.0))
            .collect();
        let modes = mean_shift_modes(&normals, 12.0, 2.0, 30);
        assert_eq!(modes.len(), 1);
    }

    #[test]
    fn nearest_mode_picks_the_smallest_angle() {
        let modes = [
            Mode {
                direction: DVec3::X,
                weight: 1.0,
            },
            Mode {
                direction: DVec3::Y,
                weight: 1.0,
            },
        ];
        assert_eq!(
            nearest_mode(&modes, DVec3::new(0.2, 0.9, 0.0).normalize()),
            1
        );
        assert_eq!(
            nearest_mode(&modes, DVec3::new(0.9, 0.2, 0.1).normalize()),
            0
        );
    }
}
