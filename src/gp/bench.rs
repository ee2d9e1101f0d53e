//! Measurements of the engine for `mlc bench gp`, the criterion bench and the convergence tests:
//! how long the engine takes to breed one generation from an evaluated one (costs synthetic,
//! derived from the individual's hash, because breeding does not look at what a cost means), and
//! the symbolic-regression problem `b = S0*S1 - sin(S2)` (cost = mean squared error over 100 fixed
//! points) that measures how often the search recovers a known law. Never used by a campaign.

use std::time::{Duration, Instant};

use crate::gp::config::{FirstRest, GpConfig, PopulationSizes};
use rand::RngExt;

use crate::gp::engine::{Engine, Progress};
use crate::gp::interp::Interpreter;
use crate::gp::random::{Purpose, stream};
use crate::law::{InputLayout, Law};

/// Median and spread of breeding one generation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BreedTiming {
    pub population: usize,
    pub samples: usize,
    pub median: Duration,
    pub min: Duration,
    pub max: Duration,
}

/// An engine whose first generation of `population` (paper config otherwise, 3 sensors) is
/// evaluated with synthetic costs, so the next `ask()` breeds a generation of `population`.
pub fn evaluated_engine(population: usize, seed: u64) -> Engine {
    let config = GpConfig {
        population: PopulationSizes::FirstRest(FirstRest {
            first: population,
            rest: population,
        }),
        reevaluation: crate::gp::config::Reevaluation { best: 0, times: 0 },
        inputs: InputLayout::sensors(3),
        seed,
        ..GpConfig::default()
    };
    let mut engine = Engine::new(config).expect("the benchmark config is valid");
    let requests = engine.ask();
    let results: Vec<_> = requests
        .iter()
        .map(|r| (r.id, (r.individual.0 % 1_000_003) as f64 / 1_000_003.0))
        .collect();
    engine
        .tell(results)
        .expect("every request of the batch is told once");
    engine
}

/// Breed one generation of `population` from an evaluated one, `samples` times.
pub fn breed_timing(population: usize, samples: usize) -> BreedTiming {
    let base = evaluated_engine(population, 1);
    let mut times: Vec<Duration> = (0..samples.max(1))
        .map(|_| {
            let mut e = base.clone();
            let t = Instant::now();
            let requests = e.ask();
            let dt = t.elapsed();
            std::hint::black_box(requests);
            dt
        })
        .collect();
    times.sort();
    BreedTiming {
        population,
        samples: times.len(),
        median: times[times.len() / 2],
        min: times[0],
        max: times[times.len() - 1],
    }
}

/// MSE below which the regression law counts as recovered exactly.
pub const RECOVERED: f64 = 1e-6;

/// The symbolic-regression benchmark: target `S0*S1 - sin(S2)` on 100 fixed points, uniform in
/// [-1, 1]^3 (seeded, so every run sees the same points).
#[derive(Clone, Debug)]
pub struct Regression {
    points: Vec<[f64; 3]>,
    targets: Vec<f64>,
}

impl Default for Regression {
    fn default() -> Self {
        Regression::new()
    }
}

impl Regression {
    pub fn new() -> Regression {
        let mut rng = stream(42, Purpose::Evaluation, &[0]);
        let points: Vec<[f64; 3]> = (0..100)
            .map(|_| {
                [
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                ]
            })
            .collect();
        let targets = points.iter().map(|p| p[0] * p[1] - p[2].sin()).collect();
        Regression { points, targets }
    }

    /// The paper's configuration (Table 1 defaults) for this problem: 3 sensors, one output.
    pub fn config(seed: u64) -> GpConfig {
        GpConfig {
            inputs: InputLayout::sensors(3),
            seed,
            ..GpConfig::default()
        }
    }

    /// Mean squared error of a one-output law over the points (NaN for a law that reads inputs
    /// beyond S0..S2, which the engine never breeds).
    pub fn mse(&self, expr: &crate::gp::expr::Expr) -> f64 {
        let Ok(law) = Interpreter::new(expr, &InputLayout::sensors(3)) else {
            return f64::NAN;
        };
        let mut out = [0.0];
        let mut sum = 0.0;
        for (p, t) in self.points.iter().zip(&self.targets) {
            law.eval(p, &mut out);
            sum += (out[0] - t).powi(2);
        }
        sum / self.points.len() as f64
    }

    /// Run a whole campaign with `config` (which must have 3 sensors and one output); the best
    /// cost after each generation and the best law's LISP at the end.
    pub fn run(&self, config: GpConfig) -> Result<(Vec<f64>, String), crate::gp::Violations> {
        let mut engine = Engine::new(config)?;
        let mut best = Vec::new();
        loop {
            let requests = engine.ask();
            if requests.is_empty() {
                break;
            }
            let results: Vec<_> = requests.iter().map(|r| (r.id, self.mse(&r.expr))).collect();
            if let Ok(Progress::GenerationComplete { .. }) = engine.tell(results) {
                best.push(engine.snapshot().stats.best.unwrap_or(f64::INFINITY));
            }
        }
        let lisp = engine
            .best()
            .and_then(|id| engine.population().get(id))
            .map_or_else(String::new, |i| i.expr.to_lisp());
        Ok((best, lisp))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn breeding_timing_breeds_the_requested_population() {
        let t = breed_timing(50, 3);
        assert_eq!((t.population, t.samples), (50, 3));
        assert!(t.min <= t.median && t.median <= t.max);
        let mut e = evaluated_engine(50, 2);
        assert_eq!(e.ask().len(), 50);
        assert_eq!(e.generation(), 2);
    }
}
