//! Adam (3DGS's settings: beta 0.9 / 0.999, eps 1e-15) on flat f32 parameter arrays, with state
//! that follows the Gaussians through densification (`select`, `extend`).

/// Moments of one parameter group, `width` floats per Gaussian (or per plane).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Adam {
    pub width: usize,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

use rayon::prelude::*;

const B1: f32 = 0.9;
const B2: f32 = 0.999;
const EPS: f32 = 1e-15;

impl Adam {
    pub fn new(width: usize, count: usize) -> Self {
        Adam {
            width,
            m: vec![0.0; width * count],
            v: vec![0.0; width * count],
        }
    }

    /// One update at step `t` (1-based); `lr(i)` gives the rate of element i.
    pub fn step(
        &mut self,
        params: &mut [f32],
        grads: &[f32],
        t: u32,
        lr: impl Fn(usize) -> f32 + Sync,
    ) {
        let c1 = 1.0 - B1.powi(t as i32);
        let c2 = 1.0 - B2.powi(t as i32);
        let len = params.len().min(grads.len());
        // In chunks on the rayon pool: a step updates a few million floats.
        const CHUNK: usize = 1 << 14;
        params[..len]
            .par_chunks_mut(CHUNK)
            .zip(self.m[..len].par_chunks_mut(CHUNK))
            .zip(self.v[..len].par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, ((p, m), v))| {
                for (k, ((p, m), v)) in p.iter_mut().zip(m).zip(v).enumerate() {
                    let i = c * CHUNK + k;
                    let g = if grads[i].is_finite() { grads[i] } else { 0.0 };
                    *m = B1 * *m + (1.0 - B1) * g;
                    *v = B2 * *v + (1.0 - B2) * g * g;
                    *p -= lr(i) * (*m / c1) / ((*v / c2).sqrt() + EPS);
                }
            });
    }

    /// The state of the items at `old_from_new`, in that order.
    pub fn select(&self, old_from_new: &[usize]) -> Adam {
        let w = self.width;
        let pick = |s: &[f32]| -> Vec<f32> {
            old_from_new
                .iter()
                .flat_map(|&g| s[g * w..(g + 1) * w].iter().copied())
                .collect()
        };
        Adam {
            width: w,
            m: pick(&self.m),
            v: pick(&self.v),
        }
    }
}

/// Adam in f64 for the few plane parameters.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Adam64 {
    pub m: Vec<f64>,
    pub v: Vec<f64>,
}

impl Adam64 {
    pub fn new(len: usize) -> Self {
        Adam64 {
            m: vec![0.0; len],
            v: vec![0.0; len],
        }
    }

    pub fn step(&mut self, params: &mut [f64], grads: &[f64], t: u32, lr: impl Fn(usize) -> f64) {
        let c1 = 1.0 - 0.9f64.powi(t as i32);
        let c2 = 1.0 - 0.999f64.powi(t as i32);
        for i in 0..params.len() {
            let g = if grads[i].is_finite() { grads[i] } else { 0.0 };
            self.m[i] = 0.9 * self.m[i] + 0.1 * g;
            self.v[i] = 0.999 * self.v[i] + 0.001 * g * g;
            params[i] -= lr(i) * (self.m[i] / c1) / ((self.v[i] / c2).sqrt() + 1e-12);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_minimises_a_quadratic() {
        let mut p = vec![3.0f32, -2.0];
        let mut a = Adam::new(2, 1);
        for t in 1..=2000 {
            let g: Vec<f32> = p.iter().map(|x| 2.0 * x).collect();
            a.step(&mut p, &g, t, |_| 0.01);
        }
        assert!(p.iter().all(|x| x.abs() < 0.05), "{p:?}");
    }

    #[test]
    fn select_keeps_each_items_moments() {
        let mut a = Adam::new(2, 3);
        a.m = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = a.select(&[2, 0, 2]);
        assert_eq!(b.m, vec![5.0, 6.0, 1.0, 2.0, 5.0, 6.0]);
    }
}
