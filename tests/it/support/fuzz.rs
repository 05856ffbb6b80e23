//! The fuzz suite's harness: seeded, bounded mutations of real files we wrote (byte flips,
//! truncations, insertions, huge numbers and NaN in binary words; field deletions, swapped
//! indices, huge numbers and wrong types in JSON; bad tokens and lost lines in text), a reader
//! run on each mutated file under `catch_unwind`, and a tally per reader. A case fails when
//! the reader panics, or refuses the file with an error that does not name it.

#![allow(dead_code)]

use std::cell::{Cell, RefCell};
use std::fs;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Once;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

/// Cases per reader; `TOPOGS_FUZZ_CASES` raises it for a longer local run.
pub fn cases(default: usize) -> usize {
    std::env::var("TOPOGS_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    Binary,
    Json,
    Text,
}

thread_local! {
    static IN_CASE: Cell<bool> = const { Cell::new(false) };
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

/// Panics inside a case are recorded, not printed; any other panic (a failed assertion of the
/// test itself) still reports as usual.
fn install_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let default = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if IN_CASE.with(|c| c.get()) {
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                LAST_PANIC.with(|p| *p.borrow_mut() = format!("{info}{at}"));
            } else {
                default(info);
            }
        }));
    });
}

pub struct Rngs(pub ChaCha8Rng);

impl Rngs {
    pub fn seeded(name: &str) -> Self {
        let seed = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        Rngs(ChaCha8Rng::seed_from_u64(seed))
    }
}

const HUGE_U64: [u64; 6] = [
    u64::MAX,
    1 << 40,
    4_294_967_296,
    u32::MAX as u64,
    0,
    1 << 31,
];

pub fn mutate_binary(rng: &mut ChaCha8Rng, orig: &[u8], header_len: usize) -> Vec<u8> {
    let mut b = orig.to_vec();
    if b.is_empty() {
        return vec![rng.random()];
    }
    let rounds = rng.random_range(1..=3);
    for _ in 0..rounds {
        // Headers hold the counts and sizes: aim there often.
        let span = if rng.random_bool(0.4) {
            header_len.clamp(1, b.len())
        } else {
            b.len()
        };
        let at = rng.random_range(0..span);
        match rng.random_range(0..7) {
            0 => b[at] ^= 1 << rng.random_range(0..8),
            1 => b[at] = rng.random(),
            2 => b.truncate(rng.random_range(0..b.len().max(1))),
            3 => {
                let extra: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
                b.splice(at..at, extra);
            }
            4 => {
                let v = HUGE_U64[rng.random_range(0..HUGE_U64.len())].to_le_bytes();
                let n = if rng.random_bool(0.5) { 4 } else { 8 };
                let at = at.min(b.len().saturating_sub(n));
                let at = at - at % n;
                for (i, x) in v[..n].iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + i) {
                        *slot = *x;
                    }
                }
            }
            5 => {
                let nan = if rng.random_bool(0.5) {
                    f32::NAN.to_le_bytes().to_vec()
                } else {
                    f32::INFINITY.to_le_bytes().to_vec()
                };
                let at = at - at % 4;
                for (i, x) in nan.iter().enumerate() {
                    if let Some(slot) = b.get_mut(at + i) {
                        *slot = *x;
                    }
                }
            }
            _ => {
                let end = (at + rng.random_range(1..64)).min(b.len());
                b.drain(at..end);
            }
        }
        if b.is_empty() {
            break;
        }
    }
    b
}

fn leaf_paths(v: &Value, path: &mut Vec<PathStep>, out: &mut Vec<Vec<PathStep>>) {
    out.push(path.clone());
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                path.push(PathStep::Key(k.clone()));
                leaf_paths(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(PathStep::Index(i));
                leaf_paths(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

#[derive(Clone, Debug)]
pub enum PathStep {
    Key(String),
    Index(usize),
}

/// The path with array indices dropped: nodes of one field share it, so that each field is
/// picked as often as any other, not in proportion to how many entries its arrays hold.
fn schema(p: &[PathStep]) -> String {
    p.iter()
        .map(|s| match s {
            PathStep::Key(k) => k.as_str(),
            PathStep::Index(_) => "*",
        })
        .collect::<Vec<_>>()
        .join(".")
}

fn node_mut<'a>(v: &'a mut Value, p: &[PathStep]) -> Option<&'a mut Value> {
    let mut cur = v;
    for s in p {
        cur = match s {
            PathStep::Key(k) => cur.get_mut(k)?,
            PathStep::Index(i) => cur.get_mut(*i)?,
        };
    }
    Some(cur)
}

fn replacement(rng: &mut ChaCha8Rng, old: &Value) -> Value {
    let small = || -> Value { 0.into() };
    match rng.random_range(0..12) {
        0 => Value::from(1e300),
        1 => Value::from(-1),
        2 => Value::from(u64::MAX),
        3 => Value::from(4_294_967_296u64),
        4 => Value::Null,
        5 => Value::from("x"),
        6 => Value::Array(vec![]),
        7 => small(),
        8 => Value::from(-1e-9),
        // A nearby index: the commonest hand edit, and the one a bounds check must catch.
        _ => match old.as_i64() {
            Some(i) => Value::from(i + rng.random_range(-3..=6)),
            None => Value::from(rng.random_range(-2..40)),
        },
    }
}

pub fn mutate_json(rng: &mut ChaCha8Rng, orig: &[u8]) -> Vec<u8> {
    let Ok(mut v) = serde_json::from_slice::<Value>(orig) else {
        return mutate_binary(rng, orig, 64);
    };
    if rng.random_bool(0.15) {
        return mutate_text(rng, orig);
    }
    let mut paths = Vec::new();
    leaf_paths(&v, &mut Vec::new(), &mut paths);
    let mut groups: std::collections::BTreeMap<String, Vec<Vec<PathStep>>> = Default::default();
    for p in paths.into_iter().filter(|p| !p.is_empty()) {
        groups.entry(schema(&p)).or_default().push(p);
    }
    if groups.is_empty() {
        return mutate_binary(rng, orig, 64);
    }
    let rounds = rng.random_range(1..=2);
    for _ in 0..rounds {
        let keys: Vec<&String> = groups.keys().collect();
        let g = &groups[keys[rng.random_range(0..keys.len())]];
        let p = &g[rng.random_range(0..g.len())];
        let (last, parent) = p.split_last().expect("non-empty");
        match rng.random_range(0..4) {
            // Delete the field or the array entry.
            0 => {
                if let Some(par) = node_mut(&mut v, parent) {
                    match (par, last) {
                        (Value::Object(m), PathStep::Key(k)) => {
                            m.remove(k);
                        }
                        (Value::Array(a), PathStep::Index(i)) if *i < a.len() => {
                            a.remove(*i);
                        }
                        _ => {}
                    }
                }
            }
            // Duplicate an array entry.
            1 => {
                if let Some(Value::Array(a)) = node_mut(&mut v, parent) {
                    if let PathStep::Index(i) = last {
                        if let Some(x) = a.get(*i).cloned() {
                            a.push(x);
                        }
                    }
                }
            }
            _ => {
                if let Some(n) = node_mut(&mut v, p) {
                    *n = replacement(rng, n);
                }
            }
        }
    }
    serde_json::to_vec(&v).expect("a Value serializes")
}

const BAD_TOKENS: [&str; 10] = [
    "nan",
    "inf",
    "-inf",
    "-1",
    "1e308",
    "4294967296",
    "18446744073709551616",
    "x",
    "",
    "0",
];

pub fn mutate_text(rng: &mut ChaCha8Rng, orig: &[u8]) -> Vec<u8> {
    let Ok(text) = std::str::from_utf8(orig) else {
        return mutate_binary(rng, orig, 64);
    };
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    if lines.is_empty() || rng.random_bool(0.15) {
        return mutate_binary(rng, orig, orig.len());
    }
    let rounds = rng.random_range(1..=2);
    for _ in 0..rounds {
        if lines.is_empty() {
            break;
        }
        let li = rng.random_range(0..lines.len());
        match rng.random_range(0..5) {
            0 => {
                lines.remove(li);
            }
            1 => {
                let l = lines[li].clone();
                lines.insert(li, l);
            }
            2 => {
                let mut words: Vec<&str> = lines[li].split_whitespace().collect();
                if !words.is_empty() {
                    words.pop();
                }
                lines[li] = words.join(" ");
            }
            _ => {
                let mut words: Vec<String> =
                    lines[li].split_whitespace().map(String::from).collect();
                if !words.is_empty() {
                    let wi = rng.random_range(0..words.len());
                    words[wi] = BAD_TOKENS[rng.random_range(0..BAD_TOKENS.len())].into();
                }
                lines[li] = words.join(" ");
            }
        }
    }
    let mut out = lines.join("\n");
    out.push('\n');
    out.into_bytes()
}

pub fn mutate(rng: &mut ChaCha8Rng, kind: Kind, orig: &[u8]) -> Vec<u8> {
    match kind {
        Kind::Binary => mutate_binary(rng, orig, 256),
        Kind::Json => mutate_json(rng, orig),
        Kind::Text => mutate_text(rng, orig),
    }
}

/// One reader's tally.
#[derive(Debug, Default)]
pub struct Tally {
    pub cases: usize,
    pub read: usize,
    pub refused: usize,
    pub panics: Vec<String>,
    pub unnamed: Vec<String>,
}

/// Runs `cases` mutations of the files in `targets` (paths in a folder the reader reads; one
/// target mutated per case, restored after it) through `read`, whose error must contain
/// `named(target)`. Prints the tally and fails on any panic or unnamed error.
pub fn fuzz(
    reader: &str,
    cases: usize,
    targets: &[(PathBuf, Kind)],
    named: &dyn Fn(&Path) -> String,
    read: &mut dyn FnMut(&Path) -> Result<(), String>,
) -> Tally {
    install_hook();
    let mut rng = Rngs::seeded(reader).0;
    let originals: Vec<Vec<u8>> = targets
        .iter()
        .map(|(p, _)| fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .collect();
    for (i, (p, _)) in targets.iter().enumerate() {
        // The unmutated files must read, or every case would only test one error path.
        if let Err(e) = read(p) {
            panic!(
                "{reader}: the unmutated {} does not read: {e}",
                targets[i].0.display()
            );
        }
    }
    let mut t = Tally {
        cases,
        ..Default::default()
    };
    for case in 0..cases {
        let ti = rng.random_range(0..targets.len());
        let (path, kind) = &targets[ti];
        let bytes = mutate(&mut rng, *kind, &originals[ti]);
        fs::write(path, &bytes).unwrap();
        IN_CASE.with(|c| c.set(true));
        let r = panic::catch_unwind(AssertUnwindSafe(|| read(path)));
        IN_CASE.with(|c| c.set(false));
        match r {
            Ok(Ok(())) => t.read += 1,
            Ok(Err(e)) => {
                t.refused += 1;
                let want = named(path);
                if !e.contains(&want) {
                    t.unnamed
                        .push(format!("case {case} ({}): {e}", path.display()));
                }
            }
            Err(_) => {
                let msg = LAST_PANIC.with(|p| p.borrow().clone());
                t.panics
                    .push(format!("case {case} ({}): {msg}", path.display()));
                let keep = std::env::temp_dir().join(format!("topogs-fuzz-{reader}-{case}"));
                let _ = fs::write(&keep, &bytes);
            }
        }
        fs::write(path, &originals[ti]).unwrap();
    }
    println!(
        "fuzz {reader}: {} cases, {} read, {} refused naming the file, {} panics, {} errors not naming the file",
        t.cases,
        t.read,
        t.refused,
        t.panics.len(),
        t.unnamed.len()
    );
    assert!(
        t.panics.is_empty() && t.unnamed.is_empty(),
        "{reader}: {} panics (inputs kept in {}), {} unnamed errors:\n{}",
        t.panics.len(),
        std::env::temp_dir().display(),
        t.unnamed.len(),
        t.panics
            .iter()
            .chain(&t.unnamed)
            .take(12)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n")
    );
    t
}

/// The file's name: what an error about it must contain.
pub fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}
