//! What crosses the evaluation seam ([`super::evaluator`]) towards an evaluator: a request's key,
//! the request itself and the failure it may come back as. Plain data, so a plant program's
//! runner, a manifest or a worker on another machine can use it without the evaluators.

use serde::{Deserialize, Serialize};

use crate::gp::{Expr, RequestId};

/// Which run a request is, as the campaign keys its results.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum RequestKey {
    /// An evaluation of an individual (or of a final-statistics candidate).
    Law(RequestId),
    /// Unforced reference run `run` of generation `generation` (the zero law), measured through
    /// the evaluator when the plant is not in this process.
    Reference { generation: u32, run: u32 },
}

impl std::fmt::Display for RequestKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RequestKey::Law(id) => write!(f, "{id}"),
            RequestKey::Reference { generation, run } => write!(f, "g{generation}/ref{run}"),
        }
    }
}

/// One run to measure: the law as text (what crosses a process or machine boundary; it parses
/// back to `expr` exactly) and parsed, and the seed of the plant's noise, already derived from
/// (campaign seed, generation, slot, repetition) by the engine or the campaign.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    pub key: RequestKey,
    /// The law in the OpenMLC LISP dialect (`Expr::to_lisp`).
    pub lisp: String,
    pub expr: Expr,
    pub seed: u64,
    /// 1 for the first try; a retry of a failure counts up.
    pub attempt: u32,
}

impl Request {
    pub fn new(key: RequestKey, expr: Expr, seed: u64) -> Request {
        Request {
            key,
            lisp: expr.to_lisp(),
            expr,
            seed,
            attempt: 1,
        }
    }
}

/// Why a request produced no measurement: stored as the bad value's reason.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Failure {
    /// One line for a person: "timed out after 30 s", "exit status 3: <stderr tail>", ...
    pub reason: String,
    /// True when another attempt may succeed (a lost node, a crash); false when it cannot (a
    /// result that does not parse is a bug of the plant program, not bad luck).
    pub retryable: bool,
}
