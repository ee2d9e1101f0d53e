//! Timing of breeding, for `mlc bench gp` (wired by the CLI owner) and the criterion bench:
//! how long the engine takes to breed one generation from an evaluated one. Costs are synthetic
//! (derived from the individual's hash), because breeding does not look at what a cost means.
//! Never used by a campaign.

use std::time::{Duration, Instant};

use crate::gp::config::{FirstRest, GpConfig, PopulationSizes};
use crate::gp::engine::Engine;
use crate::law::InputLayout;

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
