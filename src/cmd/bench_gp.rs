//! `mlc bench gp`: how long the GP engine takes to breed a generation (populations 100 and 1000,
//! breeding only: synthetic costs, no evaluation), and optionally how often the paper's budget
//! recovers the known law `S0*S1 - sin(S2)` exactly. Prints figures; asserts nothing.

use anyhow::Result;
use clap::Args;
use rayon::prelude::*;
use serde::Serialize;

use mlc::gp::bench::{RECOVERED, Regression, breed_timing};

#[derive(Args, Debug)]
pub struct GpBenchArgs {
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
    /// Timed breedings per population size (the median counts).
    #[arg(long, default_value_t = 51, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub samples: u64,
    /// Also run symbolic regression of S0*S1 - sin(S2) with the paper's defaults for this many
    /// seeds and report how often the law is recovered (MSE < 1e-6); 0 skips it.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub recovery: u64,
    /// First seed of the recovery runs (seeds first..first+recovery).
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
}

#[derive(Debug, Serialize)]
struct BreedRow {
    population: usize,
    samples: usize,
    median_us: f64,
    min_us: f64,
    max_us: f64,
}

#[derive(Debug, Serialize)]
struct Recovery {
    first_seed: u64,
    seeds: u64,
    recovered: usize,
    rate: f64,
    /// Quartiles of the final best MSE over the seeds.
    final_mse_q1: f64,
    final_mse_median: f64,
    final_mse_q3: f64,
    /// Mean generation in which the recovered runs first reached MSE < 1e-6.
    mean_generation_of_recovery: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Report {
    breeding: Vec<BreedRow>,
    recovery: Option<Recovery>,
}

fn recovery(first: u64, seeds: u64) -> Result<Recovery> {
    let problem = Regression::new();
    let runs = (first..first + seeds)
        .into_par_iter()
        .map(|s| problem.run(Regression::config(s)).map(|(best, _)| best))
        .collect::<Result<Vec<_>, _>>()?;
    let mut finals: Vec<f64> = runs
        .iter()
        .map(|b| b.last().copied().unwrap_or(f64::INFINITY))
        .collect();
    let hit_generations: Vec<usize> = runs
        .iter()
        .filter_map(|b| b.iter().position(|&c| c < RECOVERED).map(|g| g + 1))
        .collect();
    finals.sort_by(f64::total_cmp);
    let q = |p: f64| finals[((finals.len() - 1) as f64 * p).round() as usize];
    let recovered = hit_generations.len();
    Ok(Recovery {
        first_seed: first,
        seeds,
        recovered,
        rate: recovered as f64 / seeds as f64,
        final_mse_q1: q(0.25),
        final_mse_median: q(0.5),
        final_mse_q3: q(0.75),
        mean_generation_of_recovery: (recovered > 0)
            .then(|| hit_generations.iter().sum::<usize>() as f64 / recovered as f64),
    })
}

pub fn run(args: GpBenchArgs) -> Result<()> {
    let us = |d: std::time::Duration| d.as_nanos() as f64 / 1e3;
    let breeding: Vec<BreedRow> = [100usize, 1000]
        .into_iter()
        .map(|n| {
            let t = breed_timing(n, args.samples as usize);
            BreedRow {
                population: t.population,
                samples: t.samples,
                median_us: us(t.median),
                min_us: us(t.min),
                max_us: us(t.max),
            }
        })
        .collect();
    let recovery = if args.recovery > 0 {
        Some(recovery(args.first_seed, args.recovery)?)
    } else {
        None
    };
    let report = Report { breeding, recovery };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "{:>10} {:>8} {:>12} {:>12} {:>12}",
        "population", "samples", "median", "min", "max"
    );
    for r in &report.breeding {
        println!(
            "{:>10} {:>8} {:>10.0}us {:>10.0}us {:>10.0}us",
            r.population, r.samples, r.median_us, r.min_us, r.max_us
        );
    }
    println!(
        "(breeding one generation from an evaluated one of the same size, paper defaults, 3 sensors; load average {})",
        super::load_average()
    );
    if let Some(r) = &report.recovery {
        println!(
            "recovery of S0*S1 - sin(S2) with the paper's budget: {} of {} seeds ({}..{}), {:.0} %; final best MSE quartiles {:.2e} / {:.2e} / {:.2e}{}",
            r.recovered,
            r.seeds,
            r.first_seed,
            r.first_seed + r.seeds,
            100.0 * r.rate,
            r.final_mse_q1,
            r.final_mse_median,
            r.final_mse_q3,
            r.mean_generation_of_recovery
                .map(|g| format!("; recovered on average in generation {g:.1}"))
                .unwrap_or_default()
        );
    }
    Ok(())
}
