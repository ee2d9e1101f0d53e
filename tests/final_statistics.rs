//! The final statistics (the paper's Table 3): when the search ends, the best candidates of the
//! last generation are re-evaluated to a minimum number of evaluations, the winner is the best
//! mean, and the re-evaluations are deterministic and resume after an interruption.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use mlc::campaign::{self, CampaignConfig, EventKind, RunEnd, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::Store;

fn small_gmfm(seed: u64) -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.gp.generations = 3;
    c.gp.population = PopulationSizes::FirstRest(FirstRest {
        first: 40,
        rest: 20,
    });
    c.final_statistics.candidates = 3;
    c.final_statistics.min_evaluations = 6;
    c.seed = seed;
    c
}

fn run_to_end(store: &mut Store, id: i64, opts: &RunOptions) -> RunEnd {
    campaign::run(store, id, opts, &mut |_| {}).unwrap()
}

#[test]
fn the_best_law_has_the_minimum_evaluations_and_the_best_mean() {
    let cfg = small_gmfm(4);
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let RunEnd::Finished(s) = run_to_end(&mut store, id, &RunOptions::default()) else {
        panic!("not finished");
    };
    assert_eq!(s.best.chosen_by, "mean");
    assert!(s.best.evaluations >= 6, "{}", s.best.evaluations);
    assert_eq!(s.candidates.len(), 3);
    for c in &s.candidates {
        assert!(c.evaluations >= 6, "{c:?}");
    }
    // The plant's own cost is minimised: the winner has the lowest mean, and it is the
    // summary's best law.
    let best = s
        .candidates
        .iter()
        .map(|c| c.j_mean)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(s.best.j_mean, best);
    assert_eq!(s.best.j, best);
    assert_eq!(s.best.lisp, s.candidates[0].lisp);
    // Hand-computed: the mean and rms over the stored good evaluations of the winner.
    let hash = store
        .individuals(id)
        .unwrap()
        .into_iter()
        .find(|i| i.lisp == s.best.lisp)
        .unwrap()
        .hash;
    let js: Vec<f64> = store
        .evaluations_of(id, hash)
        .unwrap()
        .iter()
        .filter(|e| !e.bad)
        .map(|e| e.j)
        .collect();
    let m = js.iter().sum::<f64>() / js.len() as f64;
    let r = (js.iter().map(|j| (j - m) * (j - m)).sum::<f64>() / js.len() as f64).sqrt();
    assert!((s.best.j_mean - m).abs() < 1e-12 && (s.best.j_rms - r).abs() < 1e-12);

    // Without final statistics the last generation's best is reported as GP ranked it.
    let mut off = small_gmfm(4);
    off.final_statistics.candidates = 0;
    let id = campaign::create(&store, &off).unwrap();
    let RunEnd::Finished(s) = run_to_end(&mut store, id, &RunOptions::default()) else {
        panic!("not finished");
    };
    assert_eq!(s.best.chosen_by, "estimator");
    assert!(s.candidates.is_empty());
}

#[test]
fn the_final_re_evaluations_resume_to_the_same_rows() {
    let mut cfg = small_gmfm(9);
    // Many final evaluations on one worker thread: the worker checks the stop flag before each
    // one, so the stop set at the first final event leaves most of them undone (with the
    // default threads and a dozen evaluations, a fast machine finished the batch first).
    cfg.final_statistics.min_evaluations = 40;
    let mut whole = Store::open_in_memory().unwrap();
    let a = campaign::create(&whole, &cfg).unwrap();
    run_to_end(&mut whole, a, &RunOptions::default());
    let expected = whole.content_hash(a).unwrap();

    // Stop at the first final re-evaluation (generation 4 does not exist in the GP run).
    let mut store = Store::open_in_memory().unwrap();
    let b = campaign::create(&store, &cfg).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let opts = RunOptions {
        stop: stop.clone(),
        commit_every: 1,
        parallelism: Some(1),
        ..RunOptions::default()
    };
    let flag = stop.clone();
    let end = campaign::run(&mut store, b, &opts, &mut |e| {
        if let EventKind::Evaluation { generation: 4, .. } = e.kind {
            flag.store(true, Ordering::SeqCst);
        }
    })
    .unwrap();
    assert_eq!(end, RunEnd::Stopped);
    let partial = store.evaluations_in_generation(b, 4).unwrap().len();
    assert!(partial >= 1, "the stop came before any final evaluation");
    stop.store(false, Ordering::SeqCst);
    let RunEnd::Finished(_) = run_to_end(&mut store, b, &opts) else {
        panic!("not finished");
    };
    assert!(store.evaluations_in_generation(b, 4).unwrap().len() > partial);
    assert_eq!(store.content_hash(b).unwrap(), expected);
}
