//! The normal equations of the planar bundle adjustment (`pose_refine`) in their block form,
//! solved by eliminating the views first. Every sample ties one view to one plane, so the
//! views' 6x6 blocks never touch each other: the reduced system is over the planes' three
//! unknowns each, and the cost grows with the views linearly (a 6x6 solve and a few 6x3
//! products per view and plane it sees) instead of with the cube of all unknowns, which at
//! 300 views took minutes and past some 450 views was skipped.

// Small dense blocks are written with their row and column indices, as the algebra is.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;

/// H x = g with H = [A B; B^T C]: A block diagonal over the moving views (6 unknowns
/// each), C block diagonal over the planes (3 each), B the view-plane couplings.
pub struct NormalEquations {
    a: Vec<[[f64; 6]; 6]>,
    gv: Vec<[f64; 6]>,
    c: Vec<[[f64; 3]; 3]>,
    gp: Vec<[f64; 3]>,
    /// Per view, its couplings to the planes it has samples on, by plane slot.
    b: Vec<BTreeMap<usize, [[f64; 3]; 6]>>,
}

/// The solution: per view slot its six unknowns, per plane slot its three.
pub struct Solution {
    pub views: Vec<[f64; 6]>,
    pub planes: Vec<[f64; 3]>,
}

impl NormalEquations {
    pub fn new(views: usize, planes: usize) -> Self {
        NormalEquations {
            a: vec![[[0.0; 6]; 6]; views],
            gv: vec![[0.0; 6]; views],
            c: vec![[[0.0; 3]; 3]; planes],
            gp: vec![[0.0; 3]; planes],
            b: vec![BTreeMap::new(); views],
        }
    }

    /// One weighted residual r with Jacobian `jv` on view slot `view` (None: a view that does
    /// not move) and `jp` on plane slot `plane`.
    pub fn add(
        &mut self,
        view: Option<(usize, [f64; 6])>,
        plane: (usize, [f64; 3]),
        w: f64,
        r: f64,
    ) {
        let (p, jp) = plane;
        for i in 0..3 {
            self.gp[p][i] += w * jp[i] * r;
            for k in 0..3 {
                self.c[p][i][k] += w * jp[i] * jp[k];
            }
        }
        let Some((v, jv)) = view else { return };
        let b = self.b[v].entry(p).or_insert([[0.0; 3]; 6]);
        for i in 0..6 {
            self.gv[v][i] += w * jv[i] * r;
            for k in 0..6 {
                self.a[v][i][k] += w * jv[i] * jv[k];
            }
            for k in 0..3 {
                b[i][k] += w * jv[i] * jp[k];
            }
        }
    }

    /// View slot `v`'s 6x6 block as the data alone make it.
    pub fn view_block(&self, v: usize) -> [[f64; 6]; 6] {
        self.a[v]
    }

    /// A prior on unknown `i` of view slot `v`: x_i / s^2 on the gradient, 1 / s^2 on the
    /// diagonal.
    pub fn add_view_prior(&mut self, v: usize, i: usize, x: f64, s: f64) {
        self.gv[v][i] += x / (s * s);
        self.a[v][i][i] += 1.0 / (s * s);
    }

    /// Levenberg damping on every diagonal entry: `rel` of itself and `of_top` of the
    /// largest, plus `floor`.
    pub fn damp(&mut self, rel: f64, of_top: f64, floor: f64) {
        let top = self
            .a
            .iter()
            .flat_map(|a| (0..6).map(move |i| a[i][i]))
            .chain(self.c.iter().flat_map(|c| (0..3).map(move |i| c[i][i])))
            .fold(0.0f64, f64::max);
        for a in &mut self.a {
            for i in 0..6 {
                a[i][i] += rel * a[i][i] + of_top * top + floor;
            }
        }
        for c in &mut self.c {
            for i in 0..3 {
                c[i][i] += rel * c[i][i] + of_top * top + floor;
            }
        }
    }

    /// x with H x = g, by the Schur complement on the planes; None where a block or the
    /// reduced system is not positive definite.
    pub fn solve(&self) -> Option<Solution> {
        let np = self.c.len();
        let n = 3 * np;
        let mut s = vec![0.0f64; n * n];
        let mut rhs = vec![0.0f64; n];
        for (p, (c, g)) in self.c.iter().zip(&self.gp).enumerate() {
            for i in 0..3 {
                rhs[3 * p + i] = g[i];
                for k in 0..3 {
                    s[(3 * p + i) * n + 3 * p + k] = c[i][k];
                }
            }
        }
        // Per view: A^-1 g_v and A^-1 B_vp, kept for the back substitution.
        let mut factors = Vec::with_capacity(self.a.len());
        for v in 0..self.a.len() {
            let mut l: Vec<f64> = self.a[v].iter().flatten().copied().collect();
            cholesky_factor(&mut l, 6)?;
            let ainv_g = cholesky_apply(&l, 6, &self.gv[v]);
            let ainv_b: Vec<(usize, [[f64; 3]; 6])> = self.b[v]
                .iter()
                .map(|(&p, b)| {
                    let mut out = [[0.0; 3]; 6];
                    for k in 0..3 {
                        let col: Vec<f64> = (0..6).map(|i| b[i][k]).collect();
                        for (i, x) in cholesky_apply(&l, 6, &col).into_iter().enumerate() {
                            out[i][k] = x;
                        }
                    }
                    (p, out)
                })
                .collect();
            for (&p, b) in &self.b[v] {
                for i in 0..3 {
                    rhs[3 * p + i] -= (0..6).map(|r| b[r][i] * ainv_g[r]).sum::<f64>();
                }
                for (q, m) in &ainv_b {
                    for i in 0..3 {
                        for k in 0..3 {
                            let bt_m: f64 = (0..6).map(|r| b[r][i] * m[r][k]).sum();
                            s[(3 * p + i) * n + 3 * q + k] -= bt_m;
                        }
                    }
                }
            }
            factors.push((ainv_g, ainv_b));
        }
        let xp = if n == 0 {
            Vec::new()
        } else {
            cholesky_factor(&mut s, n)?;
            cholesky_apply(&s, n, &rhs)
        };
        let planes: Vec<[f64; 3]> = (0..np)
            .map(|p| [xp[3 * p], xp[3 * p + 1], xp[3 * p + 2]])
            .collect();
        // x_v = A^-1 (g_v - B_v x_p) = A^-1 g_v - (A^-1 B_v) x_p.
        let views = factors
            .iter()
            .map(|(ainv_g, ainv_b)| {
                let mut x = [0.0; 6];
                for i in 0..6 {
                    x[i] = ainv_g[i]
                        - ainv_b
                            .iter()
                            .map(|(p, m)| (0..3).map(|k| m[i][k] * planes[*p][k]).sum::<f64>())
                            .sum::<f64>();
                }
                x
            })
            .collect();
        Some(Solution { views, planes })
    }
}

/// The lower Cholesky factor of symmetric positive definite `h` (row-major n x n) in place;
/// None if it is not positive definite.
pub fn cholesky_factor(h: &mut [f64], n: usize) -> Option<()> {
    for j in 0..n {
        let mut d = h[j * n + j];
        for k in 0..j {
            d -= h[j * n + k] * h[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return None;
        }
        let d = d.sqrt();
        h[j * n + j] = d;
        for i in j + 1..n {
            let mut s = h[i * n + j];
            for k in 0..j {
                s -= h[i * n + k] * h[j * n + k];
            }
            h[i * n + j] = s / d;
        }
    }
    Some(())
}

/// x with L L^T x = g for the factor `cholesky_factor` left in `l`.
pub fn cholesky_apply(l: &[f64], n: usize, g: &[f64]) -> Vec<f64> {
    let mut y = g.to_vec();
    for i in 0..n {
        for k in 0..i {
            y[i] -= l[i * n + k] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    for i in (0..n).rev() {
        for k in i + 1..n {
            y[i] -= l[k * n + i] * y[k];
        }
        y[i] /= l[i * n + i];
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The block solve gives what a dense Cholesky of the same H gives.
    #[test]
    fn the_schur_solve_equals_the_dense_one() {
        let (nv, np) = (4, 3);
        let mut eq = NormalEquations::new(nv, np);
        let mut dense = vec![0.0; (6 * nv + 3 * np) * (6 * nv + 3 * np)];
        let n = 6 * nv + 3 * np;
        let mut g = vec![0.0; n];
        let mut seed = 1u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 33) as f64 / (1u64 << 31) as f64) - 0.5
        };
        for k in 0..200 {
            let v = k % nv;
            let p = (k / 7) % np;
            let jv: [f64; 6] = std::array::from_fn(|_| rnd());
            let jp: [f64; 3] = std::array::from_fn(|_| rnd());
            let (w, r) = (0.5 + rnd(), rnd());
            let moving = v != 0;
            eq.add(moving.then_some((v, jv)), (p, jp), w, r);
            let mut idx = vec![];
            let mut jac = vec![];
            if moving {
                idx.extend((0..6).map(|i| 6 * v + i));
                jac.extend(jv);
            }
            idx.extend((0..3).map(|i| 6 * nv + 3 * p + i));
            jac.extend(jp);
            for a in 0..idx.len() {
                g[idx[a]] += w * jac[a] * r;
                for b in 0..idx.len() {
                    dense[idx[a] * n + idx[b]] += w * jac[a] * jac[b];
                }
            }
        }
        // View 0 does not move: its unknowns get only a prior, in both.
        for i in 0..6 {
            eq.add_view_prior(0, i, 0.0, 1.0);
            dense[i * n + i] += 1.0;
        }
        let sol = eq.solve().unwrap();
        cholesky_factor(&mut dense, n).unwrap();
        let x = cholesky_apply(&dense, n, &g);
        for v in 0..nv {
            for i in 0..6 {
                assert!(
                    (sol.views[v][i] - x[6 * v + i]).abs() < 1e-9,
                    "view {v} {i}"
                );
            }
        }
        for p in 0..np {
            for i in 0..3 {
                assert!((sol.planes[p][i] - x[6 * nv + 3 * p + i]).abs() < 1e-9);
            }
        }
    }
}
