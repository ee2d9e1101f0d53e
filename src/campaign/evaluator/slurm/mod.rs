//! Evaluations on a Slurm cluster: a batch of requests becomes a manifest on a shared directory
//! and one job array; each array task runs `mlc worker` on its chunk of the manifest and writes
//! one result file per request, atomically; the campaign process follows the job, reads the
//! files and alone writes the database. `client` speaks to Slurm's tools.
//!
//! Nothing here decides a result: a worker measures with the in-process code, so a campaign on
//! the cluster is the campaign on one machine, bit for bit.

pub mod client;
mod evaluator;
pub mod manifest;
pub mod settings;

pub use evaluator::Slurm;
pub use settings::SlurmSettings;
