//! Convergence sanity: symbolic regression of the known law `b = S0*S1 - sin(S2)` with the cost =
//! mean squared error over 100 fixed points in [-1, 1]^3 ([`Regression`]), driven through the
//! ask/tell engine and evaluated with the reference interpreter.
//!
//! Measured on this code (release, `mlc bench gp --recovery 200`, i.e. seeds 0..200): with the
//! paper's budget (1000 + 24 x 100, tournament 7, 0.1/0.65/0.25, elitism 1, depth 3..10) the law is
//! recovered (MSE < 1e-6) for 32 of 200 seeds (16 %; seeds 0..100: 19, 100..200: 13), and 83 of
//! 200 end below MSE 1e-2 (mostly `S0*S1 - S2` or `S0*S1 - tanh(S2)`, local optima one leaf away).
//! Before the ECJ-faithful node selection, mutation depth and terminal draw it was 14 of 200 (7 %;
//! 5 of seeds 0..100) and 55 of 200 below 1e-2. More budget of the same kind helps slowly: 50
//! generations of 100 give 26 of seeds 0..100, 25 generations of 200 give 29 of 100.
//! So "most seeds" is NOT what the paper's budget gives on this problem; a population of 100 with
//! tournament 7 converges onto one structure within ~10 generations. With 1000 individuals for 50
//! generations it is 16 of seeds 0..20 (80 %). The tests assert these facts with margin on fixed
//! seeds (deterministic: a change of the search that halves the rate fails them).

use mlc::gp::bench::{RECOVERED, Regression};
use mlc::gp::config::{FirstRest, GpConfig, PopulationSizes};

/// Best cost per generation, checking that it never gets worse (elitism, deterministic cost).
fn run_monotone(problem: &Regression, config: GpConfig) -> Vec<f64> {
    let seed = config.seed;
    let generations = config.generations;
    let (best, law) = problem.run(config).expect("valid config");
    assert_eq!(best.len(), generations, "seed {seed}");
    for g in 1..best.len() {
        assert!(
            best[g] <= best[g - 1],
            "seed {seed}: best got worse in generation {}: {} -> {} ({law})",
            g + 1,
            best[g - 1],
            best[g]
        );
    }
    best
}

#[test]
fn paper_budget_recovers_the_law_for_some_seeds_and_the_best_never_worsens() {
    let problem = Regression::new();
    let (mut recovered, mut close, mut improved) = (Vec::new(), 0, 0);
    let seeds = 0..60u64;
    for seed in seeds.clone() {
        let best = run_monotone(&problem, Regression::config(seed));
        let last = best[best.len() - 1];
        if last < RECOVERED {
            recovered.push(seed);
        }
        if last < 1e-2 {
            close += 1;
        }
        if last < best[0] {
            improved += 1;
        }
    }
    eprintln!(
        "paper budget, seeds {seeds:?}: recovered {recovered:?}, {close} below 1e-2, {improved} improved"
    );
    // Measured: 10 of 60 recovered, 24 below 1e-2, 59 of 60 improve on generation 1. The thresholds
    // are about half / three quarters of that: a change that only reshuffles the random streams
    // fails them with a few per cent probability (binomial at the 200-seed rates), while the code
    // before the ECJ fixes (4 and 18 on these seeds) fails the first.
    assert!(
        recovered.len() >= 5,
        "recovered only for seeds {recovered:?} of {seeds:?}"
    );
    assert!(close >= 18, "only {close} of 60 seeds end below MSE 1e-2");
    assert!(improved >= 55, "only {improved} of 60 seeds improved");
}

#[test]
fn larger_budget_recovers_the_law_for_most_seeds() {
    let problem = Regression::new();
    let mut recovered = Vec::new();
    for seed in 0..5 {
        let c = GpConfig {
            generations: 50,
            population: PopulationSizes::FirstRest(FirstRest {
                first: 1000,
                rest: 1000,
            }),
            ..Regression::config(seed)
        };
        let best = run_monotone(&problem, c);
        if best[best.len() - 1] < RECOVERED {
            recovered.push(seed);
        }
    }
    // Measured: all 5 (16 of seeds 0..20).
    assert!(
        recovered.len() >= 3,
        "1000 x 50 recovered the law only for seeds {recovered:?} of 0..5"
    );
}
