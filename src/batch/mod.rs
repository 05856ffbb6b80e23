//! Batches of reconstructions for a cluster's scheduler to spread: the manifest (one dataset a
//! line, with `reconstruct` options), the scenes' folder names, which scenes a shard owns (from
//! `--shard I/N`, a Slurm job array or a Kubernetes indexed Job), and the markers that say a
//! scene is done or failed. Running the scenes is the CLI's (`topogs batch`, one
//! `reconstruct` process per scene); this module holds what every shard must agree on.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::{self, IoError};

/// Written atomically into a scene's folder when its reconstruction exited cleanly.
pub const DONE_FILE: &str = "done.json";
/// Written into a scene's folder when its reconstruction failed: the error and the exit.
pub const FAILED_FILE: &str = "failed.json";
/// The scene's `reconstruct` output, stdout and stderr together.
pub const LOG_FILE: &str = "log.txt";
/// The manifest as every shard read it, in the batch's folder: what `batch-report` lists.
pub const PLAN_FILE: &str = "batch.json";

#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("{path}:{line}: {problem}")]
    Manifest {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error("{path}: no scene in the manifest (one dataset a line; # starts a comment)")]
    Empty { path: PathBuf },
    #[error("{0}")]
    Shard(String),
    #[error(transparent)]
    Io(#[from] IoError),
}

/// One line of the manifest: a dataset and the `reconstruct` options for it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Entry {
    /// Position in the manifest (from 0): what shards divide and reports order by.
    pub index: usize,
    /// The manifest's line number (from 1), for messages.
    pub line: usize,
    /// A folder (resolved against the manifest's folder where it exists there) or a built-in
    /// scene name as `reconstruct` takes it.
    pub dataset: String,
    pub options: Vec<String>,
    /// The scene's folder under the batch's output: from the dataset's name, unique in the
    /// manifest.
    pub name: String,
}

impl Entry {
    /// The options its `reconstruct` runs with: the batch's `common` ones, then the line's
    /// (which win, as a later flag overrides an earlier one).
    pub fn options_with(&self, common: &[String]) -> Vec<String> {
        common.iter().chain(&self.options).cloned().collect()
    }
}

/// The scenes of a batch, in the manifest's order.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub entries: Vec<Entry>,
}

/// Options a manifest line may not give, as the batch sets them per scene.
const RESERVED: &[&str] = &["--out"];

impl Manifest {
    /// Reads and parses `path`; relative dataset paths that exist beside the manifest are
    /// made absolute, so a shard started from any folder reads the same datasets.
    pub fn read(path: &Path) -> Result<Manifest, BatchError> {
        let text = io::read_string(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        Manifest::parse(&text, path, base)
    }

    /// Parses a manifest's text (`path` names it in errors; `base` is where relative
    /// datasets are looked for).
    pub fn parse(text: &str, path: &Path, base: &Path) -> Result<Manifest, BatchError> {
        let mut entries: Vec<Entry> = Vec::new();
        for (k, raw) in text.lines().enumerate() {
            let line = k + 1;
            let bad = |problem: String| BatchError::Manifest {
                path: path.to_path_buf(),
                line,
                problem,
            };
            let words = split_words(raw).map_err(bad)?;
            let Some((dataset, options)) = words.split_first() else {
                continue;
            };
            if dataset.starts_with('-') {
                return Err(bad(format!(
                    "a line starts with the dataset, not an option ({dataset})"
                )));
            }
            if let Some(o) = options.iter().find(|o| {
                RESERVED
                    .iter()
                    .any(|r| o == r || o.starts_with(&format!("{r}=")))
            }) {
                return Err(bad(format!(
                    "{o} is set by the batch (each scene writes into its own folder under \
                     --out)"
                )));
            }
            let local = base.join(dataset);
            let dataset = if Path::new(dataset).is_relative() && local.exists() {
                std::path::absolute(&local)
                    .unwrap_or(local)
                    .to_string_lossy()
                    .into_owned()
            } else {
                dataset.clone()
            };
            let stem = folder_name(&dataset);
            let taken = |n: &str| entries.iter().any(|e| e.name == n);
            let mut name = stem.clone();
            let mut k = 2;
            while taken(&name) {
                name = format!("{stem}-{k}");
                k += 1;
            }
            entries.push(Entry {
                index: entries.len(),
                line,
                dataset,
                options: options.to_vec(),
                name,
            });
        }
        if entries.is_empty() {
            return Err(BatchError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Manifest { entries })
    }
}

/// A line's words: split at white space, with '...' and "..." quoting (no escapes inside
/// single quotes, \" and \\ inside double ones) and `#` starting a comment outside quotes.
pub fn split_words(line: &str) -> Result<Vec<String>, String> {
    let mut words = Vec::new();
    let mut word: Option<String> = None;
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        match c {
            '#' if word.is_none() => break,
            c if c.is_whitespace() => {
                if let Some(w) = word.take() {
                    words.push(w);
                }
            }
            '\'' | '"' => {
                let w = word.get_or_insert_with(String::new);
                loop {
                    match chars.next() {
                        None => return Err(format!("the quote {c} is not closed")),
                        Some(q) if q == c => break,
                        Some('\\') if c == '"' => match chars.next() {
                            Some(e) => w.push(e),
                            None => return Err(format!("the quote {c} is not closed")),
                        },
                        Some(q) => w.push(q),
                    }
                }
            }
            c => word.get_or_insert_with(String::new).push(c),
        }
    }
    if let Some(w) = word {
        words.push(w);
    }
    Ok(words)
}

/// A folder name for `dataset`: a path's last part, a built-in's name, `random:7` as
/// `random-7`; characters a file system or a shell could mind become `_`.
pub fn folder_name(dataset: &str) -> String {
    let trimmed = dataset.trim_end_matches(['/', '\\']);
    let last = Path::new(trimmed)
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| trimmed.to_string());
    let last = last.strip_suffix(".json").unwrap_or(&last);
    let name: String = last
        .chars()
        .map(|c| match c {
            ':' => '-',
            c if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') => c,
            _ => '_',
        })
        .collect();
    let name = name.trim_start_matches('.');
    if name.is_empty() {
        "scene".to_string()
    } else {
        name.to_string()
    }
}

/// One shard of a batch: scene k belongs to shard `k % count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    pub fn new(index: usize, count: usize) -> Result<Shard, BatchError> {
        if count == 0 || index >= count {
            return Err(BatchError::Shard(format!(
                "shard {index} of {count}: the index counts from 0 and must be under the count"
            )));
        }
        Ok(Shard { index, count })
    }

    /// `I/N`, as `--shard` takes it.
    pub fn parse(s: &str) -> Result<Shard, BatchError> {
        let bad = || BatchError::Shard(format!("--shard {s}: expected I/N, e.g. 0/4"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let i = i.trim().parse().map_err(|_| bad())?;
        let n = n.trim().parse().map_err(|_| bad())?;
        Shard::new(i, n)
    }

    pub fn owns(&self, e: &Entry) -> bool {
        e.index % self.count == self.index
    }

    /// The shard a scheduler's environment names, with where it came from: a Slurm job
    /// array (`SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, over its step, of
    /// `SLURM_ARRAY_TASK_COUNT`) or a Kubernetes indexed Job (`JOB_COMPLETION_INDEX`, of
    /// `shards` or, without it, `TOPOGS_SHARDS`: the Job's `completions`, which Kubernetes
    /// does not put into the environment). None where neither is set.
    pub fn from_env(
        env: &dyn Fn(&str) -> Option<String>,
        shards: Option<usize>,
    ) -> Result<Option<(Shard, String)>, BatchError> {
        let number = |var: &str| -> Result<Option<usize>, BatchError> {
            env(var)
                .map(|v| {
                    v.trim()
                        .parse::<usize>()
                        .map_err(|_| BatchError::Shard(format!("{var}={v} is not a whole number")))
                })
                .transpose()
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let count = match shards {
                Some(n) => n,
                None => number("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| {
                    BatchError::Shard(
                        "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_COUNT is not; give \
                         --shards N"
                            .into(),
                    )
                })?,
            };
            let offset = id.checked_sub(min).ok_or_else(|| {
                BatchError::Shard(format!(
                    "SLURM_ARRAY_TASK_ID={id} is under SLURM_ARRAY_TASK_MIN={min}"
                ))
            })?;
            let shard = Shard::new(offset / step, count)?;
            return Ok(Some((
                shard,
                format!("Slurm array task {id} (shard {} of {count})", shard.index),
            )));
        }
        if let Some(index) = number("JOB_COMPLETION_INDEX")? {
            let count = match shards {
                Some(n) => n,
                None => number("TOPOGS_SHARDS")?.ok_or_else(|| {
                    BatchError::Shard(
                        "JOB_COMPLETION_INDEX is set but the number of shards is not: give \
                         --shards N or TOPOGS_SHARDS (the Job's completions)"
                            .into(),
                    )
                })?,
            };
            let shard = Shard::new(index, count)?;
            return Ok(Some((
                shard,
                format!("Kubernetes completion index {index} of {count}"),
            )));
        }
        Ok(None)
    }
}

/// What a done or failed marker records of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    pub index: usize,
    pub dataset: String,
    /// Every option it ran with (the batch's and the line's).
    pub options: Vec<String>,
    pub seconds: f64,
    /// The error (the last `error:` line of the log, or how the process ended); none when done.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Where a scene of a batch stands, read from its folder.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneState {
    /// Never started, or started and killed before it ended (no marker).
    Pending,
    Done(Marker),
    /// Done, but with other options than the manifest gives now: run again.
    Changed(Marker),
    Failed(Marker),
}

impl SceneState {
    /// `common`: the options the batch gives every scene, before the line's.
    pub fn read(scene_dir: &Path, e: &Entry, common: &[String]) -> Result<SceneState, BatchError> {
        let marker = |file: &str| -> Result<Option<Marker>, BatchError> {
            let p = scene_dir.join(file);
            Ok(if p.exists() {
                Some(io::read_json(&p)?)
            } else {
                None
            })
        };
        if let Some(m) = marker(DONE_FILE)? {
            return Ok(
                if m.dataset == e.dataset && m.options == e.options_with(common) {
                    SceneState::Done(m)
                } else {
                    SceneState::Changed(m)
                },
            );
        }
        Ok(match marker(FAILED_FILE)? {
            Some(m) => SceneState::Failed(m),
            None => SceneState::Pending,
        })
    }
}

/// The last line of a log that says what went wrong (`error: ...`, or a panic's message).
pub fn error_line(log: &str) -> Option<String> {
    log.lines()
        .rev()
        .find(|l| l.starts_with("error:") || l.contains("panicked at"))
        .map(|l| l.strip_prefix("error:").unwrap_or(l).trim().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Manifest, BatchError> {
        Manifest::parse(text, Path::new("m.txt"), Path::new("/nonexistent"))
    }

    #[test]
    fn lines_give_datasets_options_and_unique_folders() {
        let m = parse(
            "# rooms\n\nrandom:3 --iters 200\n  data/kitchen/ --observe init # real\n\
             other/kitchen \"--train-params\" 'a b.json'\n",
        )
        .unwrap();
        let names: Vec<_> = m.entries.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["random-3", "kitchen", "kitchen-2"]);
        assert_eq!(m.entries[0].options, ["--iters", "200"]);
        assert_eq!(m.entries[1].options, ["--observe", "init"]);
        assert_eq!(m.entries[2].options, ["--train-params", "a b.json"]);
        assert_eq!(
            m.entries.iter().map(|e| e.line).collect::<Vec<_>>(),
            [3, 4, 5]
        );
    }

    #[test]
    fn bad_lines_name_the_line_and_the_problem() {
        let e = parse("demo\nrandom:1 --out x\n").unwrap_err().to_string();
        assert!(e.starts_with("m.txt:2:") && e.contains("--out"), "{e}");
        let e = parse("demo 'open\n").unwrap_err().to_string();
        assert!(e.contains("m.txt:1:") && e.contains("not closed"), "{e}");
        let e = parse("--iters 3\n").unwrap_err().to_string();
        assert!(e.contains("starts with the dataset"), "{e}");
        assert!(matches!(
            parse("# nothing\n"),
            Err(BatchError::Empty { .. })
        ));
    }

    #[test]
    fn shards_split_the_scenes_and_read_the_schedulers() {
        let m = parse("a\nb\nc\nd\ne\n").unwrap();
        let of = |s: Shard| {
            m.entries
                .iter()
                .filter(|e| s.owns(e))
                .map(|e| e.name.clone())
                .collect::<Vec<_>>()
        };
        assert_eq!(of(Shard::parse("0/2").unwrap()), ["a", "c", "e"]);
        assert_eq!(of(Shard::parse("1/2").unwrap()), ["b", "d"]);
        assert!(Shard::parse("2/2").is_err() && Shard::parse("x").is_err());
        let env = |vars: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                vars.iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        let (s, _) = Shard::from_env(&slurm, None).unwrap().unwrap();
        assert_eq!(s, Shard { index: 2, count: 4 });
        let k8s = env(&[("JOB_COMPLETION_INDEX", "1"), ("TOPOGS_SHARDS", "3")]);
        let (s, _) = Shard::from_env(&k8s, None).unwrap().unwrap();
        assert_eq!(s, Shard { index: 1, count: 3 });
        let (s, _) = Shard::from_env(&k8s, Some(2)).unwrap().unwrap();
        assert_eq!(s, Shard { index: 1, count: 2 });
        let no_count = env(&[("JOB_COMPLETION_INDEX", "0")]);
        assert!(Shard::from_env(&no_count, None).is_err());
        assert_eq!(Shard::from_env(&env(&[]), None).unwrap(), None);
    }

    #[test]
    fn folder_names_are_plain() {
        assert_eq!(folder_name("random:12"), "random-12");
        assert_eq!(folder_name("/data/7scenes/chess/"), "chess");
        assert_eq!(folder_name("assets/scenes/l_room.json"), "l_room");
        assert_eq!(folder_name("my room (1)"), "my_room__1_");
        assert_eq!(folder_name("/"), "scene");
    }
}
