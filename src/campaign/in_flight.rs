//! The evaluations in flight on an evaluator that reports where they are (a cluster's queue),
//! folded from the events: each evaluation's latest state until its result arrives, and the
//! counts the dashboard shows (queued, running per node, lost and waiting for a retry, retried).
//! The manager keeps one per running campaign for the REST API; the server's event hub keeps
//! one per stream. Data only: it never runs or stores anything.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::event::{EvaluationState, EventKind};

/// Which evaluation: an individual's (slot, repetition) or a reference run, in a generation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct FlightKey {
    pub generation: u32,
    pub slot: Option<u32>,
    pub repetition: Option<u32>,
    pub reference_run: Option<u32>,
}

/// One evaluation in flight, as the API lists it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FlightRow {
    pub generation: u32,
    pub slot: Option<u32>,
    pub repetition: Option<u32>,
    pub reference_run: Option<u32>,
    pub attempt: u32,
    /// queued | running | lost
    pub state: String,
    /// The array task (`JOB_INDEX`).
    pub job: String,
    /// The node it runs on (running only).
    pub node: Option<String>,
    /// The scheduler's reason (queued) or why it was lost.
    pub reason: Option<String>,
}

/// Counts of the evaluations in flight.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FlightSummary {
    pub queued: usize,
    pub running: usize,
    /// Lost and not yet resubmitted (or out of attempts: then their bad value follows).
    pub lost: usize,
    /// In flight on a second or later attempt.
    pub retried: usize,
    /// Running evaluations per node, by node name.
    pub nodes: BTreeMap<String, usize>,
}

/// The tracker.
#[derive(Clone, Debug, Default)]
pub struct InFlight {
    states: BTreeMap<FlightKey, (u32, EvaluationState)>,
    /// Some state was ever reported (the evaluator reports states at all).
    reporting: bool,
}

impl InFlight {
    /// Fold one event in. True when it changed what is in flight.
    pub fn observe(&mut self, k: &EventKind) -> bool {
        match k {
            EventKind::EvaluationState {
                generation,
                slot,
                repetition,
                reference_run,
                attempt,
                state,
            } => {
                self.reporting = true;
                let key = FlightKey {
                    generation: *generation,
                    slot: *slot,
                    repetition: *repetition,
                    reference_run: *reference_run,
                };
                self.states.insert(key, (*attempt, state.clone()));
                true
            }
            EventKind::Evaluation {
                generation,
                slot,
                repetition,
                ..
            } => self
                .states
                .remove(&FlightKey {
                    generation: *generation,
                    slot: Some(*slot),
                    repetition: Some(*repetition),
                    reference_run: None,
                })
                .is_some(),
            // A generation's references are all in once they are announced.
            EventKind::References { generation, .. } => {
                let before = self.states.len();
                self.states
                    .retain(|k, _| !(k.generation == *generation && k.reference_run.is_some()));
                before != self.states.len()
            }
            // Whatever was in flight when a run ends is not any more.
            EventKind::Ended { .. } | EventKind::Failed { .. } | EventKind::Started { .. } => {
                let changed = !self.states.is_empty();
                self.states.clear();
                changed
            }
            _ => false,
        }
    }

    /// Whether the evaluator reports states (false for in-process campaigns).
    pub fn reporting(&self) -> bool {
        self.reporting
    }

    pub fn summary(&self) -> FlightSummary {
        let mut s = FlightSummary::default();
        for (attempt, st) in self.states.values() {
            if *attempt > 1 {
                s.retried += 1;
            }
            match st {
                EvaluationState::Queued { .. } => s.queued += 1,
                EvaluationState::Running { node, .. } => {
                    s.running += 1;
                    *s.nodes.entry(node.clone()).or_default() += 1;
                }
                EvaluationState::Lost { .. } => s.lost += 1,
            }
        }
        s
    }

    /// Every evaluation in flight, in key order (at most `limit`).
    pub fn rows(&self, limit: usize) -> Vec<FlightRow> {
        self.states
            .iter()
            .take(limit)
            .map(|(k, (attempt, st))| row(k, *attempt, st))
            .collect()
    }
}

/// One evaluation's row.
pub fn row(k: &FlightKey, attempt: u32, st: &EvaluationState) -> FlightRow {
    let (state, job, node, reason) = match st {
        EvaluationState::Queued { job, reason } => ("queued", job, None, Some(reason.clone())),
        EvaluationState::Running { job, node } => ("running", job, Some(node.clone()), None),
        EvaluationState::Lost { job, reason } => ("lost", job, None, Some(reason.clone())),
    };
    FlightRow {
        generation: k.generation,
        slot: k.slot,
        repetition: k.repetition,
        reference_run: k.reference_run,
        attempt,
        state: state.into(),
        job: job.clone(),
        node,
        reason: reason.filter(|r| !r.is_empty() && r != "None"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(slot: u32, attempt: u32, state: EvaluationState) -> EventKind {
        EventKind::EvaluationState {
            generation: 1,
            slot: Some(slot),
            repetition: Some(0),
            reference_run: None,
            attempt,
            state,
        }
    }

    #[test]
    fn states_are_counted_until_the_result_arrives() {
        let mut f = InFlight::default();
        assert!(!f.reporting());
        let queued = |job: &str| EvaluationState::Queued {
            job: job.into(),
            reason: "Priority".into(),
        };
        f.observe(&state(0, 1, queued("7_0")));
        f.observe(&state(1, 1, queued("7_0")));
        f.observe(&state(2, 1, queued("7_1")));
        f.observe(&state(
            0,
            1,
            EvaluationState::Running {
                job: "7_0".into(),
                node: "n1".into(),
            },
        ));
        f.observe(&state(
            2,
            1,
            EvaluationState::Lost {
                job: "7_1".into(),
                reason: "ended CANCELLED".into(),
            },
        ));
        assert!(f.reporting());
        let s = f.summary();
        assert_eq!((s.queued, s.running, s.lost, s.retried), (1, 1, 1, 0));
        assert_eq!(s.nodes["n1"], 1);
        // The retry is queued again as attempt 2.
        f.observe(&state(2, 2, queued("8_0")));
        assert_eq!(f.summary().retried, 1);
        assert_eq!(f.summary().lost, 0);
        // A result removes it.
        assert!(f.observe(&EventKind::Evaluation {
            generation: 1,
            slot: 0,
            repetition: 0,
            individual: "0".repeat(16),
            j: 1.0,
            cost: 1.0,
            bad: false,
            replayed: false,
        }));
        let rows = f.rows(10);
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].slot, Some(1));
        assert_eq!(rows[1].attempt, 2);
        assert_eq!(rows[1].job, "8_0");
        f.observe(&EventKind::Failed { error: "x".into() });
        assert_eq!(f.summary(), FlightSummary::default());
    }
}
