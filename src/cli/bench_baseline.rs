//! `bench --speed --baseline BIN`: an older binary's `reconstruct` timed in turns with this
//! one's (it/s, held-out PSNR, ms per stage), then this binary on one rayon thread.

use std::path::Path;
use std::process::Command;

use anyhow::Context;

use super::bench_speed::SpeedArgs;

/// `BIN reconstruct SCENE --iters N --device cpu`'s printed it/s and held-out PSNR, on
/// `threads` rayon threads where given.
fn reconstruct_it_s(
    bin: &Path,
    scene: &str,
    steps: u32,
    out: &Path,
    threads: Option<usize>,
) -> anyhow::Result<Run> {
    let mut cmd = Command::new(bin);
    cmd.args(["reconstruct", scene, "--device", "cpu", "--iters"])
        .arg(steps.to_string())
        .arg("--out")
        .arg(out);
    if let Some(n) = threads {
        cmd.env("RAYON_NUM_THREADS", n.to_string());
    }
    let o = cmd
        .output()
        .with_context(|| format!("running {}", bin.display()))?;
    let text = String::from_utf8_lossy(&o.stdout);
    anyhow::ensure!(
        o.status.success(),
        "{} reconstruct {scene} failed: {}",
        bin.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    // "NAME: N iterations in S s (X it/s), ..."
    let line = text
        .lines()
        .find(|l| l.contains(" it/s)"))
        .context("no it/s line in reconstruct's output")?;
    let before = &line[..line.find(" it/s)").expect("found above")];
    let x = before.rsplit('(').next().unwrap_or_default();
    // "held-out PSNR X dB on all pixels, ..."
    let psnr = text
        .lines()
        .find_map(|l| l.strip_prefix("held-out PSNR "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(f64::NAN);
    // "step time: render A s, losses B s, backward C s, update D s, structure E s (...)"
    let mut stages = [f64::NAN; 5];
    if let Some(l) = text.lines().find_map(|l| l.strip_prefix("step time: ")) {
        let secs = l.split(',').filter_map(|part| {
            part.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
        });
        for (slot, v) in stages.iter_mut().zip(secs) {
            *slot = 1e3 * v / steps.max(1) as f64;
        }
    }
    Ok(Run {
        it_s: x.trim().parse()?,
        psnr,
        stages,
    })
}

/// One `reconstruct` run's it/s, held-out PSNR (dB) and ms per step of each stage.
#[derive(Clone, Copy)]
struct Run {
    it_s: f64,
    psnr: f64,
    stages: [f64; 5],
}

pub(super) fn baseline(
    bin: &Path,
    scenes: &[String],
    args: &SpeedArgs,
    lines: &mut Vec<String>,
) -> anyhow::Result<()> {
    let me = std::env::current_exe()?;
    let dir = std::env::temp_dir().join(format!("topogs-bench-speed-{}", std::process::id()));
    lines.push(format!(
        "\n`reconstruct SCENE --iters {} --device cpu` it/s and held-out PSNR, {} runs each, \
         alternated (baseline {}), then this binary on one rayon thread",
        args.steps,
        args.reps,
        bin.display()
    ));
    let avg =
        |v: &[Run], f: &dyn Fn(&Run) -> f64| v.iter().map(f).sum::<f64>() / v.len().max(1) as f64;
    let mean = |v: &[Run], k: usize| avg(v, &|r| if k == 0 { r.it_s } else { r.psnr });
    let fmt = |v: &[Run]| {
        v.iter()
            .map(|x| format!("{:.2}", x.it_s))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for scene in scenes {
        let (mut old, mut new, mut one) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..args.reps {
            old.push(reconstruct_it_s(
                bin,
                scene,
                args.steps,
                &dir.join("old"),
                None,
            )?);
            new.push(reconstruct_it_s(
                &me,
                scene,
                args.steps,
                &dir.join("new"),
                None,
            )?);
            one.push(reconstruct_it_s(
                &me,
                scene,
                args.steps,
                &dir.join("one"),
                Some(1),
            )?);
        }
        lines.push(format!(
            "  {scene:<12} baseline {} it/s (mean {:.2}, PSNR {:.3} dB)   this {} (mean {:.2}, \
             PSNR {:.3} dB)   x{:.2}, PSNR {:+.3} dB;   one thread {} (mean {:.2}): {} threads \
             x{:.2}",
            fmt(&old),
            mean(&old, 0),
            mean(&old, 1),
            fmt(&new),
            mean(&new, 0),
            mean(&new, 1),
            mean(&new, 0) / mean(&old, 0).max(1e-9),
            mean(&new, 1) - mean(&old, 1),
            fmt(&one),
            mean(&one, 0),
            rayon::current_num_threads(),
            mean(&new, 0) / mean(&one, 0).max(1e-9),
        ));
        let names = ["render", "losses", "backward", "update", "structure"];
        let cells: Vec<String> = names
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let (o, m) = (avg(&old, &|r| r.stages[k]), avg(&new, &|r| r.stages[k]));
                format!("{n} {o:.1} -> {m:.1} (x{:.2})", o / m.max(1e-9))
            })
            .collect();
        lines.push(format!(
            "  {scene:<12} ms per step, baseline -> this: {}",
            cells.join(", ")
        ));
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
