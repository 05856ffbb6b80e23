//! `bench random:A..B` (or any list of several scenes): every row's Table 2 over the rooms
//! (mean, standard deviation, lowest and highest) and each row against the others room by
//! room (the mean difference and in how many rooms it scored at least as much). One room's
//! scores move by more than most changes to a default, so a default is judged on the
//! population and on how many rooms it helps, not on one room's table.

use std::fmt::Write;

use super::bench_seeds::{mean, range, sd, short, signed};

/// Table 2 of every row over the rooms, for one truth.
#[derive(Default)]
pub struct PopulationTable {
    header: String,
    /// Rows in the order first seen, each with (room, Table 2's values) per room.
    rows: Vec<(String, Vec<RoomScores>)>,
}

/// One room's name and Table 2's values for it.
type RoomScores = (String, Vec<f64>);

/// The row every trained row is compared with, and the one compared with every other row.
const INIT: &str = "init";
const OURS: &str = "ours";

impl PopulationTable {
    pub fn push(&mut self, header: &str, room: &str, row: &str, values: Vec<f64>) {
        if self.header.is_empty() {
            self.header = header.to_string();
        }
        let entry = (room.to_string(), values);
        match self.rows.iter_mut().find(|r| r.0 == row) {
            Some(r) => r.1.push(entry),
            None => self.rows.push((row.to_string(), vec![entry])),
        }
    }

    /// Rooms a row was scored on.
    pub fn rooms(&self) -> usize {
        self.rows.iter().map(|r| r.1.len()).max().unwrap_or(0)
    }

    /// `a` minus `b` room by room over the rooms both were scored on: per column, the mean
    /// difference and the rooms where `a` scored at least as much, and the rooms compared.
    pub fn paired(&self, a: &str, b: &str) -> Option<(Vec<(f64, usize)>, usize)> {
        let ra = &self.rows.iter().find(|r| r.0 == a)?.1;
        let rb = &self.rows.iter().find(|r| r.0 == b)?.1;
        let pairs: Vec<(&Vec<f64>, &Vec<f64>)> = ra
            .iter()
            .filter_map(|(room, va)| rb.iter().find(|(r, _)| r == room).map(|(_, vb)| (va, vb)))
            .collect();
        let columns = pairs.first()?.0.len();
        let n = pairs.len();
        let cols = (0..columns)
            .map(|c| {
                let diff = pairs.iter().map(|(x, y)| x[c] - y[c]).sum::<f64>() / n as f64;
                // Scores are counts over a few dozen elements: equal up to float noise is equal.
                let at_least = pairs.iter().filter(|(x, y)| x[c] >= y[c] - 1e-9).count();
                (diff, at_least)
            })
            .collect();
        Some((cols, n))
    }

    pub fn render(&self, which: &str) -> String {
        let mut s = String::new();
        let n = self.rooms();
        let _ = writeln!(
            s,
            "Table 2 over {n} rooms, {which}: each row's mean, beneath it the standard \
             deviation and the lowest-highest room"
        );
        // Labels as wide as the longest ("ours render only (16)" is past Table 2's 20).
        let labels: Vec<String> = self
            .rows
            .iter()
            .map(|(row, rooms)| format!("{row} ({})", rooms.len()))
            .collect();
        let w = labels
            .iter()
            .map(|l| l.len() + 1)
            .max()
            .unwrap_or(0)
            .max(20);
        let columns: Vec<&str> = self.header.split_whitespace().skip(1).collect();
        let _ = write!(s, "{:<w$}", "Method");
        for c in &columns {
            let _ = write!(s, " {c:>8}");
        }
        s.push('\n');
        for ((_, rooms), label) in self.rows.iter().zip(&labels) {
            let column = |c: usize| rooms.iter().map(|(_, v)| v[c]).collect::<Vec<f64>>();
            let Some(columns) = rooms.first().map(|r| r.1.len()) else {
                continue;
            };
            let _ = write!(s, "{label:<w$}");
            for c in 0..columns {
                let _ = write!(s, " {:>8.3}", mean(column(c)));
            }
            s.push('\n');
            let _ = write!(s, "{:<w$}", "  sd, range");
            for c in 0..columns {
                let v = column(c);
                let spread = sd(&v);
                let (lo, hi) = range(v);
                let _ = write!(
                    s,
                    " {:>8}",
                    format!("{} {}-{}", short(spread), short(lo), short(hi))
                );
            }
            s.push('\n');
        }
        let _ = writeln!(
            s,
            "\nRoom by room, {which}: the first row minus the second, mean over the rooms, and \
             in how many rooms the first scored at least as much"
        );
        let names: Vec<&str> = self.rows.iter().map(|r| r.0.as_str()).collect();
        let mut pairs: Vec<(&str, &str)> = names
            .iter()
            .filter(|&&r| r != INIT)
            .map(|&r| (r, INIT))
            .collect();
        pairs.extend(
            names
                .iter()
                .filter(|&&r| r != INIT && r != OURS)
                .map(|&r| (OURS, r)),
        );
        let pw = pairs
            .iter()
            .map(|(a, b)| a.len() + b.len() + 4)
            .max()
            .unwrap_or(0)
            .max(22);
        let _ = write!(s, "{:<pw$}", "");
        for c in &columns {
            let _ = write!(s, " {c:>11}");
        }
        s.push('\n');
        for (a, b) in pairs {
            let Some((cols, n)) = self.paired(a, b) else {
                continue;
            };
            let _ = write!(s, "{:<pw$}", format!("{a} - {b}"));
            for (diff, at_least) in cols {
                let _ = write!(s, " {:>11}", format!("{} {at_least}/{n}", signed(diff)));
            }
            s.push('\n');
        }
        s
    }
}

/// `random:A..B` as the rooms random:A to random:B (both included); any other name as it is.
pub fn expand(names: &[String]) -> anyhow::Result<Vec<String>> {
    let mut out = Vec::new();
    for name in names {
        let Some(range) = name.strip_prefix("random:").filter(|r| r.contains("..")) else {
            out.push(name.clone());
            continue;
        };
        let (a, b) = range.split_once("..").unwrap_or((range, range));
        let parse = |t: &str| {
            t.trim().parse::<u64>().map_err(|_| {
                anyhow::anyhow!(
                    "{name}: {t:?} is not a seed (write random:A..B, e.g. random:1..16)"
                )
            })
        };
        let (a, b) = (parse(a)?, parse(b)?);
        anyhow::ensure!(a <= b, "{name}: the range is empty ({a} > {b})");
        anyhow::ensure!(b - a < 10_000, "{name}: over 10000 rooms");
        out.extend((a..=b).map(|s| format!("random:{s}")));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_expand_to_every_seed_and_bad_ones_say_why() {
        let names = [
            "random:3..5".to_string(),
            "demo_room".into(),
            "random:9".into(),
        ];
        assert_eq!(
            expand(&names).unwrap(),
            ["random:3", "random:4", "random:5", "demo_room", "random:9"]
        );
        let e = expand(&["random:5..2".into()]).unwrap_err().to_string();
        assert!(e.contains("empty"), "{e}");
        let e = expand(&["random:a..2".into()]).unwrap_err().to_string();
        assert!(e.contains("not a seed"), "{e}");
    }

    #[test]
    fn rows_are_paired_room_by_room() {
        let mut t = PopulationTable::default();
        let h = "Method                 V@0.05     E@0.05";
        for (room, init, ours, topo) in [
            ("r1", [0.5, 0.4], [0.6, 0.5], [0.7, 0.4]),
            ("r2", [0.3, 0.2], [0.2, 0.6], [0.2, 0.6]),
        ] {
            t.push(h, room, "init", init.to_vec());
            t.push(h, room, "ours", ours.to_vec());
            t.push(h, room, "w/o Topo", topo.to_vec());
        }
        let (cols, n) = t.paired("ours", "init").unwrap();
        assert_eq!(n, 2);
        // V: +0.1 and -0.1 -> 0, ahead in one room; E: +0.1 and +0.4 -> +0.25 in both.
        assert!(cols[0].0.abs() < 1e-12 && cols[0].1 == 1, "{cols:?}");
        assert!(
            (cols[1].0 - 0.25).abs() < 1e-12 && cols[1].1 == 2,
            "{cols:?}"
        );
        let s = t.render("observed truth");
        assert!(s.contains("over 2 rooms"), "{s}");
        let line = s
            .lines()
            .find(|l| l.starts_with("ours - w/o Topo"))
            .unwrap();
        assert!(
            line.contains("-.050 1/2") && line.contains("+.050 2/2"),
            "{line}"
        );
        assert!(s.lines().any(|l| l.starts_with("w/o Topo - init")), "{s}");
    }

    #[test]
    fn a_long_row_name_widens_the_labels_and_the_columns_stay_in_line() {
        let mut t = PopulationTable::default();
        let h = "Method                 V@0.05     E@0.05";
        for row in ["init", "ours", "ours render only s12"] {
            t.push(h, "r1", row, vec![0.5, 0.25]);
        }
        let s = t.render("observed truth");
        let lines: Vec<&str> = s.lines().collect();
        let table: Vec<&&str> = lines
            .iter()
            .filter(|l| l.starts_with("Method") || l.contains(" (1) "))
            .collect();
        assert_eq!(table.len(), 4, "{s}");
        assert!(table.iter().all(|l| l.len() == table[0].len()), "{s}");
        let pairs: Vec<&&str> = lines.iter().filter(|l| l.contains(" - ")).collect();
        let head = lines
            .iter()
            .find(|l| l.trim_start().starts_with("V@0.05"))
            .unwrap();
        assert!(
            pairs.len() == 3 && pairs.iter().all(|l| l.len() == head.len()),
            "{s}"
        );
    }
}
