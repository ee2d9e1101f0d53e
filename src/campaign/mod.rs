//! Campaigns: the MLC loop of the paper (§3.3). A config becomes a campaign; each generation
//! re-measures the references, evaluates every individual (JIT-compiled, simulated plants in
//! parallel), normalises J, re-evaluates the best and breeds; everything goes through the store,
//! and a killed campaign resumes from its last committed evaluation with identical results.
//! Imports every layer below; nothing below imports it.

pub mod command;
pub mod config;
mod evaluate;
pub mod evaluator;
pub mod event;
pub mod feedback;
pub mod in_flight;
pub mod law_run;
pub mod manager;
pub mod open_loop_reference;
pub mod overrides;
mod plants;
pub mod presets;
mod references;
mod request;
pub mod robust;
mod run;
pub mod summary;
pub mod sysid;

use thiserror::Error;

pub use config::{
    CampaignConfig, ConfigError, EvaluatorConfig, Objective, PlantKind, RetryPolicy, SlurmSettings,
    Violation, Violations,
};
pub use evaluate::{ConstantLaw, Outcome, PeriodicLaw, Raw, UnforcedCosts, Worker, j_of_cost};
pub use event::{
    BreedingStatistics, CostStatistics, EndReason, Event, EventKind, GenerationStatistics,
    JQuartiles,
};
pub use manager::{EventSink, Manager, ManagerOptions, Progress, RunState};
pub use overrides::ConfigRequestError;
pub use run::{RunEnd, RunOptions, create, expected_evaluations, find_unfinished, run};
pub use summary::{Summary, summary};

/// Version of the code that computes results, independent of git: a hash of the crate's sources
/// taken at build time (`build.rs`), so a resumed campaign can tell when the code changed.
pub const CODE_VERSION: &str = env!("MLC_CODE_VERSION");

/// Why a campaign could not run.
#[derive(Debug, Error)]
pub enum CampaignError {
    #[error(transparent)]
    Config(#[from] Violations),
    #[error("the stored config of campaign {id} does not parse: {source}")]
    StoredConfig { id: i64, source: serde_json::Error },
    #[error("encoding the config: {0}")]
    Json(serde_json::Error),
    #[error("store: {0}")]
    Store(#[from] crate::store::StoreError),
    #[error("GP: {0}")]
    Gp(#[from] crate::gp::Violations),
    #[error("GP engine: {0}")]
    Tell(#[from] crate::gp::TellError),
    #[error("JIT: {0}")]
    Jit(#[from] crate::jit::JitError),
    /// A law reads an input its layout does not have.
    #[error("evaluation worker: {0}")]
    Layout(#[from] crate::gp::interp::LayoutError),
    #[error("control loop: {0}")]
    Rt(#[from] crate::rt::RtError),
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The rig does not answer (or describes another plant): the campaign stops; what is
    /// committed stays, and it resumes when the rig is back.
    #[error("rig at {addr}: {what}")]
    Rig { addr: String, what: String },
    #[error("thread pool: {0}")]
    Pool(#[from] rayon::ThreadPoolBuildError),
    /// An evaluator could not evaluate (a law that fails is an outcome, never this).
    #[error("evaluation worker: {0}")]
    Worker(#[from] WorkerError),
    #[error("no campaign with id {0}")]
    NoCampaign(i64),
    #[error("campaign {0} has no complete generation yet")]
    NothingYet(i64),
    #[error("campaign {id}, generation {generation}: {what}")]
    Diverged {
        id: i64,
        generation: u32,
        what: String,
    },
    /// The request conflicts with what the campaign is doing (deleting a running campaign,
    /// resuming a queued one, anything after a shutdown).
    #[error("conflict: {0}")]
    Conflict(String),
    /// The run panicked (a bug): the campaign is marked failed, nothing else is affected.
    #[error("the campaign's run panicked: {0}")]
    Panic(String),
    #[error("internal error: {0}")]
    Internal(&'static str),
    /// A law as typed does not parse (the error names the column).
    #[error("law: {0}")]
    Parse(#[from] crate::gp::ParseError),
    /// What was asked needs a simulated plant (a rig's runs cannot be repeated).
    #[error("{0}")]
    NotSimulated(&'static str),
    /// A stored row that was asked for does not exist.
    #[error("{0}")]
    NotFound(String),
}

/// Why an evaluator could not evaluate a batch (not a law's failure: that is an outcome).
#[derive(Debug, Error)]
pub enum WorkerError {
    /// A thread's worker could not be set up; every task of that thread reports this one
    /// error, so it is shared.
    #[error("{0}")]
    Setup(std::sync::Arc<CampaignError>),
    /// The Slurm cluster: a command that failed, a file it should have written, in its words.
    #[error("slurm: {0}")]
    Slurm(String),
    /// A worker task could not write its result file (`mlc worker`).
    #[error("{0}")]
    ResultFile(Box<evaluator::slurm::manifest::ManifestError>),
}

/// Why a plant could not be built, driven or measured for a campaign or one of its runs.
#[derive(Debug, Error)]
pub enum PlantError {
    /// The flow condition or the mixing layer's config is out of its range.
    #[error(transparent)]
    Flow(#[from] crate::sim::mixing_layer::FlowError),
    /// An open-loop forcing or map could not be run.
    #[error(transparent)]
    OpenLoop(#[from] crate::sim::openloop::OpenLoopError),
    /// The run's timing does not make a cost (or figures).
    #[error(transparent)]
    Cost(#[from] crate::analysis::CostError),
    /// The plant did not answer or answered garbage.
    #[error(transparent)]
    Fault(#[from] crate::plant::PlantFault),
    /// A command plant is run by the evaluator, never stepped in process.
    #[error(
        "a command plant is the user's program, run once per evaluation by the campaign's \
         evaluator: it cannot be stepped from here"
    )]
    NotSteppable,
    /// A command plant's settings cannot run on this machine (e.g. `command.linker` is not a
    /// program), found before the first evaluation.
    #[error("{0}")]
    CommandSetup(String),
    /// A periodic forcing outside (0, Nyquist) x (0, 1).
    #[error("forcing: f must be in (0, {nyquist}) Hz and dc in (0, 1), got f = {f}, dc = {dc}")]
    Forcing { f: f64, dc: f64, nyquist: f64 },
    /// A generation cannot be normalised without its unforced reference.
    #[error("the unforced reference run {key} failed after {attempts} attempt(s): {reason}")]
    ReferenceFailed {
        key: request::RequestKey,
        attempts: u32,
        reason: String,
    },
}
