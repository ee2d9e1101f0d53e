//! `mlc worker`: one array task of a campaign on a Slurm cluster. It evaluates its chunk of a
//! manifest (`campaign::slurm::manifest`) and writes the result files; the campaign process
//! reads them. Users never run it by hand except to debug a task.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use mlc::campaign::evaluator::slurm::manifest::run_task;

#[derive(Args, Debug)]
pub struct WorkerArgs {
    /// The batch's manifest.json (on the shared work directory).
    #[arg(long)]
    pub manifest: PathBuf,
    /// The array task's index; default: $SLURM_ARRAY_TASK_ID.
    #[arg(long)]
    pub index: Option<usize>,
    /// Threads for the chunk's evaluations (the task's --cpus-per-task).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub threads: u64,
}

pub fn run(a: WorkerArgs) -> Result<()> {
    let index = match a.index {
        Some(i) => i,
        None => std::env::var("SLURM_ARRAY_TASK_ID")
            .context("no --index and no SLURM_ARRAY_TASK_ID (not in an array task)")?
            .parse()
            .context("SLURM_ARRAY_TASK_ID is not an index")?,
    };
    let r = run_task(&a.manifest, index, a.threads as usize)
        .with_context(|| format!("task {index} of {}", a.manifest.display()))?;
    eprintln!(
        "mlc worker: task {index}: {} results written, {} of them failures",
        r.evaluated, r.failed
    );
    Ok(())
}
