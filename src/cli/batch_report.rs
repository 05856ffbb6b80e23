//! `topogs batch-report DIR`: what the shards of a batch wrote, as one report: Table 2 and
//! Table 1 per scene with ground truth and their means, every scene's model and held-out
//! PSNR, the scenes that failed with their errors, those not run; then the seconds, which are
//! the only part that differs between two runs of one batch.

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;

use super::batch::Plan;
use super::bench_seeds::{mean, sd};
use crate::batch::{SceneState, LOG_FILE, PLAN_FILE};
use crate::eval::{report, Metrics, Truth};
use crate::io;

/// Gather a batch's scenes into one report: scores against ground truth (Table 2 and Table 1
/// per scene, with mean and standard deviation), each model's counts and held-out PSNR, the
/// failed scenes with their errors and logs, the scenes not run yet (or killed half way);
/// then the seconds. Reads DIR/batch.json and every scene's done.json, scores.json and
/// report.json, wherever the shards ran.
///
/// Examples:
///   topogs batch-report runs
///   topogs batch-report runs --json runs/all.json
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct BatchReportArgs {
    /// The batch's folder (`topogs batch --out`).
    pub dir: PathBuf,
    /// Also write every scene's state, scores and report summary here as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One scene as the report sees it.
struct Scene {
    name: String,
    dataset: String,
    state: SceneState,
    /// scores.json: metrics per truth, where the dataset had ground truth.
    scores: Option<[Metrics; 2]>,
    report: Option<serde_json::Value>,
}

const TRUTHS: [Truth; 2] = [Truth::Observed, Truth::All];

fn load(dir: &Path) -> anyhow::Result<Vec<Scene>> {
    let plan_path = dir.join(PLAN_FILE);
    anyhow::ensure!(
        plan_path.exists(),
        "{}: no batch here (no {PLAN_FILE}; `topogs batch MANIFEST --out {}` writes it)",
        dir.display(),
        dir.display()
    );
    let plan: Plan = io::read_json(&plan_path)?;
    let mut scenes = Vec::new();
    for e in &plan.scenes.entries {
        let sd = dir.join(&e.name);
        let state = SceneState::read(&sd, e, &plan.common)?;
        let (mut scores, mut report) = (None, None);
        if let SceneState::Done(_) = state {
            let sp = sd.join(super::reconstruct::SCORES_FILE);
            if sp.exists() {
                let mut v: serde_json::Map<String, serde_json::Value> = io::read_json(&sp)?;
                let mut take = |t: Truth| -> anyhow::Result<Metrics> {
                    let m = v
                        .remove(t.name())
                        .with_context(|| format!("{}: no {:?} scores", sp.display(), t.name()))?;
                    serde_json::from_value(m)
                        .with_context(|| format!("{}: {} scores malformed", sp.display(), t.name()))
                };
                scores = Some([take(Truth::Observed)?, take(Truth::All)?]);
            }
            let rp = sd.join("report.json");
            if rp.exists() {
                report = Some(io::read_json(&rp)?);
            }
        }
        scenes.push(Scene {
            name: e.name.clone(),
            dataset: e.dataset.clone(),
            state,
            scores,
            report,
        });
    }
    Ok(scenes)
}

/// A table's mean and standard deviation over its rows, each printed by `row` as the
/// table prints a row.
fn summary_rows(s: &mut String, rows: &[Vec<f64>], row: fn(&str, &[f64]) -> String) {
    let Some(columns) = rows.first().map(|r| r.len()) else {
        return;
    };
    let col = |c: usize| rows.iter().map(|r| r[c]).collect::<Vec<f64>>();
    let means: Vec<f64> = (0..columns).map(|c| mean(col(c))).collect();
    let spreads: Vec<f64> = (0..columns).map(|c| sd(&col(c))).collect();
    let _ = writeln!(s, "{}", row(&format!("mean ({})", rows.len()), &means));
    let _ = writeln!(s, "{}", row("sd", &spreads));
}

/// The part of the report two runs of one batch agree on.
fn scores_text(scenes: &[Scene]) -> String {
    let mut s = String::new();
    let count = |f: fn(&SceneState) -> bool| scenes.iter().filter(|x| f(&x.state)).count();
    let _ = writeln!(
        s,
        "{} scenes: {} done, {} failed, {} not run (or killed before they ended)\n",
        scenes.len(),
        count(|st| matches!(st, SceneState::Done(_))),
        count(|st| matches!(st, SceneState::Failed(_))),
        count(|st| matches!(st, SceneState::Pending | SceneState::Changed(_)))
    );
    let scored: Vec<(&str, &[Metrics; 2])> = scenes
        .iter()
        .filter_map(|x| x.scores.as_ref().map(|m| (x.name.as_str(), m)))
        .collect();
    for (t, truth) in TRUTHS.iter().enumerate() {
        let Some((_, first)) = scored.first() else {
            break;
        };
        let which = match truth {
            Truth::Observed => "observed truth: what the views see",
            Truth::All => "all of the truth",
        };
        let _ = writeln!(s, "Table 2, {which} (topology F-scores)");
        let _ = writeln!(s, "{}", report::table2_header(&first[t]));
        for (name, m) in &scored {
            let _ = writeln!(s, "{}", report::table2_row(name, &m[t]));
        }
        let rows: Vec<Vec<f64>> = scored
            .iter()
            .map(|(_, m)| report::table2_values(&m[t]))
            .collect();
        summary_rows(&mut s, &rows, report::table2_row_of);
        let _ = writeln!(
            s,
            "\nTable 1, {which} (CD, Acc, Comp in cm; F-score at 5 cm in %)"
        );
        let _ = writeln!(s, "{}", report::table1_header());
        for (name, m) in &scored {
            let _ = writeln!(s, "{}", report::table1_row(name, &m[t]));
        }
        let rows: Vec<Vec<f64>> = scored
            .iter()
            .map(|(_, m)| report::table1_values(&m[t]))
            .collect();
        summary_rows(&mut s, &rows, report::table1_row_of);
        s.push('\n');
    }
    let _ = writeln!(s, "Models (every scene done)");
    let _ = writeln!(
        s,
        "{:<20} {:>7} {:>7} {:>8} {:>9} {:>10} {:>12}",
        "scene", "iters", "planes", "edges", "vertices", "Gaussians", "PSNR held-out"
    );
    for x in scenes {
        let Some(r) = &x.report else { continue };
        let n = |p: &str| r.pointer(p).and_then(|v| v.as_u64()).unwrap_or(0);
        let psnr = r
            .pointer("/psnr_heldout_db")
            .and_then(|v| v.as_f64())
            .map_or("-".to_string(), |v| format!("{v:.2} dB"));
        let _ = writeln!(
            s,
            "{:<20} {:>7} {:>7} {:>8} {:>9} {:>10} {:>12}",
            x.name,
            n("/iterations"),
            n("/model/planes"),
            n("/model/edges"),
            n("/model/vertices"),
            n("/gaussians"),
            psnr
        );
    }
    let failed: Vec<&Scene> = scenes
        .iter()
        .filter(|x| matches!(x.state, SceneState::Failed(_)))
        .collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "\nFailed");
        for x in failed {
            if let SceneState::Failed(m) = &x.state {
                let _ = writeln!(
                    s,
                    "  {} ({}): {}",
                    x.name,
                    x.dataset,
                    m.error.as_deref().unwrap_or("?")
                );
            }
        }
    }
    let pending: Vec<&str> = scenes
        .iter()
        .filter(|x| matches!(x.state, SceneState::Pending | SceneState::Changed(_)))
        .map(|x| x.name.as_str())
        .collect();
    if !pending.is_empty() {
        let _ = writeln!(s, "\nNot run: {}", pending.join(", "));
    }
    s
}

/// The seconds of each scene: what differs between runs.
fn times_text(scenes: &[Scene], dir: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "Seconds (differ from run to run and machine to machine)");
    for x in scenes {
        let secs = match &x.state {
            SceneState::Done(m) | SceneState::Failed(m) => m.seconds,
            _ => continue,
        };
        let r = x.report.as_ref();
        let f = |p: &str| r.and_then(|r| r.pointer(p)).and_then(|v| v.as_f64());
        let _ = writeln!(
            s,
            "{:<20} {secs:>8.1} s in all, init {:>6} s, train {:>7} s ({} it/s)   log {}",
            x.name,
            f("/seconds/init").map_or("-".into(), |v| format!("{v:.1}")),
            f("/seconds/train").map_or("-".into(), |v| format!("{v:.1}")),
            f("/iterations_per_second").map_or("-".into(), |v| format!("{v:.2}")),
            dir.join(&x.name).join(LOG_FILE).display()
        );
    }
    s
}

pub fn run(a: BatchReportArgs) -> anyhow::Result<()> {
    let scenes = load(&a.dir)?;
    print!("{}", scores_text(&scenes));
    println!();
    print!("{}", times_text(&scenes, &a.dir));
    if let Some(path) = &a.json {
        let all: serde_json::Map<String, serde_json::Value> = scenes
            .iter()
            .map(|x| {
                let (state, error) = match &x.state {
                    SceneState::Done(_) => ("done", None),
                    SceneState::Failed(m) => ("failed", m.error.clone()),
                    _ => ("not run", None),
                };
                let scores = x
                    .scores
                    .as_ref()
                    .map(|m| serde_json::json!({ "observed": m[0], "all": m[1] }));
                (
                    x.name.clone(),
                    serde_json::json!({
                        "dataset": x.dataset, "state": state, "error": error,
                        "scores": scores, "report": x.report.as_ref().map(|r| serde_json::json!({
                            "iterations": r.get("iterations"),
                            "model": r.get("model"),
                            "psnr_heldout_db": r.get("psnr_heldout_db"),
                            "seconds": r.get("seconds"),
                        })),
                    }),
                )
            })
            .collect();
        io::write_json_atomic(path, &serde_json::Value::Object(all))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
