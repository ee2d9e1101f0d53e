//! Convergence sanity: symbolic regression of the known law `b = S0*S1 - sin(S2)` with the cost =
//! mean squared error over 100 fixed points in [-1, 1]^3, driven through the ask/tell engine and
//! evaluated with the reference interpreter.
//!
//! Measured on this code with these points (seeds 0..100, release): with the paper's budget
//! (1000 + 24 x 100) the law is recovered exactly (MSE < 1e-6) for 5 of 100 seeds (final best MSE:
//! quartiles 4.7e-3 / 9.8e-2 / 1.1e-1): a population of 100 with tournament 7 converges onto one
//! structure (typically a fit of `-S2`, or `S0*S1 - S2`) within ~10 generations. With 1000
//! individuals for 50 generations it is recovered for 13 of seeds 0..20 (4 of the 5 used below).
//! So the default-budget test checks what the paper's rules guarantee (elitism: the best never
//! gets worse; the search improves on the random generation), and exact recovery is checked with
//! the larger budget.

use mlc::gp::config::{FirstRest, GpConfig, PopulationSizes};
use mlc::gp::random::{Purpose, stream};
use mlc::gp::{Engine, Interpreter, Progress};
use mlc::law::{InputLayout, Law};
use rand::RngExt;

fn points() -> Vec<[f64; 3]> {
    let mut rng = stream(42, Purpose::Evaluation, &[0]);
    (0..100)
        .map(|_| {
            [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ]
        })
        .collect()
}

fn target(p: &[f64; 3]) -> f64 {
    p[0] * p[1] - p[2].sin()
}

/// Run a campaign; the best cost after each generation.
fn best_per_generation(config: GpConfig, pts: &[[f64; 3]]) -> Vec<f64> {
    let layout = config.inputs;
    let mut engine = Engine::new(config).expect("valid config");
    let mut best = Vec::new();
    let mut out = [0.0];
    loop {
        let requests = engine.ask();
        if requests.is_empty() {
            break;
        }
        let results: Vec<_> = requests
            .iter()
            .map(|r| {
                let law = Interpreter::new(&r.expr, &layout).expect("GP only uses layout inputs");
                let mse = pts
                    .iter()
                    .map(|p| {
                        law.eval(p, &mut out);
                        (out[0] - target(p)).powi(2)
                    })
                    .sum::<f64>()
                    / pts.len() as f64;
                (r.id, mse)
            })
            .collect();
        if let Progress::GenerationComplete { .. } = engine.tell(results).unwrap() {
            let s = engine.snapshot();
            let b = s.stats.best.expect("some law is not a bad value");
            assert_eq!(s.best.as_ref().and_then(|v| v.cost), Some(b));
            best.push(b);
        }
    }
    best
}

fn config(seed: u64) -> GpConfig {
    GpConfig {
        inputs: InputLayout::sensors(3),
        seed,
        ..GpConfig::default()
    }
}

#[test]
fn default_budget_best_never_worsens_and_improves_on_the_random_generation() {
    let pts = points();
    let mut improved = 0;
    let mut finals = Vec::new();
    for seed in 0..5 {
        let best = best_per_generation(config(seed), &pts);
        assert_eq!(best.len(), 25);
        for g in 1..best.len() {
            assert!(
                best[g] <= best[g - 1],
                "seed {seed}: best got worse in generation {}: {} -> {}",
                g + 1,
                best[g - 1],
                best[g]
            );
        }
        if best[24] < best[0] {
            improved += 1;
        }
        finals.push(best[24]);
    }
    eprintln!("final best MSE per seed (paper budget): {finals:?}");
    // Measured: all 5 seeds end below the first generation's best (by 4 % to 26 %).
    assert!(
        improved >= 4,
        "only {improved} of 5 seeds improved: {finals:?}"
    );
}

#[test]
fn larger_budget_recovers_the_law_exactly_for_most_seeds() {
    let pts = points();
    let mut hits = Vec::new();
    let mut finals = Vec::new();
    for seed in 0..5 {
        let c = GpConfig {
            generations: 50,
            population: PopulationSizes::FirstRest(FirstRest {
                first: 1000,
                rest: 1000,
            }),
            ..config(seed)
        };
        let best = best_per_generation(c, &pts);
        for g in 1..best.len() {
            assert!(best[g] <= best[g - 1], "seed {seed}, generation {}", g + 1);
        }
        let last = *best.last().unwrap();
        finals.push(last);
        if last < 1e-6 {
            hits.push(seed);
        }
    }
    eprintln!("final best MSE per seed (1000 x 50): {finals:?}");
    assert!(
        hits.len() >= 3,
        "exact recovery only for seeds {hits:?}: {finals:?}"
    );
}
