//! A smooth per-view correction of the depth prior, fitted to the planes that several views
//! agree on. Monocular depth is off by a scale per view and by a low-frequency warp across
//! the image; a global plane seen by many views averages those errors out, so the ratio
//! between its depth and the prior's, over the view, measures this view's error. We fit that
//! ratio as a bilinear grid (smoothness-regularized least squares) and multiply the prior by
//! it, which then also corrects the planes seen by this view alone (small box faces), whose
//! only other hope would be the per-view scale. (An addition to the paper, which fits planes
//! to the raw prior; it generalizes the scale-and-shift alignment of monocular depth.)

use glam::DVec2;

/// Correction factor on a grid of `nx` x `ny` nodes spanning the image, bilinear between.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthField {
    pub nx: usize,
    pub ny: usize,
    pub width: f64,
    pub height: f64,
    /// Row-major node values: the factor to multiply the prior by.
    pub values: Vec<f64>,
}

impl DepthField {
    pub fn at(&self, pixel: DVec2) -> f64 {
        let (i, j, fx, fy) = self.cell(pixel);
        let v = |a: usize, b: usize| self.values[b * self.nx + a];
        (1.0 - fy) * ((1.0 - fx) * v(i, j) + fx * v(i + 1, j))
            + fy * ((1.0 - fx) * v(i, j + 1) + fx * v(i + 1, j + 1))
    }

    fn cell(&self, pixel: DVec2) -> (usize, usize, f64, f64) {
        let gx = (pixel.x / self.width).clamp(0.0, 1.0) * (self.nx - 1) as f64;
        let gy = (pixel.y / self.height).clamp(0.0, 1.0) * (self.ny - 1) as f64;
        let (i, j) = (
            (gx as usize).min(self.nx - 2),
            (gy as usize).min(self.ny - 2),
        );
        (i, j, gx - i as f64, gy - j as f64)
    }

    /// Median of the node values: the view's overall scale correction.
    pub fn median(&self) -> f64 {
        let mut v = self.values.clone();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
}

/// Fits the field to samples (pixel, wanted factor). `smoothness` weighs the difference of
/// neighbouring nodes against the data, per sample and node; `min_samples` below which no
/// field is fitted (None). Samples more than `outlier` (relative) from the median are ignored.
pub fn fit(
    samples: &[(DVec2, f64)],
    width: f64,
    height: f64,
    grid: (usize, usize),
    smoothness: f64,
    min_samples: usize,
) -> Option<DepthField> {
    const OUTLIER: f64 = 0.1;
    if samples.len() < min_samples {
        return None;
    }
    let mut ratios: Vec<f64> = samples.iter().map(|s| s.1).collect();
    ratios.sort_by(f64::total_cmp);
    let median = ratios[ratios.len() / 2];
    let (nx, ny) = (grid.0.max(2), grid.1.max(2));
    let n = nx * ny;
    let mut field = DepthField {
        nx,
        ny,
        width,
        height,
        values: vec![median; n],
    };
    let mut ata = vec![0.0; n * n];
    let mut atb = vec![0.0; n];
    let mut used = 0usize;
    for &(p, r) in samples {
        if (r / median - 1.0).abs() > OUTLIER {
            continue;
        }
        used += 1;
        let (i, j, fx, fy) = field.cell(p);
        let w = [
            (j * nx + i, (1.0 - fx) * (1.0 - fy)),
            (j * nx + i + 1, fx * (1.0 - fy)),
            ((j + 1) * nx + i, (1.0 - fx) * fy),
            ((j + 1) * nx + i + 1, fx * fy),
        ];
        for &(a, wa) in &w {
            atb[a] += wa * r;
            for &(b, wb) in &w {
                ata[a * n + b] += wa * wb;
            }
        }
    }
    if used < min_samples {
        return None;
    }
    let lambda = smoothness * used as f64 / n as f64;
    // A weak pull of every node toward the median keeps nodes without samples defined.
    let ridge = 1e-3 * used as f64 / n as f64;
    for j in 0..ny {
        for i in 0..nx {
            let a = j * nx + i;
            ata[a * n + a] += ridge;
            atb[a] += ridge * median;
            for b in [(i + 1 < nx).then(|| a + 1), (j + 1 < ny).then(|| a + nx)]
                .into_iter()
                .flatten()
            {
                ata[a * n + a] += lambda;
                ata[b * n + b] += lambda;
                ata[a * n + b] -= lambda;
                ata[b * n + a] -= lambda;
            }
        }
    }
    field.values = solve(ata, atb, n)?;
    Some(field)
}

/// Gaussian elimination with partial pivoting on a dense n x n system (n is tens).
fn solve(mut a: Vec<f64>, mut b: Vec<f64>, n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let pivot =
            (col..n).max_by(|&x, &y| a[x * n + col].abs().total_cmp(&a[y * n + col].abs()))?;
        if a[pivot * n + col].abs() < 1e-12 {
            return None;
        }
        if pivot != col {
            for k in 0..n {
                a.swap(pivot * n + k, col * n + k);
            }
            b.swap(pivot, col);
        }
        for row in col + 1..n {
            let f = a[row * n + col] / a[col * n + col];
            if f != 0.0 {
                for k in col..n {
                    a[row * n + k] -= f * a[col * n + k];
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row * n + k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row * n + row];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_smooth_ratio_across_the_image_is_recovered() {
        let truth = |p: DVec2| 0.97 + 0.04 * p.x / 320.0 - 0.02 * p.y / 240.0;
        let samples: Vec<(DVec2, f64)> = (0..240)
            .step_by(3)
            .flat_map(|y| {
                (0..320)
                    .step_by(3)
                    .map(move |x| crate::model::geometry::pixel_centre(x, y))
            })
            .map(|p| (p, truth(p)))
            .collect();
        let f = fit(&samples, 320.0, 240.0, (6, 5), 0.05, 100).unwrap();
        for p in [
            DVec2::new(10.0, 10.0),
            DVec2::new(160.0, 120.0),
            DVec2::new(310.0, 230.0),
        ] {
            assert!(
                (f.at(p) - truth(p)).abs() < 2e-3,
                "at {p}: {} vs {}",
                f.at(p),
                truth(p)
            );
        }
    }

    #[test]
    fn too_few_samples_give_no_field() {
        assert!(fit(&[(DVec2::ZERO, 1.0); 5], 320.0, 240.0, (6, 5), 0.05, 100).is_none());
    }
}
