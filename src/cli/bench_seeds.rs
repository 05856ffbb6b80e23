//! `bench --seeds N`: each row's Table 2 over N training seeds (mean, lowest, highest) and
//! "ours" against every other row seed by seed. A training's F-scores move with its seed (the
//! view order and the densification draws) by a few elements, as much as the ablation rows
//! differ from each other, so one run per row cannot rank them; pairing the rows by seed
//! compares trainings that shared those draws.

use std::fmt::Write;

/// One row of the bench (a scene and a variant) over the seeds it was trained with.
struct Row {
    scene: String,
    row: String,
    /// Table 2's values (`report::table2_values`) per seed; one entry for the untrained
    /// "init" row, which no seed changes.
    values: Vec<Vec<f64>>,
}

/// Table 2 of every scene and row over the seeds, for one truth.
#[derive(Default)]
pub struct SeedTable {
    header: String,
    rows: Vec<Row>,
}

/// The row every other row is compared with.
const OURS: &str = "ours";

impl SeedTable {
    /// Adds one training's (or the init row's) values; `header` is Table 2's header line.
    pub fn push(&mut self, header: &str, scene: &str, row: &str, values: Vec<f64>) {
        if self.header.is_empty() {
            self.header = header.to_string();
        }
        match self
            .rows
            .iter_mut()
            .find(|r| r.scene == scene && r.row == row)
        {
            Some(r) => r.values.push(values),
            None => self.rows.push(Row {
                scene: scene.to_string(),
                row: row.to_string(),
                values: vec![values],
            }),
        }
    }

    /// The two tables: each row's mean with its lowest and highest value beneath, and "ours"
    /// minus each other row of its scene (mean over the seeds, and in how many seeds "ours"
    /// scored at least as much).
    pub fn render(&self, which: &str, seeds: &[u64]) -> String {
        let mut s = String::new();
        let list = seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            s,
            "Table 2 over seeds {list}, {which}: each row's mean, and beneath it the lowest and \
             highest seed"
        );
        let _ = writeln!(s, "{}", self.header);
        for r in &self.rows {
            let label = format!("{} / {}", r.scene, r.row);
            let _ = write!(s, "{label:<20}");
            for c in 0..r.values[0].len() {
                let _ = write!(s, " {:>8.3}", mean(r.column(c)));
            }
            s.push('\n');
            if r.values.len() > 1 {
                let _ = write!(s, "{:<20}", "");
                for c in 0..r.values[0].len() {
                    let (lo, hi) = range(r.column(c));
                    let _ = write!(s, " {:>8}", format!("{}-{}", short(lo), short(hi)));
                }
                s.push('\n');
            }
        }
        let _ = writeln!(
            s,
            "\n\"ours\" minus each other row, {which}: the mean difference over the seeds, and \
             in how many seeds \"ours\" scored at least as much"
        );
        let _ = write!(s, "{:<20}", "ours minus");
        for c in self.header.split_whitespace().skip(1) {
            let _ = write!(s, " {c:>11}");
        }
        s.push('\n');
        for ours in self.rows.iter().filter(|r| r.row == OURS) {
            for other in self
                .rows
                .iter()
                .filter(|r| r.scene == ours.scene && r.row != OURS)
            {
                let label = format!("{} / {}", other.scene, other.row);
                let _ = write!(s, "{label:<20}");
                for c in 0..ours.values[0].len() {
                    let (diff, at_least) = paired(&ours.column(c), &other.column(c));
                    let n = ours.values.len();
                    let _ = write!(s, " {:>11}", format!("{} {at_least}/{n}", signed(diff)));
                }
                s.push('\n');
            }
        }
        s
    }
}

impl Row {
    fn column(&self, c: usize) -> Vec<f64> {
        self.values.iter().map(|v| v[c]).collect()
    }
}

pub(super) fn mean(v: Vec<f64>) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// The standard deviation of `v` about its mean (over all of them, not a sample's).
pub(super) fn sd(v: &[f64]) -> f64 {
    let m = mean(v.to_vec());
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

pub(super) fn range(v: Vec<f64>) -> (f64, f64) {
    v.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        })
}

/// A score in [0, 1] in three characters: ".70", or "1.0".
pub(super) fn short(x: f64) -> String {
    let t = format!("{x:.2}");
    t.strip_prefix('0').map_or(t.clone(), str::to_string)
}

/// A difference of scores in four characters and a sign: "+.050", "-.125".
pub(super) fn signed(x: f64) -> String {
    let t = format!("{:.3}", x.abs());
    let sign = if x < 0.0 && t != "0.000" { '-' } else { '+' };
    format!("{sign}{}", t.strip_prefix('0').unwrap_or(&t))
}

/// Mean of `ours - other` seed by seed, and the seeds where `ours >= other`. A row with one
/// value (init) is compared with every seed of `ours`.
fn paired(ours: &[f64], other: &[f64]) -> (f64, usize) {
    let at = |k: usize| other[if other.len() == 1 { 0 } else { k }];
    let n = ours.len().min(if other.len() == 1 {
        ours.len()
    } else {
        other.len()
    });
    let diff = (0..n).map(|k| ours[k] - at(k)).sum::<f64>() / n.max(1) as f64;
    // Scores are counts over a few dozen elements: equal up to float noise is equal.
    let at_least = (0..n).filter(|&k| ours[k] >= at(k) - 1e-9).count();
    (diff, at_least)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> SeedTable {
        let mut t = SeedTable::default();
        let h = "Method                 V@0.05     E@0.05";
        t.push(h, "room", "init", vec![0.5, 0.4]);
        for (ours, topo) in [([0.6, 0.5], [0.7, 0.4]), ([0.8, 0.6], [0.6, 0.6])] {
            t.push(h, "room", "ours", ours.to_vec());
            t.push(h, "room", "w/o Topo", topo.to_vec());
        }
        t
    }

    #[test]
    fn rows_show_their_mean_and_range_over_the_seeds() {
        let s = table().render("observed truth", &[0, 1]);
        assert!(s.contains("seeds 0, 1, observed truth"), "{s}");
        let ours = s.lines().find(|l| l.starts_with("room / ours")).unwrap();
        assert!(ours.contains("0.700") && ours.contains("0.550"), "{ours}");
        let lines: Vec<&str> = s.lines().collect();
        let k = lines
            .iter()
            .position(|l| l.starts_with("room / ours"))
            .unwrap();
        assert!(
            lines[k + 1].contains(".60-.80") && lines[k + 1].contains(".50-.60"),
            "{s}"
        );
        // The init row has one value and no range line.
        let k = lines
            .iter()
            .position(|l| l.starts_with("room / init"))
            .unwrap();
        assert!(lines[k + 1].starts_with("room / ours"), "{s}");
    }

    #[test]
    fn ours_is_paired_with_each_row_seed_by_seed() {
        let s = table().render("observed truth", &[0, 1]);
        let part = &s[s.find("minus each other row").unwrap()..];
        let topo = part
            .lines()
            .find(|l| l.starts_with("room / w/o Topo"))
            .unwrap();
        // V: 0.6-0.7 and 0.8-0.6 -> mean +0.05, ours ahead in one seed of two;
        // E: 0.5-0.4 and 0.6-0.6 -> +0.05, at least equal in both.
        assert!(
            topo.contains("+.050 1/2") && topo.contains("+.050 2/2"),
            "{topo}"
        );
        let init = part.lines().find(|l| l.starts_with("room / init")).unwrap();
        assert!(
            init.contains("+.200 2/2") && init.contains("+.150 2/2"),
            "{init}"
        );
    }
}
