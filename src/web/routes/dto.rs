//! The JSON shapes of the API that are not library types, with their OpenAPI schemas. Hashes
//! and seeds are 16 hex digits (JavaScript numbers lose bits above 2^53); a metric that is not
//! defined (NaN) is `null`.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

/// A row of the campaign list.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct CampaignRow {
    pub id: i64,
    pub name: String,
    /// created | queued | running | stopped | finished | failed
    pub status: String,
    pub goal: String,
    pub plant: String,
    /// Last complete generation (0 before the first).
    pub generation: u32,
    /// Generations of the whole campaign (N_g).
    pub generations: usize,
    /// Evaluations committed (live: done in this run plus committed before).
    pub evaluations: u64,
    /// Evaluations of the whole campaign if it runs to N_g.
    pub expected: u64,
    pub best_j: Option<f64>,
    pub started_ms: i64,
    pub updated_ms: i64,
    pub elapsed_s: f64,
    /// Estimated time to the end, from the evaluation rate measured in this run.
    pub eta_s: Option<f64>,
    /// Evaluations per second measured in this run (running campaigns).
    pub rate: Option<f64>,
    /// Position in the queue (queued campaigns, 0 = next).
    pub queue_position: Option<usize>,
    pub message: Option<String>,
    /// Running campaigns whose evaluator reports where evaluations are (a Slurm cluster): how
    /// many are queued, running (per node), lost, retried. `null` otherwise.
    pub in_flight: Option<crate::campaign::in_flight::FlightSummary>,
}

/// One campaign: the list row, its config, references and (when finished) its summary.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct CampaignDetail {
    #[serde(flatten)]
    pub row: CampaignRow,
    #[schema(value_type = Object)]
    pub config: Value,
    pub seed: String,
    pub mlc_version: String,
    pub code_version: String,
    /// The last generation's references: `{"generation", "unforced", "open_loop"}`.
    #[schema(value_type = Object)]
    pub references: Value,
    /// The campaign's summary (Table 3 columns) once it has a complete generation.
    #[schema(value_type = Object)]
    pub summary: Value,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct Created {
    pub id: i64,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct StatusAnswer {
    pub id: i64,
    pub status: String,
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct AfterQuery {
    /// Only generations after this one.
    pub after: Option<u32>,
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct SeriesQuery {
    /// At most this many scatter points (min/max per bucket when there are more); default 5000.
    pub max_points: Option<usize>,
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct IndividualsQuery {
    /// j | size | first_generation (default j)
    pub sort: Option<String>,
    /// asc | desc (default: best first for j, asc otherwise)
    pub order: Option<String>,
    /// default 100, at most 10000
    pub limit: Option<usize>,
    pub offset: Option<usize>,
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct ExportQuery {
    /// json | csv
    pub format: Option<String>,
}

/// A generation of a campaign.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Generation {
    pub generation: u32,
    #[schema(value_type = Object)]
    pub unforced: Value,
    #[schema(value_type = Object)]
    pub open_loop: Value,
    pub best: Option<String>,
    pub best_lisp: Option<String>,
    pub best_j: Option<f64>,
    #[schema(value_type = Object)]
    pub statistics: Value,
    pub complete: bool,
}

/// Every evaluated individual as columns for a scatter plot.
#[derive(Clone, Debug, Default, Serialize, ToSchema)]
pub struct Points {
    pub generation: Vec<u32>,
    pub j: Vec<Option<f64>>,
    pub operation: Vec<String>,
    pub individual: Vec<String>,
    pub bad: Vec<bool>,
}

/// The cost history as columns (what uPlot takes).
#[derive(Clone, Debug, Default, Serialize, ToSchema)]
pub struct Series {
    pub generation: Vec<u32>,
    pub best: Vec<Option<f64>>,
    pub median: Vec<Option<f64>>,
    pub q1: Vec<Option<f64>>,
    pub q3: Vec<Option<f64>>,
    pub open_loop: Vec<Option<f64>>,
    pub unforced: Vec<Option<f64>>,
    /// rms of the generation's best law's J over its evaluations so far (error bars).
    pub best_rms: Vec<Option<f64>>,
    pub points: Points,
    pub downsampled: bool,
    pub total_points: usize,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct IndividualRow {
    pub individual: String,
    pub lisp: String,
    pub infix: String,
    pub size: u32,
    pub depth: u32,
    pub operation: String,
    pub first_generation: u32,
    /// Mean J over its good evaluations up to this generation (the paper's cumulative mean).
    pub j: Option<f64>,
    pub cost: Option<f64>,
    pub evaluations: usize,
    /// Every evaluation of it in this generation was a bad value.
    pub bad: bool,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct IndividualPage {
    pub total: usize,
    pub rows: Vec<IndividualRow>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct EvaluationDto {
    pub generation: u32,
    pub slot: u32,
    pub repetition: u32,
    pub seed: String,
    pub j: Option<f64>,
    pub cost: Option<f64>,
    pub k: Option<f64>,
    pub w: Option<f64>,
    pub c_mu: Option<f64>,
    pub duty: Option<f64>,
    pub dominant_hz: Option<f64>,
    pub bad: bool,
    /// Where its figures are (re-simulated on demand).
    pub figures: String,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Ancestor {
    pub individual: String,
    pub parents: Vec<String>,
    pub operation: String,
    pub first_generation: u32,
    pub j: Option<f64>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct IndividualDetail {
    pub individual: String,
    pub lisp: String,
    pub infix: String,
    /// Nested `{"op", "children"}` / `{"value"}` / `{"input"}`.
    #[schema(value_type = Object)]
    pub tree: Value,
    pub size: u32,
    pub depth: u32,
    pub operation: String,
    pub first_generation: u32,
    pub parents: Vec<String>,
    pub evaluations: Vec<EvaluationDto>,
    /// Its genealogy back to generation 1 (breadth first, itself first).
    pub ancestry: Vec<Ancestor>,
    /// The genealogy was cut at this many ancestors.
    pub ancestry_truncated: bool,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Best {
    pub individual: String,
    pub lisp: String,
    pub infix: String,
    pub j: Option<f64>,
    pub j_mean: Option<f64>,
    pub j_rms: Option<f64>,
    /// Standard error of `j_mean`, the unforced reference's included.
    pub j_se: Option<f64>,
    pub evaluations: usize,
    pub generation: u32,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct PresetDto {
    pub name: String,
    pub description: String,
    pub evaluations: u64,
    #[schema(value_type = Object)]
    pub config: Value,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct Health {
    pub ok: bool,
    pub version: String,
}

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LispRequest {
    pub lisp: String,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct ParsedLaw {
    pub lisp: String,
    pub infix: String,
    #[schema(value_type = Object)]
    pub tree: Value,
    pub size: usize,
    pub depth: u32,
    pub outputs: usize,
    /// The inputs the law reads, e.g. `["S0", "S3"]`'s layout: `{"sensors": 4, ...}`.
    #[schema(value_type = Object)]
    pub inputs: Value,
}

#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EvaluateRequest {
    pub lisp: String,
    /// The input vector in layout order S.. H.. B.. F.. (numbers, or "nan", "inf", "-inf").
    #[schema(value_type = Vec<Object>)]
    pub inputs: Vec<Value>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct EvaluateAnswer {
    /// Outputs of the JIT-compiled law (non-finite values as "NaN", "inf", "-inf").
    #[schema(value_type = Vec<Object>)]
    pub jit: Vec<Value>,
    #[schema(value_type = Vec<Object>)]
    pub interpreter: Vec<Value>,
    /// Bit-identical (NaN-ness compared, not payloads).
    pub equal: bool,
}
