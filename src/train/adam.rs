//! Adam (3DGS's settings: beta 0.9 / 0.999, eps 1e-15) on flat f32 parameter arrays, with state
//! that follows the Gaussians through densification (`select`, `extend`).

/// Moments of one parameter group, `width` floats per Gaussian (or per plane).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Adam {
    pub width: usize,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    /// The leading elements of each item that any step has updated (see `step_columns`);
    /// state read from elsewhere (a checkpoint) sets it to `width`.
    pub touched: usize,
}

use rayon::prelude::*;

use crate::simd::{self, load, load_part, on_kernel_lanes, store, store_part, Lane, Simd};
use crate::splat::gather_rows;

const B1: f32 = 0.9;
const B2: f32 = 0.999;
const EPS: f32 = 1e-15;
/// Floats per task of a step.
const CHUNK: usize = 1 << 14;

/// Adam on one element (a non-finite gradient counts as zero): the reference the lanes are
/// tested against.
#[cfg(test)]
#[inline(always)]
fn update_one(p: &mut f32, m: &mut f32, v: &mut f32, g: f32, lr: f32, c1: f32, c2: f32) {
    let g = if g.is_finite() { g } else { 0.0 };
    *m = B1 * *m + (1.0 - B1) * g;
    *v = B2 * *v + (1.0 - B2) * g * g;
    *p -= lr * (*m / c1) / ((*v / c2).sqrt() + EPS);
}

/// The rate of each element of a slice `update_lanes` steps.
#[derive(Clone, Copy)]
enum Rates<'a> {
    /// One for all.
    One(f32),
    /// Element k's is `[k]`.
    Each(&'a [f32]),
}

impl Rates<'_> {
    #[inline(always)]
    fn lanes<L: Simd>(self, i: usize) -> L {
        match self {
            Rates::One(r) => L::splat(r),
            Rates::Each(r) => load::<L>(r, i),
        }
    }
}

/// `update_one` over slices, `L::N` elements at a time (the same arithmetic in the same
/// order, no fused steps: lanes change no bit). Division and square root are most of its
/// time: four of each element's few operations, so it runs as wide as the CPU has
/// (`simd::widest_lanes`). A slice's last elements short of `L::N` run in lanes too, the
/// others zero (an item's three SH colours at degree 0, one float at a time, were a third of
/// the step's time at sixteen lanes).
#[inline(always)]
fn update_lanes<L: Simd>(
    p: &mut [f32],
    m: &mut [f32],
    v: &mut [f32],
    g: &[f32],
    lr: Rates,
    c1: f32,
    c2: f32,
) {
    let n = p.len();
    let lanes = L::N;
    let mut i = 0;
    while i + lanes <= n {
        let (pi, mi, vi) = update_vector(
            load::<L>(p, i),
            load::<L>(m, i),
            load::<L>(v, i),
            load::<L>(g, i),
            lr.lanes::<L>(i),
            c1,
            c2,
        );
        store(p, i, pi);
        store(m, i, mi);
        store(v, i, vi);
        i += lanes;
    }
    if i < n {
        let k = n - i;
        let lr = match lr {
            Rates::One(r) => L::splat(r),
            Rates::Each(r) => load_part::<L>(r, i, k),
        };
        let (pi, mi, vi) = update_vector(
            load_part::<L>(p, i, k),
            load_part::<L>(m, i, k),
            load_part::<L>(v, i, k),
            load_part::<L>(g, i, k),
            lr,
            c1,
            c2,
        );
        store_part(p, i, k, pi);
        store_part(m, i, k, mi);
        store_part(v, i, k, vi);
    }
}

/// `update_one` on each lane: the new parameter and moments.
#[inline(always)]
fn update_vector<L: Simd>(p: L, m: L, v: L, g: L, lr: L, c1: f32, c2: f32) -> (L, L, L) {
    let sp = L::splat;
    // |g| <= f32::MAX holds where g is finite, fails at infinities and NaN.
    let g = g.abs().simd_le(sp(f32::MAX)).select(g, L::ZERO);
    let m = sp(B1) * m + sp(1.0 - B1) * g;
    let v = sp(B2) * v + sp(1.0 - B2) * g * g;
    let step = lr * (m / sp(c1)) / ((v / sp(c2)).sqrt() + sp(EPS));
    (p - step, m, v)
}

/// One task's share of a step: whole items of `width` floats, of which the first `cols` are
/// stepped.
struct Chunk<'a> {
    p: &'a mut [f32],
    m: &'a mut [f32],
    v: &'a mut [f32],
    g: &'a [f32],
    width: usize,
    cols: usize,
}

/// Steps a chunk: flat over it where every element has one rate, else item by item, its
/// stepped columns in lanes at their own rates (the SH coefficients: 48 a Gaussian at
/// degree 3, one at a time they were most of the update's time).
#[inline(always)]
fn step_chunk<L: Simd>(c: Chunk, lr: Rates, c1: f32, c2: f32) {
    if let (Rates::One(_), true) = (lr, c.cols == c.width) {
        update_lanes::<L>(c.p, c.m, c.v, c.g, lr, c1, c2);
        return;
    }
    let (w, cols) = (c.width, c.cols);
    for (((p, m), v), g) in
        c.p.chunks_exact_mut(w)
            .zip(c.m.chunks_exact_mut(w))
            .zip(c.v.chunks_exact_mut(w))
            .zip(c.g.chunks_exact(w))
    {
        update_lanes::<L>(
            &mut p[..cols],
            &mut m[..cols],
            &mut v[..cols],
            &g[..cols],
            lr,
            c1,
            c2,
        );
    }
}

impl Adam {
    pub fn new(width: usize, count: usize) -> Self {
        Adam {
            width,
            m: vec![0.0; width * count],
            v: vec![0.0; width * count],
            touched: 0,
        }
    }

    /// One update at step `t` (1-based) of every element at rate `lr`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], t: u32, lr: f32) {
        let w = self.width.max(1);
        self.step_columns(params, grads, t, &vec![lr; w], w);
    }

    /// One update at step `t` of the first `active` elements of each item (of `width`), and
    /// of any that an earlier step updated; element c of an item at rate `lr[c]`. The others
    /// are left as they are: they have had no gradient and their moments are zero, so a step
    /// would leave them unchanged anyway (SH bands not yet active).
    ///
    /// Whole items in lanes (`simd::widest_lanes`) when every element is stepped at one rate, else
    /// each item's stepped columns; the arithmetic is the scalar update's, in its order, so
    /// lanes change no bit.
    pub fn step_columns(
        &mut self,
        params: &mut [f32],
        grads: &[f32],
        t: u32,
        lr: &[f32],
        active: usize,
    ) {
        let c1 = 1.0 - B1.powi(t as i32);
        let c2 = 1.0 - B2.powi(t as i32);
        let w = self.width.max(1);
        let cols = active.max(self.touched).min(w).min(lr.len());
        self.touched = cols;
        let len = params.len().min(grads.len()) / w * w;
        // Whole items per chunk (about 16k floats), on the rayon pool.
        let chunk = w * (CHUNK / w).max(1);
        // Every element of an item stepped at one rate: the flat lane loop.
        let flat = cols == w && lr[..cols].iter().all(|&r| r == lr[0]);
        params[..len]
            .par_chunks_mut(chunk)
            .zip(self.m[..len].par_chunks_mut(chunk))
            .zip(self.v[..len].par_chunks_mut(chunk))
            .zip(grads[..len].par_chunks(chunk))
            .for_each(|(((p, m), v), g)| {
                let chunk = Chunk {
                    p,
                    m,
                    v,
                    g,
                    width: w,
                    cols,
                };
                let rates = if flat {
                    Rates::One(lr[0])
                } else {
                    Rates::Each(&lr[..cols])
                };
                on_kernel_lanes!(simd::widest_lanes(), Lane, step_chunk(chunk, rates, c1, c2));
            });
    }

    /// The state of the items at `old_from_new`, in that order.
    pub fn select(&self, old_from_new: &[usize]) -> Adam {
        let w = self.width;
        Adam {
            width: w,
            m: gather_rows(&self.m, w, old_from_new),
            v: gather_rows(&self.v, w, old_from_new),
            touched: self.touched,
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
            a.step(&mut p, &g, t, 0.01);
        }
        assert!(p.iter().all(|x| x.abs() < 0.05), "{p:?}");
    }

    /// The lanes' update is the scalar one, bit for bit, and a step of the first columns
    /// leaves the others as they are.
    #[test]
    fn lanes_and_columns_match_the_scalar_update() {
        let n = 1003;
        let g: Vec<f32> = (0..n)
            .map(|i| {
                if i == 17 {
                    f32::NAN
                } else if i == 40 {
                    f32::NEG_INFINITY
                } else {
                    ((i as f32) * 0.37).sin()
                }
            })
            .collect();
        let mut p: Vec<f32> = (0..n).map(|i| (i as f32 * 0.11).cos()).collect();
        let (mut want_p, mut want_m, mut want_v) = (p.clone(), vec![0.0; n], vec![0.0; n]);
        let mut a = Adam::new(1, n);
        for t in 1..=3 {
            a.step(&mut p, &g, t, 0.01);
            let (c1, c2) = (1.0 - B1.powi(t as i32), 1.0 - B2.powi(t as i32));
            for i in 0..n {
                update_one(
                    &mut want_p[i],
                    &mut want_m[i],
                    &mut want_v[i],
                    g[i],
                    0.01,
                    c1,
                    c2,
                );
            }
        }
        assert_eq!(p, want_p);
        assert_eq!(a.m, want_m);
        let mut b = Adam::new(4, 2);
        let mut q = vec![1.0f32; 8];
        b.step_columns(&mut q, &[1.0; 8], 1, &[0.1, 0.2, 0.3, 0.4], 2);
        assert_eq!(&q[2..4], &[1.0, 1.0]);
        assert_eq!(&b.m[2..4], &[0.0, 0.0]);
        assert!(q[0] < 1.0 && q[1] < q[0] && q[4] == q[0]);
        // Items of 48 (SH at degree 3) at a rate per column, all or the first 12 stepped:
        // the columns' lanes give the scalar update's bits.
        let (w, items) = (48, 20);
        let rates: Vec<f32> = (0..w).map(|c| 0.01 / (1 + c) as f32).collect();
        for cols in [w, 12, 3] {
            let mut c = Adam::new(w, items);
            let mut q: Vec<f32> = p[..w * items].to_vec();
            let (mut want_q, mut want_m) = (q.clone(), vec![0.0; w * items]);
            let mut want_v = want_m.clone();
            c.step_columns(&mut q, &g[..w * items], 1, &rates, cols);
            let (c1, c2) = (1.0 - B1, 1.0 - B2);
            for i in (0..w * items).filter(|i| i % w < cols) {
                let (pi, mi, vi) = (&mut want_q[i], &mut want_m[i], &mut want_v[i]);
                update_one(pi, mi, vi, g[i], rates[i % w], c1, c2);
            }
            assert_eq!(q, want_q, "{cols} columns");
            assert_eq!(c.v, want_v, "{cols} columns");
        }
    }

    /// Every lane width this CPU runs (four always; eight with AVX2, sixteen with AVX-512)
    /// gives the scalar update's bits, on slices whose lengths leave every tail short of a
    /// vector, at one rate and at a rate per element.
    #[test]
    fn every_lane_width_matches_the_scalar_update() {
        let n = 37;
        let g: Vec<f32> = (0..n)
            .map(|i| match i {
                5 => f32::INFINITY,
                9 => f32::NAN,
                _ => ((i as f32) * 0.73).sin() * 10f32.powi(i % 7 - 3),
            })
            .collect();
        let rates: Vec<f32> = (0..n).map(|i| 0.001 * (1 + i % 5) as f32).collect();
        let start: Vec<f32> = (0..n).map(|i| (i as f32 * 0.29).cos()).collect();
        let run = |width: usize, len: usize, each: bool| {
            let (mut p, mut m, mut v) = (start[..len].to_vec(), vec![0.1; len], vec![0.2; len]);
            let lr = if each {
                Rates::Each(&rates[..len])
            } else {
                Rates::One(0.01)
            };
            let (pp, mm, vv) = (&mut p[..], &mut m[..], &mut v[..]);
            on_kernel_lanes!(
                width,
                Lane,
                update_lanes(pp, mm, vv, &g[..len], lr, 0.3, 0.02)
            );
            (p, m, v)
        };
        let mut widths = vec![0];
        if simd::has_avx2() {
            widths.push(8);
        }
        if simd::has_avx512() {
            widths.push(16);
        }
        for len in [1, 3, 8, 15, 16, 17, 37] {
            for each in [false, true] {
                let (mut p, mut m, mut v) = (start[..len].to_vec(), vec![0.1; len], vec![0.2; len]);
                for i in 0..len {
                    let lr = if each { rates[i] } else { 0.01 };
                    update_one(&mut p[i], &mut m[i], &mut v[i], g[i], lr, 0.3, 0.02);
                }
                for &width in &widths {
                    assert_eq!(
                        run(width, len, each),
                        (p.clone(), m.clone(), v.clone()),
                        "{width} lanes, {len} floats, rate per element {each}"
                    );
                }
            }
        }
    }

    #[test]
    fn select_keeps_each_items_moments() {
        let mut a = Adam::new(2, 3);
        a.m = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = a.select(&[2, 0, 2]);
        assert_eq!(b.m, vec![5.0, 6.0, 1.0, 2.0, 5.0, 6.0]);
    }
}
