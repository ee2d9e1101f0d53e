//! `mlc bench slurm`: the overhead per evaluation of the Slurm path against in process, measured
//! side by side in one run: the same small mean-field campaign in process, then through job
//! arrays with each chunk size asked for, on the cluster `sbatch` reaches. Prints wall times,
//! the overhead per evaluation and whether the results are identical; asserts nothing.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;

use mlc::campaign::{
    self, CampaignConfig, EvaluatorConfig, RunEnd, RunOptions, SlurmSettings, presets,
};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{Durability, Store};

#[derive(Args, Debug)]
pub struct SlurmBenchArgs {
    /// A directory the compute nodes share with this machine (databases go there too).
    #[arg(long)]
    pub work_dir: PathBuf,
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=50))]
    pub generations: u64,
    /// Individuals per generation.
    #[arg(long, default_value_t = 24, value_parser = clap::value_parser!(u64).range(2..=10_000))]
    pub population: u64,
    /// Chunk sizes to measure (evaluations per array task).
    #[arg(long, value_delimiter = ',', default_value = "1,4")]
    pub chunks: Vec<usize>,
    /// The evaluator's polling interval, ms.
    #[arg(long, default_value_t = 200)]
    pub poll_ms: u64,
    #[arg(long)]
    pub partition: Option<String>,
    #[arg(long)]
    pub account: Option<String>,
}

fn run_one(db: &Path, cfg: &CampaignConfig) -> Result<(f64, u64, u64)> {
    let _ = std::fs::remove_file(db);
    let mut store = Store::open(db, Durability::Normal)?;
    let id = campaign::create(&store, cfg)?;
    let t0 = Instant::now();
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {})?;
    let wall = t0.elapsed().as_secs_f64();
    if !matches!(end, RunEnd::Finished(_)) {
        bail!("the campaign did not finish");
    }
    Ok((wall, store.evaluation_count(id)?, store.results_hash(id)?))
}

pub fn run(a: SlurmBenchArgs) -> Result<()> {
    std::fs::create_dir_all(&a.work_dir).with_context(|| format!("{}", a.work_dir.display()))?;
    let work = std::fs::canonicalize(&a.work_dir)?;
    let mut cfg = presets::get("gmfm").context("the gmfm preset")?;
    cfg.name = "bench slurm".into();
    cfg.gp.generations = a.generations as usize;
    let n = a.population as usize;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: n, rest: n });
    let (wall0, evals, hash0) = run_one(&work.join("bench-in-process.db"), &cfg)?;
    let per0 = wall0 / evals.max(1) as f64;
    let load = super::load_average();
    println!(
        "{} generations of {n}, {evals} evaluations, load average {load}",
        a.generations
    );
    println!(
        "{:<22} {:>9} {:>16} {:>22} {:>14}",
        "path", "wall s", "ms / evaluation", "overhead ms / eval", "same results"
    );
    println!(
        "{:<22} {:>9.2} {:>16.2} {:>22} {:>14}",
        "in process",
        wall0,
        per0 * 1e3,
        "-",
        "-"
    );
    for &chunk in &a.chunks {
        let mut s = cfg.clone();
        s.evaluator = EvaluatorConfig::Slurm(SlurmSettings {
            work_dir: work.display().to_string(),
            chunk,
            poll_ms: a.poll_ms,
            partition: a.partition.clone(),
            account: a.account.clone(),
            ..SlurmSettings::default()
        });
        let (wall, e, hash) = run_one(&work.join(format!("bench-slurm-{chunk}.db")), &s)?;
        let per = wall / e.max(1) as f64;
        println!(
            "{:<22} {:>9.2} {:>16.2} {:>22.2} {:>14}",
            format!("slurm, chunk {chunk}"),
            wall,
            per * 1e3,
            (per - per0) * 1e3,
            if hash == hash0 && e == evals {
                "yes"
            } else {
                "NO"
            }
        );
    }
    Ok(())
}
