//! `topogs batch MANIFEST --out DIR`: every scene of the manifest that this shard owns
//! reconstructed by its own `topogs reconstruct` process into DIR/NAME, with its log beside
//! its output; scenes already done are skipped, a failed one is recorded and the next one
//! runs. `topogs batch-report DIR` (cli/batch_report.rs) gathers what the shards wrote.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;

use crate::batch::{
    error_line, Entry, Manifest, Marker, SceneState, Shard, DONE_FILE, FAILED_FILE, LOG_FILE,
    PLAN_FILE,
};
use crate::io;

/// Reconstruct many scenes, one `topogs reconstruct` process each, as one shard of many.
///
/// MANIFEST is a text file, one scene a line: a dataset (a folder, relative to the manifest's
/// own folder where it exists there, a built-in scene name or random:SEED) followed by
/// `reconstruct` options for it. `#` starts a comment; '...' and "..." quote. Each scene
/// writes into DIR/NAME (NAME from the dataset's, made unique), with `log.txt` (the run's
/// output), and `done.json` once it ended cleanly (written atomically: a scene killed half way
/// has none and is run again) or `failed.json` with the error. A rerun skips scenes done with
/// the same options and runs the others; a failing scene never stops the rest, but the batch
/// exits with an error when any failed.
///
/// Scenes are dealt to shards in turn (scene k to shard k mod N). The shard is `--shard I/N`,
/// or from a scheduler's environment: a Slurm job array (SLURM_ARRAY_TASK_ID,
/// SLURM_ARRAY_TASK_MIN, SLURM_ARRAY_TASK_COUNT) or a Kubernetes indexed Job
/// (JOB_COMPLETION_INDEX, with --shards N or TOPOGS_SHARDS set to the Job's completions); else
/// this process runs them all. docs/BATCH.md has a Slurm script and a Job manifest.
///
/// Examples:
///   topogs batch rooms.txt --out runs                 (every scene, one after another)
///   topogs batch rooms.txt --out runs --shard 1/4     (scenes 1, 5, 9, ... counting from 0)
///   topogs batch rooms.txt --out runs -- --iters 2000 (options for every scene; a line's win)
///   topogs batch-report runs                          (the table of every scene, and failures)
///
/// A manifest:
///   # dataset            reconstruct options
///   random:1             --iters 1500
///   data/kitchen         --pose-refine
///   /data/7scenes/chess
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct BatchArgs {
    /// The manifest: one dataset a line, optionally followed by `reconstruct` options.
    pub manifest: PathBuf,
    /// Folder of the batch: one folder per scene, and batch.json (the manifest as read).
    #[arg(long)]
    pub out: PathBuf,
    /// Run only shard I of N (from 0): scenes I, I + N, I + 2N, ... of the manifest.
    #[arg(long, value_name = "I/N", conflicts_with = "shards")]
    pub shard: Option<String>,
    /// The number of shards where the index comes from the environment
    /// (JOB_COMPLETION_INDEX; Slurm's count is read from SLURM_ARRAY_TASK_COUNT otherwise).
    #[arg(long, value_name = "N")]
    pub shards: Option<usize>,
    /// Run every scene of this shard again, done or not.
    #[arg(long)]
    pub force: bool,
    /// Say which scenes this shard owns and where each stands; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// `reconstruct` options for every scene, before each line's own (a line's win).
    #[arg(last = true, value_name = "OPTIONS")]
    pub common: Vec<String>,
}

/// The manifest as the batch's folder keeps it, for `batch-report`.
#[derive(serde::Serialize, serde::Deserialize)]
pub(super) struct Plan {
    pub manifest: String,
    pub common: Vec<String>,
    #[serde(flatten)]
    pub scenes: Manifest,
}

/// The shard this process runs, and where that came from.
fn shard(a: &BatchArgs) -> anyhow::Result<(Shard, String)> {
    if let Some(s) = &a.shard {
        return Ok((Shard::parse(s)?, format!("--shard {s}")));
    }
    let env = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    Ok(Shard::from_env(&env, a.shards)?
        .unwrap_or((Shard::ALL, "no shard given: every scene".to_string())))
}

pub fn run(a: BatchArgs) -> anyhow::Result<()> {
    let manifest = Manifest::read(&a.manifest)?;
    let (shard, from) = shard(&a)?;
    let mine: Vec<&Entry> = manifest.entries.iter().filter(|e| shard.owns(e)).collect();
    println!(
        "{}: {} scenes; shard {} of {} ({from}) runs {}",
        a.manifest.display(),
        manifest.entries.len(),
        shard.index,
        shard.count,
        mine.len()
    );
    if a.dry_run {
        for e in &mine {
            let state = SceneState::read(&a.out.join(&e.name), e, &a.common)?;
            println!("  {:<24} {}  ({})", e.name, describe(&state), e.dataset);
        }
        return Ok(());
    }
    io::create_dir_all(&a.out)?;
    // Every shard writes the same plan; a changed manifest's is the newest one's.
    let plan = Plan {
        manifest: a.manifest.display().to_string(),
        common: a.common.clone(),
        scenes: manifest.clone(),
    };
    io::write_json_atomic(&a.out.join(PLAN_FILE), &plan)?;
    let exe = std::env::current_exe().context("finding the topogs binary to run scenes with")?;
    let (mut ran, mut skipped, mut failed) = (0, 0, Vec::new());
    for (k, e) in mine.iter().enumerate() {
        let dir = a.out.join(&e.name);
        let state = SceneState::read(&dir, e, &a.common)?;
        let head = format!("[{}/{}] {}", k + 1, mine.len(), e.name);
        if let (SceneState::Done(m), false) = (&state, a.force) {
            println!("{head}: done before ({:.0} s), skipped", m.seconds);
            skipped += 1;
            continue;
        }
        if let SceneState::Changed(_) = state {
            println!("{head}: done before with other options; running again");
        }
        println!(
            "{head}: reconstructing {} (log: {})",
            e.dataset,
            dir.join(LOG_FILE).display()
        );
        let marker = run_scene(&exe, e, &a.common, &dir)?;
        ran += 1;
        match &marker.error {
            None => println!("{head}: done in {:.1} s", marker.seconds),
            Some(err) => {
                println!("{head}: FAILED after {:.1} s: {err}", marker.seconds);
                failed.push(format!("{}: {err}", e.name));
            }
        }
    }
    println!(
        "shard {} of {}: {ran} run, {skipped} done before, {} failed; `topogs batch-report {}` \
         gathers the shards",
        shard.index,
        shard.count,
        failed.len(),
        a.out.display()
    );
    anyhow::ensure!(
        failed.is_empty(),
        "{} of {} scenes failed (the others ran): {}",
        failed.len(),
        mine.len(),
        failed.join("; ")
    );
    Ok(())
}

fn describe(s: &SceneState) -> String {
    match s {
        SceneState::Pending => "to run".to_string(),
        SceneState::Done(m) => format!("done ({:.0} s)", m.seconds),
        SceneState::Changed(_) => "done with other options: to run again".to_string(),
        SceneState::Failed(m) => format!(
            "failed before, to run again: {}",
            m.error.as_deref().unwrap_or("?")
        ),
    }
}

/// Runs one scene's `reconstruct` into `dir` with its output in the log, and writes its
/// marker: done.json when it exited cleanly, failed.json with the error otherwise.
fn run_scene(exe: &Path, e: &Entry, common: &[String], dir: &Path) -> anyhow::Result<Marker> {
    io::create_dir_all(dir)?;
    for stale in [DONE_FILE, FAILED_FILE] {
        let p = dir.join(stale);
        if p.exists() {
            std::fs::remove_file(&p).with_context(|| format!("removing {}", p.display()))?;
        }
    }
    let log_path = dir.join(LOG_FILE);
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("creating {}", log_path.display()))?;
    let err_log = log
        .try_clone()
        .with_context(|| format!("opening {} twice", log_path.display()))?;
    let t = Instant::now();
    let status = Command::new(exe)
        .arg("reconstruct")
        .arg(&e.dataset)
        .arg("--out")
        .arg(dir)
        .args(e.options_with(common))
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err_log)
        .status();
    let seconds = t.elapsed().as_secs_f64();
    let error = match status {
        Ok(s) if s.success() => None,
        Ok(s) => {
            let text = std::fs::read_to_string(&log_path).unwrap_or_default();
            Some(error_line(&text).unwrap_or_else(|| format!("reconstruct ended with {s}")))
        }
        Err(err) => Some(format!("could not start {}: {err}", exe.display())),
    };
    let marker = Marker {
        index: e.index,
        dataset: e.dataset.clone(),
        options: e.options_with(common),
        seconds,
        error,
    };
    let file = if marker.error.is_none() {
        DONE_FILE
    } else {
        FAILED_FILE
    };
    io::write_json_atomic(&dir.join(file), &marker)?;
    Ok(marker)
}
