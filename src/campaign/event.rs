//! What a running campaign tells the world, as types: the [`Event`]s it emits (for the CLI's
//! progress bar, the server's event streams and tests), why a run ended ([`EndReason`]), and the
//! statistics stored with each generation ([`GenerationStatistics`]). The events' JSON is a wire
//! format that clients read, and the statistics' JSON is stored in the database and covered by
//! the campaigns' content hashes, so both shapes change only on purpose. This module holds data
//! only: it never runs, prints or stores anything.

use serde::{Deserialize, Serialize};

use crate::gp::population::{BreedStats, GenerationStats};
use crate::store::{OpenLoopRefRow, ReferenceRow, ReferenceUncertainty};

use super::config::{CampaignConfig, Objective};

/// One thing that happened in campaign `campaign_id`. Serialises flat:
/// `{"campaign_id": 3, "event": "generation", "generation": 2, ...}`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Event {
    pub campaign_id: i64,
    #[serde(flatten)]
    pub kind: EventKind,
}

/// The events of a run, in the order a run emits them: `Started`, `OpenLoopMap` (when the
/// campaign has a mapped open-loop reference), then per generation `References`, `Evaluation`s
/// and `Generation`; last `Ended` or `Failed`.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EventKind {
    Started {
        /// Something of the campaign was committed before this run (it replays that first).
        resumed: bool,
        /// Evaluations already committed.
        committed: u64,
        /// Evaluations of the whole campaign if it runs to N_g.
        expected: u64,
        generations: usize,
    },
    /// The open-loop map is measured (or was loaded) and its best point chosen.
    OpenLoopMap {
        points: usize,
        f: f64,
        dc: f64,
        j: f64,
        measured: bool,
    },
    /// A generation's references are measured (or re-measured on a resume).
    References {
        generation: u32,
        /// The unforced estimate this generation's J are normalised by.
        unforced: ReferenceRow,
        uncertainty: ReferenceUncertainty,
        open_loop: Option<OpenLoopRefRow>,
    },
    Evaluation {
        generation: u32,
        slot: u32,
        repetition: u32,
        /// The individual's hash (16 hex digits).
        individual: String,
        j: f64,
        cost: f64,
        bad: bool,
        /// Told from the store rather than measured now.
        replayed: bool,
    },
    /// Where an evaluation is, when its evaluator knows (a cluster's queue): queued, running
    /// on a node, or lost (it is tried again while attempts remain). An in-process evaluation
    /// has none of these; its `Evaluation` is the only event.
    EvaluationState {
        generation: u32,
        /// The individual's slot and repetition; `None` for a reference run.
        slot: Option<u32>,
        repetition: Option<u32>,
        /// The unforced reference run's number, for a reference measured by the evaluator.
        reference_run: Option<u32>,
        /// 1 for the first try; more is a retry.
        attempt: u32,
        #[serde(flatten)]
        state: EvaluationState,
    },
    /// A generation is complete (and stored).
    Generation {
        generation: u32,
        best: String,
        best_lisp: String,
        best_j: f64,
        /// The median's figure of merit.
        median_j: Option<f64>,
        bad: usize,
        /// The generation was completed by an earlier run.
        replayed: bool,
        /// Boxed: the other events, the frequent evaluations above all, stay small.
        stats: Box<GenerationStatistics>,
    },
    /// The run ended without an error.
    Ended { reason: EndReason },
    /// The run stopped on an error; the store's status is `failed` with this message.
    Failed { error: String },
}

impl EventKind {
    /// The event's name as it appears in the JSON's `"event"` key (and as an SSE event name).
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Started { .. } => "started",
            EventKind::OpenLoopMap { .. } => "open_loop_map",
            EventKind::References { .. } => "references",
            EventKind::Evaluation { .. } => "evaluation",
            EventKind::EvaluationState { .. } => "evaluation_state",
            EventKind::Generation { .. } => "generation",
            EventKind::Ended { .. } => "ended",
            EventKind::Failed { .. } => "failed",
        }
    }

    /// `Ended` or `Failed`: nothing follows in this run.
    pub fn is_last(&self) -> bool {
        matches!(self, EventKind::Ended { .. } | EventKind::Failed { .. })
    }
}

/// What an evaluator says of an evaluation in flight. Serialises as `{"state": "queued", "job":
/// "123_4", "reason": "Priority"}`, `{"state": "running", "job": "123_4", "node": "n17"}` or
/// `{"state": "lost", "job": "123_4", "reason": "..."}`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum EvaluationState {
    /// Waiting in the queue (`reason`: the scheduler's, e.g. `Priority`, `Resources`).
    Queued { job: String, reason: String },
    /// Running on `node`.
    Running { job: String, node: String },
    /// Its task ended or vanished without its result.
    Lost { job: String, reason: String },
}

/// Why a run ended without an error. Serialises as `{"kind": "finished"}`,
/// `{"kind": "converged", "generation": 7}`, `{"kind": "target_reached", "generation": 3}` or
/// `{"kind": "stopped"}`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EndReason {
    /// Every generation ran.
    Finished,
    /// The stop rule's patience ran out at this generation.
    Converged { generation: u32 },
    /// The best J reached the stop rule's target at this generation.
    TargetReached { generation: u32 },
    /// Stopped from outside (a user, Ctrl-C, a shutdown); it resumes where it left off.
    Stopped,
}

impl EndReason {
    /// The message stored with a campaign that finished early (none for `Finished`, nor for
    /// `Stopped`, which is a status of its own).
    pub fn message(&self, cfg: &CampaignConfig) -> Option<String> {
        match self {
            EndReason::Finished | EndReason::Stopped => None,
            EndReason::TargetReached { generation } => {
                Some(format!("target reached at generation {generation}"))
            }
            EndReason::Converged { generation } => Some(format!(
                "converged at generation {generation}: no improvement in {} generations",
                cfg.stop.patience.unwrap_or(0)
            )),
        }
    }
}

/// What is stored as a generation's statistics: the GP cost's distribution over the
/// generation's slots, the same quartiles as figures of merit J (for the cost-history plot),
/// and what breeding the generation did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GenerationStatistics {
    pub cost: CostStatistics,
    pub j: JQuartiles,
    pub breeding: BreedingStatistics,
}

/// The distribution of the GP cost over a generation's slots (bad values counted, not
/// included). Mirrors `gp::GenerationStats` field by field: a stored format owned here, so
/// that a change inside GP cannot silently change what the database holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CostStatistics {
    pub size: usize,
    pub evaluated: usize,
    pub bad: usize,
    pub best: Option<f64>,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
    pub worst: Option<f64>,
}

/// The cost's quartiles as figures of merit. J is monotonic in the cost, so the quartiles carry
/// over, reversed for the Max goals (the best cost is then the largest J). `None` where no
/// good evaluation exists.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JQuartiles {
    pub best: Option<f64>,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
    pub min: Option<f64>,
    pub max: Option<f64>,
}

/// What breeding made the generation (mirrors `gp::BreedStats`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BreedingStatistics {
    pub elites: usize,
    pub replication_draws: usize,
    pub crossover_draws: usize,
    pub mutation_draws: usize,
    /// Crossovers that could not meet the limits and became replications.
    pub crossover_fallbacks: usize,
    /// Mutations that did not apply or could not meet the limits and became replications.
    pub mutation_fallbacks: usize,
    /// Candidates rejected as duplicates and redrawn.
    pub duplicate_redraws: usize,
    /// Duplicates accepted because redrawing kept failing.
    pub duplicates_accepted: usize,
}

impl GenerationStatistics {
    /// The statistics of a generation from GP's, with J for `goal`.
    pub fn new(goal: Objective, st: &GenerationStats, breeding: &BreedStats) -> Self {
        // A J that is not finite (bad value) is stored as null, as the JSON would have it.
        let j = |c: Option<f64>| {
            c.map(|c| super::evaluate::j_of_cost(goal, c))
                .filter(|j| j.is_finite())
        };
        let finite = |c: Option<f64>| c.filter(|c| c.is_finite());
        let (lo, hi) = if goal.is_max() {
            (st.worst, st.best)
        } else {
            (st.best, st.worst)
        };
        let (q1, q3) = if goal.is_max() {
            (st.q3, st.q1)
        } else {
            (st.q1, st.q3)
        };
        GenerationStatistics {
            cost: CostStatistics {
                size: st.size,
                evaluated: st.evaluated,
                bad: st.bad,
                best: finite(st.best),
                q1: finite(st.q1),
                median: finite(st.median),
                q3: finite(st.q3),
                worst: finite(st.worst),
            },
            j: JQuartiles {
                best: j(st.best),
                q1: j(q1),
                median: j(st.median),
                q3: j(q3),
                min: j(lo),
                max: j(hi),
            },
            breeding: BreedingStatistics {
                elites: breeding.elites,
                replication_draws: breeding.replication_draws,
                crossover_draws: breeding.crossover_draws,
                mutation_draws: breeding.mutation_draws,
                crossover_fallbacks: breeding.crossover_fallbacks,
                mutation_fallbacks: breeding.mutation_fallbacks,
                duplicate_redraws: breeding.duplicate_redraws,
                duplicates_accepted: breeding.duplicates_accepted,
            },
        }
    }

    /// The text stored in the database: compact JSON with every object's keys in sorted order
    /// (what the store has always held, so stored rows and content hashes do not change).
    pub fn to_json(&self) -> String {
        // Through a `Value`, whose maps are sorted, rather than in field order.
        serde_json::to_value(self)
            .map(|v| v.to_string())
            .unwrap_or_default()
    }

    /// Read the statistics stored with a generation.
    pub fn parse(json: &str) -> Result<GenerationStatistics, serde_json::Error> {
        serde_json::from_str(json)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn stats() -> GenerationStatistics {
        let (st, breeding) = gp_stats();
        GenerationStatistics::new(Objective::MaxW, &st, &breeding)
    }

    fn gp_stats() -> (GenerationStats, BreedStats) {
        let st = GenerationStats {
            size: 10,
            evaluated: 10,
            bad: 1,
            best: Some(0.25),
            q1: Some(0.4),
            median: Some(0.5),
            q3: Some(0.8),
            worst: Some(1.0),
        };
        let breeding = BreedStats {
            elites: 1,
            replication_draws: 2,
            crossover_draws: 5,
            mutation_draws: 2,
            ..BreedStats::default()
        };
        (st, breeding)
    }

    /// What the campaign stored before the statistics had a type: the same text, byte for
    /// byte, so stored rows and content hashes stay as they were.
    #[test]
    fn statistics_text_equals_the_untyped_json_of_before() {
        let (st, breeding) = gp_stats();
        for goal in [Objective::MaxW, Objective::MinK, Objective::PlantCost] {
            let j = |c: Option<f64>| c.map(|c| crate::campaign::j_of_cost(goal, c));
            let (lo, hi) = if goal.is_max() {
                (st.worst, st.best)
            } else {
                (st.best, st.worst)
            };
            let (q1, q3) = if goal.is_max() {
                (st.q3, st.q1)
            } else {
                (st.q1, st.q3)
            };
            let before = json!({
                "cost": st,
                "j": {
                    "best": j(st.best),
                    "q1": j(q1),
                    "median": j(st.median),
                    "q3": j(q3),
                    "min": j(lo),
                    "max": j(hi),
                },
                "breeding": breeding,
            })
            .to_string();
            assert_eq!(
                GenerationStatistics::new(goal, &st, &breeding).to_json(),
                before
            );
        }
    }

    #[test]
    fn statistics_keep_the_stored_json_shape_and_round_trip() {
        let s = stats();
        // MaxW: J = 1/cost, so the best cost 0.25 is J 4, the cost's q3 is J's q1.
        assert_eq!(s.j.best, Some(4.0));
        assert_eq!(s.j.q1, Some(1.25));
        assert_eq!(s.j.q3, Some(2.5));
        assert_eq!(s.j.min, Some(1.0));
        assert_eq!(s.j.max, Some(4.0));
        // The exact text the untyped version stored (keys sorted at every level).
        assert_eq!(
            s.to_json(),
            r#"{"breeding":{"crossover_draws":5,"crossover_fallbacks":0,"duplicate_redraws":0,"duplicates_accepted":0,"elites":1,"mutation_draws":2,"mutation_fallbacks":0,"replication_draws":2},"cost":{"bad":1,"best":0.25,"evaluated":10,"median":0.5,"q1":0.4,"q3":0.8,"size":10,"worst":1.0},"j":{"best":4.0,"max":4.0,"median":2.0,"min":1.0,"q1":1.25,"q3":2.5}}"#
        );
        assert_eq!(GenerationStatistics::parse(&s.to_json()).unwrap(), s);
        // A stored row with a key this version does not know is not silently accepted.
        assert!(GenerationStatistics::parse(r#"{"cost":{},"j":{},"breeding":{},"x":1}"#).is_err());
    }

    #[test]
    fn a_generation_without_good_values_stores_nulls() {
        let st = GenerationStats {
            size: 3,
            evaluated: 3,
            bad: 3,
            ..GenerationStats::default()
        };
        let s = GenerationStatistics::new(Objective::MinK, &st, &BreedStats::default());
        let v: serde_json::Value = serde_json::from_str(&s.to_json()).unwrap();
        assert_eq!(v["j"]["median"], serde_json::Value::Null);
        assert_eq!(v["cost"]["best"], serde_json::Value::Null);
        assert_eq!(GenerationStatistics::parse(&s.to_json()).unwrap(), s);
    }

    #[test]
    fn events_serialise_flat_with_their_name_and_campaign() {
        let e = Event {
            campaign_id: 3,
            kind: EventKind::Started {
                resumed: false,
                committed: 0,
                expected: 120,
                generations: 3,
            },
        };
        assert_eq!(
            serde_json::to_value(&e).unwrap(),
            json!({"campaign_id": 3, "event": "started", "resumed": false, "committed": 0,
                   "expected": 120, "generations": 3})
        );
        let end = |reason| Event {
            campaign_id: 1,
            kind: EventKind::Ended { reason },
        };
        assert_eq!(
            serde_json::to_value(end(EndReason::Converged { generation: 7 })).unwrap(),
            json!({"campaign_id": 1, "event": "ended",
                   "reason": {"kind": "converged", "generation": 7}})
        );
        assert_eq!(
            serde_json::to_value(end(EndReason::Finished)).unwrap(),
            json!({"campaign_id": 1, "event": "ended", "reason": {"kind": "finished"}})
        );
        assert_eq!(
            serde_json::to_value(end(EndReason::TargetReached { generation: 3 })).unwrap()["reason"],
            json!({"kind": "target_reached", "generation": 3})
        );
        let failed = Event {
            campaign_id: 2,
            kind: EventKind::Failed {
                error: "rig at 127.0.0.1:9: gone".into(),
            },
        };
        assert_eq!(
            serde_json::to_value(&failed).unwrap(),
            json!({"campaign_id": 2, "event": "failed", "error": "rig at 127.0.0.1:9: gone"})
        );
        let g = Event {
            campaign_id: 4,
            kind: EventKind::Generation {
                generation: 2,
                best: "00000000000000ab".into(),
                best_lisp: "(+ S0 1)".into(),
                best_j: 4.0,
                median_j: None,
                bad: 1,
                replayed: false,
                stats: Box::new(stats()),
            },
        };
        let v = serde_json::to_value(&g).unwrap();
        assert_eq!(v["event"], "generation");
        assert_eq!(v["median_j"], serde_json::Value::Null);
        assert_eq!(v["stats"]["j"]["best"], 4.0);
        assert_eq!(v["stats"]["breeding"]["crossover_draws"], 5);
        // Every kind's JSON name is what `name()` says.
        for e in [&e, &failed, &g, &end(EndReason::Stopped)] {
            assert_eq!(serde_json::to_value(e).unwrap()["event"], e.kind.name());
        }
        let ev = EventKind::Evaluation {
            generation: 1,
            slot: 0,
            repetition: 0,
            individual: "x".into(),
            j: f64::NAN,
            cost: 1e36,
            bad: true,
            replayed: true,
        };
        let v = serde_json::to_value(Event {
            campaign_id: 1,
            kind: ev.clone(),
        })
        .unwrap();
        assert_eq!(v["event"], ev.name());
        // NaN has no JSON form: it travels as null.
        assert_eq!(v["j"], serde_json::Value::Null);
        assert!(!ev.is_last() && end(EndReason::Stopped).kind.is_last());
    }
}
