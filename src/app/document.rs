//! The document the app edits: the dataset, the initialization, the user's decision per
//! adjacency and the assembled model. Panels never change it directly: they return `Command`s,
//! and `Document::apply` is the one place that changes it, recording the inverse of each command
//! so that undo and redo are a matter of replaying inverses.

use std::collections::BTreeMap;

use crate::init::InitResult;
use crate::model::StructuredModel;
use crate::scene::Dataset;

/// What the user decided about one adjacency (a pair of global planes).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Decision {
    /// Verification decides.
    #[default]
    Auto,
    Accept,
    Reject,
}

/// A plane pair, smaller id first: the key that decisions survive re-assembly under.
pub type PlanePair = [usize; 2];

pub fn pair(a: usize, b: usize) -> PlanePair {
    [a.min(b), a.max(b)]
}

#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Set the decisions of several adjacencies at once (one undo step).
    SetDecisions(Vec<(PlanePair, Decision)>),
    SetModel(Option<Box<StructuredModel>>),
}

pub struct Document {
    pub dataset: Dataset,
    pub init: InitResult,
    pub decisions: BTreeMap<PlanePair, Decision>,
    pub model: Option<StructuredModel>,
    undo: Vec<Command>,
    redo: Vec<Command>,
}

impl Document {
    pub fn new(dataset: Dataset, init: InitResult) -> Self {
        Document {
            dataset,
            init,
            decisions: BTreeMap::new(),
            model: None,
            undo: Vec::new(),
            redo: Vec::new(),
        }
    }

    pub fn decision(&self, p: PlanePair) -> Decision {
        self.decisions.get(&p).copied().unwrap_or_default()
    }

    /// Applies a command and returns its inverse.
    fn execute(&mut self, cmd: Command) -> Command {
        match cmd {
            Command::SetDecisions(list) => {
                let inverse = list.iter().map(|(p, _)| (*p, self.decision(*p))).collect();
                for (p, d) in list {
                    if d == Decision::Auto {
                        self.decisions.remove(&p);
                    } else {
                        self.decisions.insert(p, d);
                    }
                }
                Command::SetDecisions(inverse)
            }
            Command::SetModel(m) => {
                let old = self.model.take().map(Box::new);
                self.model = m.map(|b| *b);
                Command::SetModel(old)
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
