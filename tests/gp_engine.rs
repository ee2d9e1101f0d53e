//! The GP engine through its public ask/tell API: reproducibility, order independence, the
//! evaluation and re-evaluation rules, duplicates, operator probabilities, limits, validation.

use std::collections::HashSet;

use mlc::gp::config::{
    DuplicatePolicy, Estimator, FirstRest, GpConfig, PopulationSizes, Probabilities, Reevaluation,
};
use mlc::gp::population::estimate;
use mlc::gp::random::{Fingerprinter, Method, Purpose, stream};
use mlc::gp::variation::{MutationKind, Variation};
use mlc::gp::{BAD_COST, Engine, EvalRequest, IndividualId, Operation, Phase, Progress, TellError};
use mlc::law::InputLayout;
use rand::RngExt;
use rand::seq::SliceRandom;

fn small(seed: u64) -> GpConfig {
    GpConfig {
        generations: 10,
        population: PopulationSizes::FirstRest(FirstRest {
            first: 200,
            rest: 50,
        }),
        inputs: InputLayout::sensors(3),
        seed,
        ..GpConfig::default()
    }
}

/// A noisy synthetic cost: depends on the law and on the evaluation seed (plant noise).
fn noisy_cost(r: &EvalRequest) -> f64 {
    (r.individual.0 % 10_007) as f64 / 10_007.0 + (r.seed % 1000) as f64 * 1e-4
}

/// Drive a whole campaign; `shuffle` permutes every batch and tells it in three parts.
/// Returns per generation the slot ids and the snapshot as JSON.
fn run(config: GpConfig, shuffle: Option<u64>) -> Vec<(Vec<IndividualId>, String)> {
    let mut engine = Engine::new(config).expect("valid config");
    let mut out = Vec::new();
    let mut rng = stream(shuffle.unwrap_or(0), Purpose::Breed, &[99]);
    loop {
        let requests = engine.ask();
        if requests.is_empty() {
            break;
        }
        let mut results: Vec<_> = requests.iter().map(|r| (r.id, noisy_cost(r))).collect();
        let progress = if shuffle.is_some() {
            results.shuffle(&mut rng);
            let third = results.len() / 3;
            let rest = results.split_off(third);
            let p = engine.tell(results).unwrap();
            assert!(matches!(p, Progress::Waiting { .. }) || third == 0);
            let mut rest = rest;
            let last = rest.split_off(rest.len() / 2);
            engine.tell(rest).unwrap();
            engine.tell(last).unwrap()
        } else {
            engine.tell(results).unwrap()
        };
        if let Progress::GenerationComplete { .. } = progress {
            out.push((
                engine.ids(),
                serde_json::to_string(&engine.snapshot()).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn same_seed_same_generations_different_seed_different() {
    let a = run(small(7), None);
    let b = run(small(7), None);
    assert_eq!(a.len(), 10);
    assert_eq!(a, b);
    let c = run(small(8), None);
    assert_eq!(c.len(), 10);
    for (g, (x, y)) in a.iter().zip(&c).enumerate() {
        assert_ne!(x.0, y.0, "generation {} equal for two seeds", g + 1);
    }
}

#[test]
fn order_of_results_does_not_change_the_outcome() {
    let plain = run(small(11), None);
    let shuffled = run(small(11), Some(1));
    let shuffled2 = run(small(11), Some(2));
    assert_eq!(plain, shuffled);
    assert_eq!(plain, shuffled2);
}

#[test]
fn evaluation_seeds_depend_on_generation_slot_and_repetition_only() {
    let mut a = Engine::new(small(3)).unwrap();
    let mut b = Engine::new(small(3)).unwrap();
    let ra = a.ask();
    let rb = b.ask();
    assert_eq!(ra, rb);
    let seeds: HashSet<u64> = ra.iter().map(|r| r.seed).collect();
    assert_eq!(seeds.len(), ra.len());
    let mut c = Engine::new(small(4)).unwrap();
    let rc = c.ask();
    assert!(ra.iter().zip(&rc).all(|(x, y)| x.seed != y.seed));
}

#[test]
fn first_generation_of_1000_has_no_duplicates() {
    for behavioural in [false, true] {
        let config = GpConfig {
            behavioural_duplicates: behavioural,
            inputs: InputLayout::sensors(3),
            seed: 5,
            ..GpConfig::default()
        };
        let mut engine = Engine::new(config).unwrap();
        let requests = engine.ask();
        assert_eq!(requests.len(), 1000);
        let ids: HashSet<IndividualId> = requests.iter().map(|r| r.individual).collect();
        assert_eq!(ids.len(), 1000);
        let canon: HashSet<u64> = requests
            .iter()
            .map(|r| r.expr.canonical_hash(Some(0.01)))
            .collect();
        assert_eq!(canon.len(), 1000);
        let f = Fingerprinter::new(InputLayout::sensors(3));
        let behaviours: HashSet<u64> = requests.iter().map(|r| f.fingerprint(&r.expr)).collect();
        let snap = engine.snapshot();
        assert_eq!(snap.breeding.duplicates_accepted, 0);
        assert!(
            snap.breeding.duplicate_redraws > 0,
            "no duplicate was ever drawn"
        );
        if behavioural {
            assert_eq!(behaviours.len(), 1000);
        } else {
            // Without the switch behavioural duplicates exist (e.g. (+ S0 S0) and (* 2 S0)); this
            // shows the check above is not vacuous.
            assert!(behaviours.len() < 1000);
        }
        // Ramped half-and-half over 3..=10.
        let depths: HashSet<u32> = requests.iter().map(|r| r.expr.depth()).collect();
        assert_eq!(depths, (3..=10).collect());
    }
}

#[test]
fn later_generations_have_no_duplicates_by_default_and_may_with_the_papers_rule() {
    let ids = run(small(21), None);
    for (ids, _) in &ids {
        let set: HashSet<_> = ids.iter().collect();
        assert_eq!(set.len(), ids.len());
    }
    let config = GpConfig {
        duplicates: DuplicatePolicy::FirstGeneration,
        ..small(21)
    };
    let any_dup = run(config, None)
        .iter()
        .skip(1)
        .any(|(ids, _)| ids.iter().collect::<HashSet<_>>().len() < ids.len());
    assert!(any_dup, "replication and elitism should produce duplicates");
}

#[test]
fn variation_keeps_depth_and_size_limits_over_100000_operations() {
    for outputs in [1usize, 2] {
        let config = GpConfig {
            inputs: InputLayout::sensors(3),
            outputs,
            max_size: 60,
            ..GpConfig::default()
        };
        let v = Variation::new(&config);
        let g = v.generator();
        let mut rng = stream(17, Purpose::Breed, &[outputs as u64]);
        // A pool of parents that itself evolves, so deep and large trees occur.
        let mut pool: Vec<_> = (0..200)
            .map(|i| {
                let (m, d) = g.ramp(i);
                g.expr(&mut rng, m, d)
            })
            .collect();
        assert!(pool.iter().all(|e| v.fits(e)));
        let (mut applied, mut failed) = (0usize, 0usize);
        let mut max_depth_seen = 0;
        for _ in 0..50_000 {
            let i = rng.random_range(0..pool.len());
            let j = rng.random_range(0..pool.len());
            let crossover = rng.random_bool(0.5);
            let children = if crossover {
                v.crossover(&mut rng, &pool[i], &pool[j])
                    .map(|(a, b)| vec![a, b])
            } else {
                let kind = v.mutation_kind(&mut rng);
                v.mutate(&mut rng, &pool[i], kind).map(|c| vec![c])
            };
            match children {
                Some(cs) => {
                    applied += 1;
                    for (k, c) in cs.into_iter().enumerate() {
                        assert_eq!(c.n_outputs(), outputs);
                        for t in c.outputs() {
                            assert!(
                                (3..=10).contains(&t.depth()) && t.len() <= 60,
                                "depth {} size {}: {c}",
                                t.depth(),
                                t.len()
                            );
                        }
                        max_depth_seen = max_depth_seen.max(c.depth());
                        pool[if k == 0 { i } else { j }] = c;
                    }
                }
                None => failed += 1,
            }
        }
        assert_eq!(applied + failed, 50_000);
        assert!(
            applied > 40_000,
            "only {applied} of 50000 operations applied"
        );
        assert_eq!(max_depth_seen, 10, "the limit was never approached");
    }
}

#[test]
fn generator_respects_a_method_and_depth() {
    let config = GpConfig {
        inputs: InputLayout::sensors(2),
        ..GpConfig::default()
    };
    let v = Variation::new(&config);
    let mut rng = stream(1, Purpose::Initial, &[]);
    for d in 3..=10 {
        let e = v.generator().expr(&mut rng, Method::Full, d);
        assert_eq!(e.depth(), d);
    }
}

/// Chi-square statistic of observed counts against probabilities.
fn chi_square(counts: &[usize], probs: &[f64]) -> f64 {
    let n: usize = counts.iter().sum();
    counts
        .iter()
        .zip(probs)
        .filter(|(_, p)| **p > 0.0)
        .map(|(&c, &p)| {
            let e = n as f64 * p;
            (c as f64 - e).powi(2) / e
        })
        .sum()
}

#[test]
fn operation_probabilities_are_observed() {
    let config = GpConfig {
        generations: 40,
        population: PopulationSizes::FirstRest(FirstRest {
            first: 300,
            rest: 300,
        }),
        reevaluation: Reevaluation { best: 0, times: 0 },
        probabilities: Probabilities {
            replication: 0.2,
            crossover: 0.5,
            mutation: 0.3,
        },
        ..small(31)
    };
    let mut engine = Engine::new(config).unwrap();
    let mut draws = [0usize; 3];
    let mut ops = std::collections::HashMap::new();
    loop {
        let requests = engine.ask();
        if requests.is_empty() {
            break;
        }
        let results: Vec<_> = requests.iter().map(|r| (r.id, noisy_cost(r))).collect();
        engine.tell(results).unwrap();
        let s = engine.snapshot();
        draws[0] += s.breeding.replication_draws;
        draws[1] += s.breeding.crossover_draws;
        draws[2] += s.breeding.mutation_draws;
        for v in &s.individuals {
            *ops.entry(v.operation).or_insert(0usize) += 1;
        }
        if s.generation > 1 {
            // Every bred slot is explained by the draws.
            let made = s.individuals.len() - s.breeding.elites;
            let upper = s.breeding.replication_draws
                + 2 * s.breeding.crossover_draws
                + s.breeding.mutation_draws;
            assert!(made <= upper);
            let crossed = s
                .individuals
                .iter()
                .filter(|v| v.operation == Operation::Crossover)
                .count();
            assert!(crossed <= 2 * (s.breeding.crossover_draws - s.breeding.crossover_fallbacks));
        }
    }
    // 2 degrees of freedom: P(chi2 > 13.8) = 0.001.
    let chi = chi_square(&draws, &[0.2, 0.5, 0.3]);
    assert!(chi < 13.8, "draws {draws:?}, chi-square {chi}");
    assert!(draws.iter().sum::<usize>() > 5000);
    // A wrong mapping (e.g. swapped probabilities) would be far off.
    assert!(chi_square(&draws, &[0.5, 0.2, 0.3]) > 100.0);
    for op in [
        Operation::Elitism,
        Operation::Replication,
        Operation::Crossover,
        Operation::MutationSubtree,
        Operation::MutationConstant,
        Operation::MutationHoist,
        Operation::MutationShrink,
    ] {
        assert!(ops.get(&op).copied().unwrap_or(0) > 0, "{op:?} never seen");
    }

    // Mutation kinds by weight.
    let weighted = GpConfig {
        mutation_weights: mlc::gp::config::MutationWeights {
            subtree: 4.0,
            constant: 3.0,
            hoist: 2.0,
            shrink: 1.0,
        },
        ..small(1)
    };
    let v = Variation::new(&weighted);
    let mut rng = stream(2, Purpose::Breed, &[0]);
    let mut counts = [0usize; 4];
    for _ in 0..20_000 {
        let k = v.mutation_kind(&mut rng);
        counts[MutationKind::ALL.iter().position(|x| *x == k).unwrap()] += 1;
    }
    // 3 degrees of freedom: P(chi2 > 16.3) = 0.001.
    let chi = chi_square(&counts, &[0.4, 0.3, 0.2, 0.1]);
    assert!(chi < 16.3, "kinds {counts:?}, chi-square {chi}");
}

/// A scripted campaign: 4 slots, re-evaluate the best 2 three more times, every generation.
fn scripted(estimator: Estimator) -> GpConfig {
    GpConfig {
        generations: 3,
        population: PopulationSizes::List(vec![6, 4]),
        tournament_size: 2,
        elitism: 1,
        reevaluation: Reevaluation { best: 2, times: 3 },
        estimator,
        bad_value_threshold: 100.0,
        inputs: InputLayout::sensors(2),
        seed: 77,
        ..GpConfig::default()
    }
}

/// The scripted cost of a request: the slot's base cost plus the repetition, except slot 5 of the
/// first generation, which is a bad value.
fn script(r: &EvalRequest) -> f64 {
    if r.id.generation == 1 && r.id.slot == 5 {
        return f64::NAN;
    }
    let base = [5.0, 1.0, 4.0, 2.0, 3.0, 0.0][r.id.slot as usize % 6];
    base + r.id.repetition as f64 * 0.5 + r.id.generation as f64 * 0.25
}

#[test]
fn cumulative_estimators_and_reevaluation_on_a_scripted_sequence() {
    for estimator in [
        Estimator::Mean,
        Estimator::Median,
        Estimator::Last,
        Estimator::Worst,
    ] {
        let mut engine = Engine::new(scripted(estimator)).unwrap();
        let mut told: std::collections::HashMap<IndividualId, Vec<f64>> = Default::default();
        let mut best_cost = Vec::new();
        for generation in 1..=3usize {
            let requests = engine.ask();
            assert_eq!(engine.generation(), generation);
            assert_eq!(requests.len(), if generation == 1 { 6 } else { 4 });
            assert!(requests.iter().all(|r| r.id.repetition == 0));
            assert!(requests.iter().all(|r| r.phase == Phase::Evaluation));
            // Results come back in reverse order.
            let results: Vec<_> = requests.iter().rev().map(|r| (r.id, script(r))).collect();
            for r in &requests {
                told.entry(r.individual).or_default().push(script(r));
            }
            let p = engine.tell(results).unwrap();
            assert_eq!(p, Progress::Reevaluate { requests: 6 });
            assert_eq!(engine.phase(), Phase::Reevaluation);

            // The two best distinct, non-bad individuals, three more times each.
            let snap = engine.snapshot();
            let ranking = engine.ranking().to_vec();
            let best2: Vec<IndividualId> = ranking[..2]
                .iter()
                .map(|&s| snap.individuals[s].id)
                .collect();
            let re = engine.ask();
            assert_eq!(re.len(), 6);
            assert!(re.iter().all(|r| r.phase == Phase::Reevaluation));
            let re_ids: HashSet<IndividualId> = re.iter().map(|r| r.individual).collect();
            assert_eq!(re_ids, best2.iter().copied().collect());
            let reps: Vec<u32> = re.iter().map(|r| r.id.repetition).collect();
            assert_eq!(reps, vec![1, 2, 3, 1, 2, 3]);
            // ask() does not advance while requests are outstanding.
            assert_eq!(engine.ask(), re);
            for r in &re {
                told.entry(r.individual).or_default().push(script(r));
            }
            let p = engine.tell(re.iter().map(|r| (r.id, script(r)))).unwrap();
            assert_eq!(
                p,
                Progress::GenerationComplete {
                    generation,
                    last: generation == 3
                }
            );
            assert_eq!(engine.phase(), Phase::Complete);

            // Every individual's cost is the estimator over all its evaluations so far, in
            // chronological order.
            let snap = engine.snapshot();
            for v in &snap.individuals {
                let costs = &told[&v.id];
                assert_eq!(v.evaluations.len(), costs.len(), "{estimator:?}");
                let e = estimate(estimator, costs, 100.0).unwrap();
                let expected = if e.is_finite() && e <= 100.0 {
                    e
                } else {
                    BAD_COST
                };
                assert_eq!(v.cost, Some(expected), "{estimator:?} {:?}", costs);
                assert_eq!(v.bad, expected == BAD_COST);
                let seq: Vec<f64> = v.evaluations.iter().map(|e| e.cost).collect();
                assert_eq!(
                    seq.iter().map(|c| c.to_bits()).collect::<Vec<_>>(),
                    costs.iter().map(|c| c.to_bits()).collect::<Vec<_>>()
                );
            }
            if generation == 1 {
                // The NaN slot is bad, ranked last and not re-evaluated.
                assert!(snap.individuals[5].bad);
                assert_eq!(snap.individuals[5].cost, Some(BAD_COST));
                assert_eq!(*engine.ranking().last().unwrap(), 5);
                assert_eq!(snap.stats.bad, 1);
                assert!(!re_ids.contains(&snap.individuals[5].id));
            } else {
                // The elite reappears, is evaluated again and keeps its earlier evaluations.
                let elite = &snap.individuals[0];
                assert_eq!(elite.operation, Operation::Elitism);
                assert!(elite.evaluations.len() >= 2 + 3);
                assert!(elite.first_generation < generation);
            }
            best_cost.push(snap.best.as_ref().unwrap().cost.unwrap());
        }
        assert!(engine.is_finished());
        assert!(engine.ask().is_empty());
        assert_eq!(best_cost.len(), 3);
    }
}

#[test]
fn tell_rejects_unknown_and_repeated_results_atomically() {
    let mut engine = Engine::new(scripted(Estimator::Mean)).unwrap();
    let requests = engine.ask();
    let a = requests[0].id;
    let mut bogus = a;
    bogus.slot = 999;
    assert_eq!(
        engine.tell(vec![(a, 1.0), (bogus, 1.0)]),
        Err(TellError::UnknownRequest(bogus))
    );
    // Nothing of the failed call was applied.
    assert_eq!(engine.outstanding().len(), 6);
    assert_eq!(
        engine.tell(vec![(a, 1.0), (a, 2.0)]),
        Err(TellError::Duplicate(a))
    );
    assert_eq!(
        engine.tell(vec![(a, 1.0)]),
        Ok(Progress::Waiting { remaining: 5 })
    );
    assert_eq!(engine.tell(vec![(a, 1.0)]), Err(TellError::Duplicate(a)));
    assert_eq!(engine.ask().len(), 5);
}

#[test]
fn no_reevaluation_when_switched_off() {
    let config = GpConfig {
        reevaluation: Reevaluation { best: 0, times: 5 },
        ..scripted(Estimator::Mean)
    };
    let mut engine = Engine::new(config).unwrap();
    let requests = engine.ask();
    let p = engine
        .tell(requests.iter().map(|r| (r.id, script(r))))
        .unwrap();
    assert_eq!(
        p,
        Progress::GenerationComplete {
            generation: 1,
            last: false
        }
    );
}

#[test]
fn snapshot_carries_genealogy_and_statistics() {
    let mut engine = Engine::new(small(5)).unwrap();
    for _ in 0..2 {
        loop {
            let requests = engine.ask();
            let p = engine
                .tell(requests.iter().map(|r| (r.id, noisy_cost(r))))
                .unwrap();
            if matches!(p, Progress::GenerationComplete { .. }) {
                break;
            }
        }
    }
    let s = engine.snapshot();
    assert_eq!(s.generation, 2);
    let previous: HashSet<IndividualId> = engine
        .population()
        .iter()
        .filter(|i| i.first_generation == 1)
        .map(|i| i.id)
        .collect();
    for v in &s.individuals {
        assert_eq!(v.lisp.parse::<mlc::gp::Expr>().unwrap().depth(), v.depth);
        match v.operation {
            Operation::Crossover => assert_eq!(v.parents.len(), 2),
            Operation::Random => panic!("random individual in generation 2"),
            _ => assert_eq!(v.parents.len(), 1),
        }
        assert!(v.parents.iter().all(|p| previous.contains(p)));
        if matches!(v.operation, Operation::Elitism | Operation::Replication) {
            assert_eq!(v.parents[0], v.id);
            assert!(v.first_generation == 1);
        }
        assert!(v.rank.is_some());
    }
    let st = s.stats;
    assert_eq!(st.size, 50);
    assert_eq!(st.evaluated, 50);
    let (b, q1, m, q3, w) = (
        st.best.unwrap(),
        st.q1.unwrap(),
        st.median.unwrap(),
        st.q3.unwrap(),
        st.worst.unwrap(),
    );
    assert!(b <= q1 && q1 <= m && m <= q3 && q3 <= w);
    assert_eq!(s.best.as_ref().unwrap().cost, Some(b));
    let json: serde_json::Value = serde_json::to_value(&s).unwrap();
    for key in [
        "generation",
        "phase",
        "individuals",
        "best",
        "stats",
        "breeding",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    let ind = &json["individuals"][0];
    for key in [
        "slot",
        "id",
        "lisp",
        "depth",
        "size",
        "parents",
        "operation",
        "first_generation",
        "evaluations",
        "cost",
        "bad",
        "rank",
    ] {
        assert!(ind.get(key).is_some(), "{key}");
    }
    assert!(ind["id"].as_str().unwrap().len() == 16);
}

#[test]
fn a_restarted_engine_replaying_stored_results_continues_identically() {
    // What a campaign does after a crash: a fresh engine with the same config is fed the stored
    // results of the requests it asks for again, then carries on.
    let mut store = std::collections::HashMap::new();
    let mut first = Engine::new(small(13)).unwrap();
    for _ in 0..7 {
        let requests = first.ask();
        let results: Vec<_> = requests.iter().map(|r| (r.id, noisy_cost(r))).collect();
        for &(id, c) in &results {
            store.insert(id, c);
        }
        first.tell(results).unwrap();
    }
    // Only half of the next batch was committed before the "crash".
    let partial = first.ask();
    for r in &partial[..partial.len() / 2] {
        store.insert(r.id, noisy_cost(r));
    }

    let mut resumed = Engine::new(small(13)).unwrap();
    loop {
        let requests = resumed.ask();
        let known: Vec<_> = requests
            .iter()
            .filter_map(|r| store.get(&r.id).map(|&c| (r.id, c)))
            .collect();
        if known.is_empty() {
            break;
        }
        resumed.tell(known).unwrap();
    }
    assert_eq!(resumed.generation(), first.generation());
    let outstanding: Vec<_> = resumed.outstanding().iter().map(|r| r.id).collect();
    assert_eq!(outstanding.len(), partial.len() - partial.len() / 2);
    // Finish both the same way: identical from here on.
    let finish = |mut e: Engine| {
        while !e.is_finished() {
            let requests = e.ask();
            e.tell(requests.iter().map(|r| (r.id, noisy_cost(r))))
                .unwrap();
        }
        serde_json::to_string(&e.snapshot()).unwrap()
    };
    first
        .tell(
            partial[..partial.len() / 2]
                .iter()
                .map(|r| (r.id, noisy_cost(r))),
        )
        .unwrap();
    assert_eq!(finish(first), finish(resumed));
}

#[test]
fn engine_is_send() {
    fn send<T: Send + 'static>() {}
    send::<Engine>();
    send::<EvalRequest>();
}
