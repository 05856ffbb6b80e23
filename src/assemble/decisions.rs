//! The user's decisions per global adjacency (`Auto`, `Accept`, `Reject`), keyed by the plane
//! pair so that they survive re-running assembly on new plane parameters, and their file
//! `decisions.json`: `{"decisions": [{"planes": [i, j], "decision": "accept"}]}`. Checking a
//! decision against the planes (does the plane exist, can an accepted pair meet at all) lives
//! here too; applying it is `verify`'s business.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::io::{self, IoError};
use crate::model::geometry::Plane;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Decision {
    /// Verification decides (median mu under the threshold, planes not near-parallel).
    #[default]
    Auto,
    /// Kept even when verification would drop it (refused if the planes are parallel).
    Accept,
    /// Removed: no edge, no vertex that only it supported, no trimming of either plane by it.
    Reject,
}

/// Decisions per unordered plane pair, stored as (smaller id, larger id), and per inferred
/// corner (gap closing, `close`), keyed by its three planes ascending.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Decisions {
    by_pair: BTreeMap<(usize, usize), Decision>,
    by_corner: BTreeMap<[usize; 3], Decision>,
}

#[derive(Debug, thiserror::Error)]
pub enum DecisionError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DecisionsFile {
    decisions: Vec<DecisionEntry>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    corners: Vec<CornerEntry>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CornerEntry {
    planes: [usize; 3],
    decision: Decision,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DecisionEntry {
    planes: [usize; 2],
    decision: Decision,
}

/// The smallest angle between two planes (degrees, 0..=90), whatever their normals' signs.
pub fn plane_angle_deg(a: &Plane, b: &Plane) -> f64 {
    let (na, nb) = (a.normal, b.normal);
    let c = (na.normalize().dot(nb.normalize())).abs().min(1.0);
    c.acos().to_degrees()
}

fn key(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

impl Decisions {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn set(&mut self, a: usize, b: usize, decision: Decision) {
        if decision == Decision::Auto {
            self.by_pair.remove(&key(a, b));
        } else {
            self.by_pair.insert(key(a, b), decision);
        }
    }

    pub fn get(&self, a: usize, b: usize) -> Decision {
        self.by_pair.get(&key(a, b)).copied().unwrap_or_default()
    }

    /// Pairs with a decision other than `Auto`, ascending.
    pub fn iter(&self) -> impl Iterator<Item = ((usize, usize), Decision)> + '_ {
        self.by_pair.iter().map(|(k, v)| (*k, *v))
    }

    pub fn is_empty(&self) -> bool {
        self.by_pair.is_empty() && self.by_corner.is_empty()
    }

    /// The decision on closing a gap at the corner of three planes (any order).
    pub fn corner(&self, planes: [usize; 3]) -> Decision {
        let mut k = planes;
        k.sort_unstable();
        self.by_corner.get(&k).copied().unwrap_or_default()
    }

    pub fn set_corner(&mut self, planes: [usize; 3], decision: Decision) {
        let mut k = planes;
        k.sort_unstable();
        if decision == Decision::Auto {
            self.by_corner.remove(&k);
        } else {
            self.by_corner.insert(k, decision);
        }
    }

    /// Corners with a decision other than `Auto`, ascending.
    pub fn corners(&self) -> impl Iterator<Item = ([usize; 3], Decision)> + '_ {
        self.by_corner.iter().map(|(k, v)| (*k, *v))
    }

    /// Reads `decisions.json`. A pair named twice, or a plane paired with itself, is refused
    /// (which of two contradicting lines was meant cannot be guessed).
    pub fn load(path: &Path) -> Result<Self, DecisionError> {
        let file: DecisionsFile = io::read_json(path)?;
        Self::from_file(file, path)
    }

    /// Parses `decisions.json` already read from `path` (which names it in errors).
    pub fn from_json(path: &Path, bytes: &[u8]) -> Result<Self, DecisionError> {
        let file: DecisionsFile = io::parse_json(path, bytes)?;
        Self::from_file(file, path)
    }

    fn from_file(file: DecisionsFile, path: &Path) -> Result<Self, DecisionError> {
        let invalid = |problem: String| DecisionError::Invalid {
            path: io::show(path),
            problem,
        };
        let mut out = Decisions::new();
        let mut seen = BTreeMap::new();
        for (k, e) in file.decisions.iter().enumerate() {
            let [a, b] = e.planes;
            if a == b {
                return Err(invalid(format!("decision {k} pairs plane {a} with itself")));
            }
            if let Some(first) = seen.insert(key(a, b), k) {
                return Err(invalid(format!(
                    "decisions {first} and {k} both name planes [{}, {}]",
                    a.min(b),
                    a.max(b)
                )));
            }
            out.set(a, b, e.decision);
        }
        for (k, e) in file.corners.iter().enumerate() {
            let mut t = e.planes;
            t.sort_unstable();
            if t[0] == t[1] || t[1] == t[2] {
                return Err(invalid(format!(
                    "corner decision {k} names a plane twice: {:?}",
                    e.planes
                )));
            }
            if out.by_corner.contains_key(&t) {
                return Err(invalid(format!("corner {t:?} is decided twice")));
            }
            out.set_corner(t, e.decision);
        }
        Ok(out)
    }

    pub fn save(&self, path: &Path) -> Result<(), IoError> {
        io::write_atomic(path, &self.to_json())
    }

    /// The bytes `save` writes.
    pub fn to_json(&self) -> Vec<u8> {
        let file = DecisionsFile {
            decisions: self
                .iter()
                .map(|((a, b), decision)| DecisionEntry {
                    planes: [a, b],
                    decision,
                })
                .collect(),
            corners: self
                .corners()
                .map(|(planes, decision)| CornerEntry { planes, decision })
                .collect(),
        };
        serde_json::to_vec_pretty(&file).expect("serializing plain data cannot fail")
    }

    /// Checks the decisions against the planes they will be applied to: every plane named
    /// must exist, and an accepted pair must not be (near-)parallel, since two parallel
    /// planes have no intersection line to make an edge of. The message names the pair.
    pub fn check(&self, planes: &[Plane], min_angle_deg: f64) -> Result<(), String> {
        for ((a, b), d) in self.iter() {
            if b >= planes.len() {
                return Err(format!(
                    "decision for planes [{a}, {b}] names plane {b}, which does not exist \
                     (the model has {} planes, ids 0 to {})",
                    planes.len(),
                    planes.len().saturating_sub(1)
                ));
            }
            if d == Decision::Accept {
                let angle = plane_angle_deg(&planes[a], &planes[b]);
                if angle < min_angle_deg {
                    return Err(format!(
                        "cannot accept planes [{a}, {b}]: they are {angle:.1} degrees apart \
                         (under the {min_angle_deg} degree minimum), so they have no usable \
                         intersection line"
                    ));
                }
            }
        }
        for (t, _) in self.corners() {
            if t[2] >= planes.len() {
                return Err(format!(
                    "corner decision {t:?} names plane {}, which does not exist (the model has \
                     {} planes)",
                    t[2],
                    planes.len()
                ));
            }
        }
        Ok(())
    }
}
