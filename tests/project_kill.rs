//! The kill test (issue 16 item 5): `topogs init DATASET --project DIR` replaces a saved
//! project and is killed with SIGKILL at random points of its save, 20 times; every time the
//! folder opens as a project equal to the previous save or to the new one, never a mix. The
//! kill points are drawn from the save's own span, timed from the "saving the project" line.

#[path = "it/support/mod.rs"]
mod support;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use topogs::project::Project;
use topogs::scene::synthetic;

const KILLS: usize = 20;

fn init_command(data: &Path, project: &Path, out: &Path) -> Command {
    let mut c = support::topogs(["init", data.to_str().unwrap(), "--no-masks"]);
    c.args(["--out", out.to_str().unwrap()])
        .args(["--project", project.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
    c
}

/// Runs the command until it prints the save's first line, then `delay` more (None: to the
/// end); returns the time from that line to the exit when it ran to the end.
fn run(mut c: Command, delay: Option<Duration>) -> Duration {
    let mut child = c.spawn().unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    loop {
        let l = lines
            .next()
            .expect("topogs init ended before it saved")
            .unwrap();
        if l.starts_with("saving the project") {
            break;
        }
    }
    let marked = Instant::now();
    match delay {
        Some(d) => {
            std::thread::sleep(d);
            let _ = child.kill();
            let _ = child.wait();
            Duration::ZERO
        }
        None => {
            for _ in lines.by_ref() {}
            assert!(child.wait().unwrap().success());
            marked.elapsed()
        }
    }
}

#[test]
fn a_save_killed_at_random_points_leaves_the_old_or_the_new_project() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    synthetic::generate(&support::small_spec("demo_room", 4, 160, 120))
        .unwrap()
        .save(&data)
        .unwrap();
    let (out, project) = (dir.path().join("out"), dir.path().join("project"));

    // The new save, run to the end into a folder of its own; its span sets the kill points.
    let reference = dir.path().join("reference");
    let span = (0..2)
        .map(|_| run(init_command(&data, &reference, &out), None))
        .max()
        .unwrap();
    let new = Project::load(&reference).unwrap();
    // The old save: another initialization (with the masks) of the same dataset.
    let mut old = new.clone();
    let ds = topogs::scene::Dataset::load(&data).unwrap();
    old.init = topogs::init::run(&ds, &Default::default(), &|_| {}).unwrap();
    assert_ne!(
        old, new,
        "the two saves must differ for the test to tell them apart"
    );

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let (mut olds, mut news, mut torn) = (0, 0, 0);
    for k in 0..KILLS {
        let _ = std::fs::remove_dir_all(&project);
        old.save(&project).unwrap();
        let delay = span.mul_f64(rng.random_range(0.0..1.2));
        run(init_command(&data, &project, &out), Some(delay));
        // A staging folder or two generations left behind: the kill landed inside the save.
        let entries = std::fs::read_dir(&project).unwrap().count();
        if entries > 2 {
            torn += 1;
        }
        let back = Project::load(&project)
            .unwrap_or_else(|e| panic!("kill {k} after {delay:?}: the project does not open: {e}"));
        if back == old {
            olds += 1;
        } else if back == new {
            news += 1;
        } else {
            panic!("kill {k} after {delay:?}: the project is neither the old nor the new save");
        }
    }
    println!(
        "{KILLS} kills within {:.1} ms of the save's start: {olds} old, {news} new, \
         {torn} left a staging folder or a second generation",
        span.as_secs_f64() * 1e3 * 1.2
    );
    assert_eq!(olds + news, KILLS);
    // A save after the kills cleans up whatever they left: one generation and the manifest.
    new.save(&project).unwrap();
    let left: Vec<_> = std::fs::read_dir(&project)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(left.len(), 2, "left after a clean save: {left:?}");
    assert_eq!(Project::load(&project).unwrap(), new);
}
