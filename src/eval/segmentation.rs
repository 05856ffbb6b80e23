//! Plane segmentation scores between two labelings of the same points (in evaluation: the GT
//! plane ids of the GT samples, and the predicted plane ids moved onto them by nearest
//! neighbour): variation of information (bits), Rand index and segmentation covering, as
//! PlaneRCNN and PlanarRecon compute them and AirPlanes reuses. Only counts are used, so label
//! values are arbitrary; how labels reach the points is `mod.rs`'s business.

use std::collections::{BTreeMap, HashMap};

/// The contingency table of two labelings: n_ij = points with label i in `a` and j in `b`.
struct Contingency {
    /// (row, column) -> count, rows from the first labeling; ordered, so that the sums over
    /// it (VOI, SC) come out the same to the last bit in every run.
    cells: BTreeMap<(usize, usize), u64>,
    rows: Vec<u64>,
    cols: Vec<u64>,
    total: u64,
}

impl Contingency {
    fn new<A: Eq + std::hash::Hash + Copy, B: Eq + std::hash::Hash + Copy>(
        a: &[A],
        b: &[B],
    ) -> Self {
        assert_eq!(a.len(), b.len(), "two labelings of the same points");
        let (mut row_of, mut col_of) = (HashMap::new(), HashMap::new());
        let mut c = Contingency {
            cells: BTreeMap::new(),
            rows: Vec::new(),
            cols: Vec::new(),
            total: 0,
        };
        for (x, y) in a.iter().zip(b) {
            let next = row_of.len();
            let i = *row_of.entry(*x).or_insert(next);
            let next = col_of.len();
            let j = *col_of.entry(*y).or_insert(next);
            if i == c.rows.len() {
                c.rows.push(0);
            }
            if j == c.cols.len() {
                c.cols.push(0);
            }
            c.rows[i] += 1;
            c.cols[j] += 1;
            *c.cells.entry((i, j)).or_insert(0) += 1;
            c.total += 1;
        }
        c
    }
}

/// The three segmentation scores; for identical labelings VOI is 0 and RI, SC are 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentationScores {
    pub voi: f64,
    pub ri: f64,
    pub sc: f64,
}

pub fn segmentation_scores<A, B>(a: &[A], b: &[B]) -> SegmentationScores
where
    A: Eq + std::hash::Hash + Copy,
    B: Eq + std::hash::Hash + Copy,
{
    let c = Contingency::new(a, b);
    SegmentationScores {
        voi: variation_of_information(&c),
        ri: rand_index(&c),
        sc: covering(&c),
    }
}

/// VOI = H(A|B) + H(B|A), in bits, summed cell by cell as
/// sum_ij p_ij (log2(a_i / n_ij) + log2(b_j / n_ij)): every term is exactly 0 where a cell is a
/// whole segment on both sides, so identical labelings give exactly 0 (the textbook form
/// 2 H(A,B) - H(A) - H(B) leaves rounding residue there).
fn variation_of_information(c: &Contingency) -> f64 {
    if c.total == 0 {
        return 0.0;
    }
    let n = c.total as f64;
    c.cells
        .iter()
        .map(|(&(i, j), &k)| {
            let k = k as f64;
            k / n * ((c.rows[i] as f64 / k).log2() + (c.cols[j] as f64 / k).log2())
        })
        .sum()
}

/// The fraction of point pairs on which the labelings agree (both same or both different):
/// 1 - ((sum a_i^2 + sum b_j^2) / 2 - sum n_ij^2) / (N (N - 1) / 2), the closed form that
/// PlaneRCNN uses and sklearn's `rand_score` equals.
fn rand_index(c: &Contingency) -> f64 {
    if c.total < 2 {
        return 1.0;
    }
    let sq = |v: u64| (v as f64) * (v as f64);
    let rows: f64 = c.rows.iter().map(|&k| sq(k)).sum();
    let cols: f64 = c.cols.iter().map(|&k| sq(k)).sum();
    let cells: f64 = c.cells.values().map(|&k| sq(k)).sum();
    let n = c.total as f64;
    1.0 - ((rows + cols) / 2.0 - cells) / (n * (n - 1.0) / 2.0)
}

/// Segmentation covering, the mean of both directions (PlanarRecon's `compute_my_sc`):
/// C(S -> S') = (1/N) sum over regions R of S of |R| max over R' of IoU(R, R').
fn covering(c: &Contingency) -> f64 {
    if c.total == 0 {
        return 1.0;
    }
    let mut best_row = vec![0.0f64; c.rows.len()];
    let mut best_col = vec![0.0f64; c.cols.len()];
    // Only overlapping pairs can have a non-zero IoU, so the cells are all that matter.
    for (&(i, j), &k) in &c.cells {
        let iou = k as f64 / (c.rows[i] + c.cols[j] - k) as f64;
        best_row[i] = best_row[i].max(iou);
        best_col[j] = best_col[j].max(iou);
    }
    let n = c.total as f64;
    let one_way = |best: &[f64], sizes: &[u64]| -> f64 {
        best.iter()
            .zip(sizes)
            .map(|(b, &s)| b * s as f64)
            .sum::<f64>()
            / n
    };
    0.5 * (one_way(&best_row, &c.rows) + one_way(&best_col, &c.cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_labelings_score_perfectly_whatever_the_label_values() {
        let s = segmentation_scores(&[0, 0, 1, 1, 2], &[7, 7, 3, 3, 9]);
        assert_eq!(
            s,
            SegmentationScores {
                voi: 0.0,
                ri: 1.0,
                sc: 1.0
            }
        );
    }

    #[test]
    fn one_segment_against_all_singletons_is_maximally_different_in_rand_index() {
        // Every pair agrees in one labeling and disagrees in the other.
        let s = segmentation_scores(&[0; 4], &[0, 1, 2, 3]);
        assert_eq!(s.ri, 0.0);
        assert!(
            (s.voi - 2.0).abs() < 1e-12,
            "H = log2 4 = 2 bits, all of it conditional"
        );
    }
}
