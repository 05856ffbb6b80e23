//! The document the app edits: the dataset, the initialization, the user's decision per
//! adjacency and the assembled model. Panels never change it directly: they return `Command`s,
//! and `Document::apply` is the one place that changes it, recording the inverse of each command
//! so that undo and redo are a matter of replaying inverses. The optimizer's current planes and
//! per-adjacency statistics (`OptimizerOutput`) are set from the trainer's snapshots, not by
//! commands: they are progress, not edits, so undo leaves them alone.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::topology::EdgeStats;
use crate::init::InitResult;
use crate::model::geometry::Plane;
use crate::model::measure::Measurement;
use crate::model::StructuredModel;
use crate::scene::Dataset;

pub use crate::assemble::{Decision, Decisions};

/// A plane pair, smaller id first: the key that decisions survive re-assembly under.
pub type PlanePair = [usize; 2];

pub fn pair(a: usize, b: usize) -> PlanePair {
    [a.min(b), a.max(b)]
}

#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Set the decisions of several adjacencies at once (one undo step).
    SetDecisions(Vec<(PlanePair, Decision)>),
    /// Accept, reject or leave to the evidence the gap closing at one inferred corner (its
    /// three planes).
    SetCornerDecision([usize; 3], Decision),
    SetModel(Option<Box<StructuredModel>>),
    /// Replace the recorded measurements (adding, removing or clearing them is one of these).
    SetMeasurements(Vec<Measurement>),
}

/// What the joint optimization has produced so far, as the panels and assembly need it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OptimizerOutput {
    pub iteration: u32,
    /// Current parameters of global plane i at index i; a merged plane takes those of the
    /// plane it was merged into, a pruned one keeps its last values.
    pub planes: Vec<Plane>,
    /// mu, sigma2 and w per global adjacency id, averaged over the training views that see it.
    pub adjacencies: BTreeMap<usize, EdgeStats>,
}

pub struct Document {
    /// What the document was opened from (a dataset folder, a scene spec or `demo`), which a
    /// saved project refers to.
    pub source: String,
    /// Shared (never changed once open) so the trainer thread takes them without a copy.
    pub dataset: Arc<Dataset>,
    pub init: Arc<InitResult>,
    pub decisions: Decisions,
    pub model: Option<StructuredModel>,
    /// The optimizer's state once it ran (None: the initialization's planes are current).
    pub trained: Option<OptimizerOutput>,
    /// A saved project's trainer checkpoint: the trainer thread resumes from it.
    pub resume: Option<Arc<Vec<u8>>>,
    /// The structure re-observed from the trained model at the last Assemble after training
    /// (`observe`); what that assembly read, and what the inspector's "trained" shows.
    pub observed: Option<crate::observe::Reobserved>,
    /// What the user measured on the model (the Measure panel), kept in the project and
    /// written as measurements.csv beside an exported model.
    pub measurements: Vec<Measurement>,
    undo: Vec<Command>,
    redo: Vec<Command>,
}

impl Document {
    /// The document of a dataset and its initialization; the views' cameras become the ones
    /// initialization refined (`InitResult::apply_poses`), which every view of the app uses.
    pub fn new(mut dataset: Dataset, init: InitResult) -> Self {
        init.apply_poses(&mut dataset);
        Document {
            source: String::new(),
            dataset: Arc::new(dataset),
            init: Arc::new(init),
            decisions: Decisions::new(),
            model: None,
            trained: None,
            resume: None,
            observed: None,
            measurements: Vec::new(),
            undo: Vec::new(),
            redo: Vec::new(),
        }
    }

    /// The current parameters of global plane `i`: the optimizer's when it has run, else the
    /// initialization's. Panics on an id the initialization does not have, like indexing.
    pub fn plane(&self, i: usize) -> Plane {
        match self.trained.as_ref().and_then(|t| t.planes.get(i)) {
            Some(p) => *p,
            None => self.init.planes[i].plane,
        }
    }

    /// Every global plane's current parameters, in assembly's terms.
    pub fn planes(&self) -> Vec<Plane> {
        (0..self.init.planes.len()).map(|i| self.plane(i)).collect()
    }

    /// Replaces the optimizer's state (a new snapshot, or None after Reset).
    pub fn set_trained(&mut self, trained: Option<OptimizerOutput>) {
        if trained.is_none() {
            self.observed = None;
        }
        self.trained = trained;
    }

    /// The structure the inspector and Assemble read: the re-observed one when asked for
    /// and there is one, else initialization's.
    pub fn structure(&self, trained: bool) -> &InitResult {
        match (&self.observed, trained) {
            (Some(r), true) => &r.init,
            _ => &self.init,
        }
    }

    pub fn decision(&self, p: PlanePair) -> Decision {
        self.decisions.get(p[0], p[1])
    }

    /// Applies a command and returns its inverse.
    fn execute(&mut self, cmd: Command) -> Command {
        match cmd {
            Command::SetDecisions(list) => {
                let inverse = list.iter().map(|(p, _)| (*p, self.decision(*p))).collect();
                for (p, d) in list {
                    self.decisions.set(p[0], p[1], d);
                }
                Command::SetDecisions(inverse)
            }
            Command::SetCornerDecision(t, d) => {
                let old = self.decisions.corner(t);
                self.decisions.set_corner(t, d);
                Command::SetCornerDecision(t, old)
            }
            Command::SetModel(m) => {
                let old = self.model.take().map(Box::new);
                self.model = m.map(|b| *b);
                Command::SetModel(old)
            }
            Command::SetMeasurements(m) => {
                Command::SetMeasurements(std::mem::replace(&mut self.measurements, m))
            }
        }
    }

    /// Applies a user command; it becomes undoable and clears the redo stack.
    pub fn apply(&mut self, cmd: Command) {
        let inverse = self.execute(cmd);
        self.undo.push(inverse);
        self.redo.clear();
    }

    pub fn can_undo(&self) -> bool {
        !self.undo.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !self.redo.is_empty()
    }

    pub fn undo(&mut self) {
        if let Some(cmd) = self.undo.pop() {
            let inverse = self.execute(cmd);
            self.redo.push(inverse);
        }
    }

    pub fn redo(&mut self) {
        if let Some(cmd) = self.redo.pop() {
            let inverse = self.execute(cmd);
            self.undo.push(inverse);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc() -> Document {
        let dataset = Dataset {
            name: "t".into(),
            root: None,
            views: Vec::new(),
            gt: None,
            notes: Vec::new(),
        };
        Document::new(dataset, InitResult::default())
    }

    #[test]
    fn undo_restores_the_previous_decision_and_redo_reapplies_it() {
        let mut d = doc();
        d.apply(Command::SetDecisions(vec![(pair(3, 1), Decision::Reject)]));
        d.apply(Command::SetDecisions(vec![
            (pair(1, 3), Decision::Accept),
            (pair(0, 2), Decision::Reject),
        ]));
        assert_eq!(d.decision([1, 3]), Decision::Accept);
        d.undo();
        assert_eq!(d.decision([1, 3]), Decision::Reject);
        assert_eq!(d.decision([0, 2]), Decision::Auto);
        d.undo();
        assert_eq!(d.decision([1, 3]), Decision::Auto);
        assert!(!d.can_undo());
        d.redo();
        d.redo();
        assert_eq!(d.decision([0, 2]), Decision::Reject);
        assert!(!d.can_redo());
    }

    #[test]
    fn a_new_command_clears_redo() {
        let mut d = doc();
        d.apply(Command::SetDecisions(vec![([0, 1], Decision::Reject)]));
        d.undo();
        d.apply(Command::SetDecisions(vec![([0, 2], Decision::Reject)]));
        assert!(!d.can_redo());
    }
}
