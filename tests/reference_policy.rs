//! Reference policies on the mixing layer: what each estimate averages, that it is stored and
//! resumes exactly, and the measured scatter of the per-generation J of one fixed forcing (the
//! campaign's open-loop reference) under each policy.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use mlc::campaign::config::{OpenLoopSource, ReferencePolicy};
use mlc::campaign::{self, CampaignConfig, EventKind, RunEnd, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{ReferenceRunRow, Store};

/// A small MaxW LS campaign at x = 200 mm: few individuals, the LS open-loop optimum as the
/// given forcing (no map), no traces, no final statistics.
fn small(policy: ReferencePolicy, runs: usize, generations: usize, seed: u64) -> CampaignConfig {
    let mut c = presets::get("maxw-ls-200").unwrap();
    c.gp.generations = generations;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first: 8, rest: 8 });
    c.gp.reevaluation.best = 1;
    c.gp.reevaluation.times = 1;
    c.references.policy = Some(policy);
    c.references.runs = runs;
    c.references.open_loop = OpenLoopSource::Given { f: 19.0, dc: 0.5 };
    c.final_statistics.candidates = 0;
    c.trace_seconds = 0.0;
    c.seed = seed;
    c
}

fn finished(cfg: &CampaignConfig) -> (Store, i64, campaign::Summary) {
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, cfg).unwrap();
    let RunEnd::Finished(s) =
        campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap()
    else {
        panic!("not finished");
    };
    (store, id, *s)
}

/// Mean W of the stored runs (per run the mean over its conditions: one here), summed in order.
fn mean_w(runs: &[&ReferenceRunRow]) -> f64 {
    runs.iter().map(|r| r.w).sum::<f64>() / runs.len() as f64
}

fn sample_sd(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

#[test]
fn each_policy_averages_the_runs_it_says_and_stores_them() {
    let g_n = 4;
    // Pooled: generation g's estimate is the mean of every run of generations 1..=g.
    let (store, id, s) = finished(&small(ReferencePolicy::Pooled, 2, g_n, 3));
    let runs = store.reference_runs(id).unwrap();
    assert_eq!(
        runs.len(),
        2 * g_n,
        "two runs per generation, one condition"
    );
    let gens = store.generations(id).unwrap();
    for g in &gens {
        let upto: Vec<_> = runs
            .iter()
            .filter(|r| r.generation <= g.generation)
            .collect();
        assert_eq!(g.unforced.w.to_bits(), mean_w(&upto).to_bits());
        assert_eq!(g.unforced_uncertainty.runs as usize, upto.len());
        let w: Vec<f64> = upto.iter().map(|r| r.w).collect();
        let se = sample_sd(&w) / (w.len() as f64).sqrt();
        assert!(
            (g.unforced_uncertainty.w_se - se).abs() <= 1e-12 * se,
            "{g:?}"
        );
        // The first run of a generation keeps the seed it had with one run per generation.
        assert_eq!(g.unforced.seed, runs[2 * (g.generation as usize - 1)].seed);
    }
    assert_eq!(s.reference.policy, "pooled");
    assert_eq!(s.reference.runs as usize, 2 * g_n);
    let rel = s.reference.w_se / s.reference.w;
    assert!((s.reference.rel_se - rel).abs() < 1e-15);
    // No J is more precise than its reference.
    let o = s.open_loop.unwrap();
    assert!(o.j_se >= o.j_mean * s.reference.rel_se, "{o:?}");
    assert!(
        s.best.j_se >= s.best.j_mean * s.reference.rel_se,
        "{:?}",
        s.best
    );

    // Every generation with three runs: its own three, averaged.
    let (store, id, _) = finished(&small(ReferencePolicy::EveryGeneration, 3, g_n, 3));
    let runs = store.reference_runs(id).unwrap();
    assert_eq!(runs.len(), 3 * g_n);
    for g in store.generations(id).unwrap() {
        let own: Vec<_> = runs
            .iter()
            .filter(|r| r.generation == g.generation)
            .collect();
        assert_eq!(g.unforced.w.to_bits(), mean_w(&own).to_bits());
        assert_eq!(g.unforced_uncertainty.runs, 3);
        let w: Vec<f64> = own.iter().map(|r| r.w).collect();
        let se = sample_sd(&w) / 3f64.sqrt();
        assert!((g.unforced_uncertainty.w_se - se).abs() <= 1e-12 * se);
    }

    // Once: generation 1's runs serve every generation; nothing is measured again.
    let (store, id, s) = finished(&small(ReferencePolicy::Once, 2, g_n, 3));
    let runs = store.reference_runs(id).unwrap();
    assert_eq!(runs.len(), 2);
    assert!(runs.iter().all(|r| r.generation == 1));
    let gens = store.generations(id).unwrap();
    for g in &gens {
        assert_eq!(g.unforced, gens[0].unforced);
        assert_eq!(g.unforced_uncertainty.runs, 2);
    }
    assert_eq!(s.reference.policy, "once");

    // The paper's policy with one run: the estimate is that run bit for bit, as uncertain as
    // one run of the campaign is (unknown in generation 1).
    let (store, id, s) = finished(&small(ReferencePolicy::EveryGeneration, 1, g_n, 3));
    let runs = store.reference_runs(id).unwrap();
    let gens = store.generations(id).unwrap();
    for (g, r) in gens.iter().zip(&runs) {
        assert_eq!(
            (g.unforced.w.to_bits(), g.unforced.seed),
            (r.w.to_bits(), r.seed)
        );
    }
    assert!(gens[0].unforced_uncertainty.w_se.is_nan());
    let w: Vec<f64> = runs.iter().map(|r| r.w).collect();
    assert!((s.reference.w_se - sample_sd(&w)).abs() <= 1e-12 * s.reference.w_se);
    assert!(
        (s.reference.single_run_rel_sd - sample_sd(&w) / (w.iter().sum::<f64>() / w.len() as f64))
            .abs()
            < 1e-12
    );
}

#[test]
fn the_default_is_pooled_for_a_simulation_and_is_recorded() {
    let mut cfg = presets::get("maxw-ls-200").unwrap();
    cfg.references.policy = None;
    assert_eq!(cfg.reference_policy(), ReferencePolicy::Pooled);
    let store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let stored: CampaignConfig =
        serde_json::from_str(&store.campaign(id).unwrap().unwrap().config_json).unwrap();
    assert_eq!(stored.references.policy, Some(ReferencePolicy::Pooled));
    // The same config with or without the default written out is the same campaign.
    assert_eq!(campaign::find_unfinished(&store, &cfg).unwrap(), Some(id));
    let mut rig = cfg.clone();
    rig.plant = campaign::PlantKind::Rig;
    assert_eq!(rig.reference_policy(), ReferencePolicy::EveryGeneration);
    // A bad run count names the field and the range.
    cfg.references.runs = 0;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(
        e.contains("references.runs") && e.contains("1..=100"),
        "{e}"
    );
}

#[test]
fn a_pooled_campaign_stopped_mid_way_resumes_to_the_same_rows() {
    let cfg = small(ReferencePolicy::Pooled, 2, 4, 11);
    let (whole, wid, _) = finished(&cfg);
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let opts = RunOptions {
        stop: stop.clone(),
        commit_every: 1,
        ..RunOptions::default()
    };
    // Stop in generation 3, after its references are stored.
    let mut events = 0;
    let end = campaign::run(&mut store, id, &opts, &mut |e| {
        if let EventKind::Evaluation { generation: 3, .. } = e.kind {
            events += 1;
            if events == 2 {
                stop.store(true, Ordering::SeqCst);
            }
        }
    })
    .unwrap();
    assert_eq!(end, RunEnd::Stopped);
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    assert!(matches!(end, RunEnd::Finished(_)));
    // Debug strings: the rows hold NaN (no own cost on the mixing layer).
    assert_eq!(
        format!("{:?}", store.reference_runs(id).unwrap()),
        format!("{:?}", whole.reference_runs(wid).unwrap())
    );
    assert_eq!(
        store.content_hash(id).unwrap(),
        whole.content_hash(wid).unwrap()
    );
}

/// Relative sample standard deviation.
fn rel_scatter(x: &[f64]) -> f64 {
    sample_sd(x) / (x.iter().sum::<f64>() / x.len() as f64)
}

/// The relative scatter over the generations of the J of one fixed forcing, measured under
/// `policy`: (a) the forcing's generation-1 run (one noise seed) normalised by each
/// generation's unforced estimate, which is the reference's own part; (b) the campaign's
/// open-loop reference as stored, measured each generation with its own noise seed, which adds
/// the forced flow's own noise (no policy changes that part).
fn scatter(policy: ReferencePolicy, runs: usize, generations: usize, seed: u64) -> (f64, f64) {
    let (store, id, _) = finished(&small(policy, runs, generations, seed));
    let gens = store.generations(id).unwrap();
    let fixed_w = gens[0].open_loop.unwrap().measured.w;
    // MaxW: J_W = W / W_u.
    let fixed: Vec<f64> = gens.iter().map(|g| fixed_w / g.unforced.w).collect();
    let stored: Vec<f64> = gens
        .iter()
        .map(|g| g.open_loop.unwrap().measured.j)
        .collect();
    (rel_scatter(&fixed), rel_scatter(&stored))
}

#[test]
fn pooling_the_reference_halves_the_scatter_of_a_fixed_forcing() {
    let (generations, seed) = (25, 1);
    let paper = scatter(ReferencePolicy::EveryGeneration, 1, generations, seed);
    let averaged = scatter(ReferencePolicy::EveryGeneration, 4, generations, seed);
    let pooled = scatter(ReferencePolicy::Pooled, 1, generations, seed);
    println!(
        "relative scatter over {generations} generations of the J of the 19 Hz, 50 % forcing \
         (MaxW, LS, 200 mm, seed {seed}):\n  \
         one forcing run, each generation's reference: every_generation {:.2} %, \
         every_generation with 4 runs {:.2} %, pooled {:.2} %\n  \
         the stored open-loop reference (a new forcing run each generation): \
         every_generation {:.2} %, every_generation with 4 runs {:.2} %, pooled {:.2} %",
        paper.0 * 100.0,
        averaged.0 * 100.0,
        pooled.0 * 100.0,
        paper.1 * 100.0,
        averaged.1 * 100.0,
        pooled.1 * 100.0
    );
    assert!(
        pooled.0 <= 0.5 * paper.0,
        "pooled {pooled:?} paper {paper:?}"
    );
    // Four runs per generation: about half the single run's scatter (1/sqrt(4)).
    assert!(
        averaged.0 < 0.75 * paper.0,
        "averaged {averaged:?} paper {paper:?}"
    );
    // The forced flow's own noise stays in the stored reference: less scatter, not half.
    assert!(pooled.1 < paper.1, "pooled {pooled:?} paper {paper:?}");
}
