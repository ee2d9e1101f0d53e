//! Campaign integration tests: determinism of the stored rows, crash and resume of the `mlc run`
//! binary under SIGKILL, and a small mean-field campaign that must beat b = 0 by far.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mlc::campaign::{self, CampaignConfig, RunEnd, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{Durability, Store};

mod common;
use common::TempDir;

/// A mean-field campaign of a few generations (cheap: an evaluation is 5000 RK4 steps).
fn small_gmfm(generations: usize, first: usize, rest: usize, seed: u64) -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.gp.generations = generations;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first, rest });
    c.seed = seed;
    c
}

/// Run a config to its end in a fresh database; returns (campaign id, content hash, summary).
fn run_fresh(db: &Path, cfg: &CampaignConfig) -> (i64, u64, campaign::Summary) {
    let mut store = Store::open(db, Durability::Normal).unwrap();
    let id = campaign::create(&store, cfg).unwrap();
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    let RunEnd::Finished(summary) = end else {
        panic!("campaign did not finish: {end:?}");
    };
    (id, store.content_hash(id).unwrap(), *summary)
}

#[test]
fn same_config_and_seed_give_identical_stored_rows() {
    let dir = TempDir::new("determinism");
    let cfg = small_gmfm(3, 60, 30, 11);
    let (_, h1, s1) = run_fresh(&dir.path("a.db"), &cfg);
    let (_, h2, s2) = run_fresh(&dir.path("b.db"), &cfg);
    assert_eq!(
        h1, h2,
        "stored rows differ between two runs of the same config and seed"
    );
    assert_eq!(s1.best.lisp, s2.best.lisp);
    assert_eq!(s1.best.j.to_bits(), s2.best.j.to_bits());

    // Another thread count changes the config (so the hash) but no result: compare the
    // exports without the campaign row and the wall times.
    let mut serial = cfg.clone();
    serial.parallelism = 1;
    run_fresh(&dir.path("serial.db"), &serial);
    let results = |db: &str| {
        let store = Store::open(dir.path(db), Durability::Normal).unwrap();
        let mut v = store.export_json(1).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("campaign");
        o.remove("config");
        for e in o["evaluations"].as_array_mut().unwrap() {
            e.as_object_mut().unwrap().remove("wall_ns");
        }
        v
    };
    assert_eq!(results("a.db"), results("serial.db"));

    let other = small_gmfm(3, 60, 30, 12);
    let (_, h3, _) = run_fresh(&dir.path("c.db"), &other);
    assert_ne!(h1, h3, "a different seed gave the same rows");

    // Every evaluation of the campaign is stored and exported.
    let store = Store::open(dir.path("a.db"), Durability::Normal).unwrap();
    let n = store.evaluation_count(1).unwrap();
    let expected = campaign::expected_evaluations(&cfg);
    assert!(
        n > 60 + 2 * 30 && n <= expected,
        "{n} evaluations, at most {expected} expected"
    );
    let mut csv = Vec::new();
    store.export_csv(1, &mut csv).unwrap();
    assert_eq!(
        String::from_utf8(csv).unwrap().lines().count() as u64,
        n + 1
    );
}

#[test]
fn stop_request_then_resume_matches_an_uninterrupted_run() {
    let dir = TempDir::new("stop");
    let cfg = small_gmfm(3, 60, 30, 5);
    let (_, reference, ref_summary) = run_fresh(&dir.path("ref.db"), &cfg);

    let mut store = Store::open(dir.path("s.db"), Durability::Normal).unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let opts = RunOptions::default();
    let stop = opts.stop.clone();
    let mut seen = 0;
    let end = campaign::run(&mut store, id, &opts, &mut |e| {
        if let campaign::EventKind::Evaluation { .. } = e.kind {
            seen += 1;
            if seen == 70 {
                stop.store(true, std::sync::atomic::Ordering::SeqCst);
            }
        }
    })
    .unwrap();
    assert_eq!(end, RunEnd::Stopped);
    let committed = store.evaluation_count(id).unwrap();
    assert!(committed >= 70 && committed < campaign::expected_evaluations(&cfg));
    // The same config with another thread count finds the stopped campaign, and resuming it on
    // one thread changes nothing.
    let mut other_threads = cfg.clone();
    other_threads.parallelism = 1;
    assert_eq!(
        campaign::find_unfinished(&store, &other_threads).unwrap(),
        Some(id)
    );
    let one_thread = RunOptions {
        parallelism: Some(1),
        ..RunOptions::default()
    };
    let RunEnd::Finished(s) = campaign::run(&mut store, id, &one_thread, &mut |_| {}).unwrap()
    else {
        panic!("resume did not finish");
    };
    assert_eq!(store.content_hash(id).unwrap(), reference);
    assert_eq!(s.best.lisp, ref_summary.best.lisp);
    assert_eq!(s.best.j.to_bits(), ref_summary.best.j.to_bits());
    // Finished campaigns are not resumed.
    assert_eq!(campaign::find_unfinished(&store, &cfg).unwrap(), None);
}

#[test]
fn sigkill_mid_generation_then_restart_ends_like_an_uninterrupted_run() {
    let dir = TempDir::new("crash");
    let cfg = small_gmfm(4, 100, 80, 3);
    let cfg_path = dir.path("cfg.json");
    std::fs::write(&cfg_path, serde_json::to_string(&cfg).unwrap()).unwrap();
    let run_cmd = |db: &Path| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_mlc"));
        c.arg("run")
            .arg("--config")
            .arg(&cfg_path)
            .arg("--db")
            .arg(db)
            .arg("--json")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    };

    let uninterrupted = run_cmd(&dir.path("ref.db")).output().unwrap();
    assert!(uninterrupted.status.success(), "{uninterrupted:?}");
    let ref_json: serde_json::Value = serde_json::from_slice(&uninterrupted.stdout).unwrap();

    // Kill the child once it is inside generation 2 (past the 100 + re-evaluations of gen 1).
    let db = dir.path("crash.db");
    let mut child = run_cmd(&db).spawn().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut killed_at = None;
    while Instant::now() < deadline {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the campaign ended ({status}) before it could be killed");
        }
        if let Ok(store) = Store::open(&db, Durability::Normal)
            && let Ok(n) = store.evaluation_count(1)
            && n >= 140
        {
            killed_at = Some(n);
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let killed_at = killed_at.expect("the campaign never reached generation 2");
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(!status.success(), "the child was not killed: {status}");
    {
        let store = Store::open(&db, Durability::Normal).unwrap();
        let n = store.evaluation_count(1).unwrap();
        assert!(n >= killed_at && n < campaign::expected_evaluations(&cfg));
        assert_eq!(
            store.campaign(1).unwrap().unwrap().status,
            mlc::store::CampaignStatus::Running,
            "a killed run leaves its campaign marked running"
        );
    }

    // The same command again resumes the interrupted campaign.
    let resumed = run_cmd(&db).output().unwrap();
    assert!(resumed.status.success(), "{resumed:?}");
    let json: serde_json::Value = serde_json::from_slice(&resumed.stdout).unwrap();
    assert_eq!(
        json["campaign_id"], 1,
        "a second campaign was created instead of resuming"
    );
    assert_eq!(json["best"], ref_json["best"]);
    assert_eq!(json["open_loop"], ref_json["open_loop"]);
    let a = Store::open(dir.path("ref.db"), Durability::Normal).unwrap();
    let b = Store::open(&db, Durability::Normal).unwrap();
    assert_eq!(a.content_hash(1).unwrap(), b.content_hash(1).unwrap());
}

#[test]
fn mean_field_campaign_beats_the_unforced_flow_by_far() {
    let dir = TempDir::new("gmfm");
    let cfg = presets::get("gmfm").unwrap();
    let (id, _, s) = run_fresh(&dir.path("g.db"), &cfg);
    let store = Store::open(dir.path("g.db"), Durability::Normal).unwrap();
    let g1 = store.generation(id, 1).unwrap().unwrap();
    // b = 0 is the unforced reference: J = 0.100 (docs/plant.md, section 4.1).
    assert!(
        (g1.unforced.j - 0.100).abs() < 0.002,
        "unforced J {}",
        g1.unforced.j
    );
    eprintln!(
        "mean-field campaign: best J = {:.5} (mean {:.5} over {} evaluations), law {} = {}",
        s.best.j, s.best.j_mean, s.best.evaluations, s.best.lisp, s.best.infix
    );
    assert!(
        s.best.j < 0.01,
        "best J {} is not well below 0.100",
        s.best.j
    );
    // The best's J never gets worse from one generation to the next (elitism, a noiseless
    // plant; the cumulative mean of equal costs may move in the last bit).
    let gens = store.generations(id).unwrap();
    assert_eq!(gens.len(), cfg.gp.generations);
    for w in gens.windows(2) {
        assert!(
            w[1].best_j <= w[0].best_j * (1.0 + 1e-12),
            "best J went from {} to {}",
            w[0].best_j,
            w[1].best_j
        );
    }
    // Traces of the reference and of every generation's best are stored.
    assert!(
        store
            .trace(id, 1, mlc::store::TraceRole::Unforced)
            .unwrap()
            .is_some()
    );
    for g in 1..=cfg.gp.generations as u32 {
        let t = store
            .trace(id, g, mlc::store::TraceRole::Best)
            .unwrap()
            .unwrap();
        assert_eq!(t.channels[0], "b");
        assert!(t.n_samples > 0);
    }
}

#[test]
fn small_mixing_layer_campaign_stores_map_references_and_traces_and_resumes_exactly() {
    let dir = TempDir::new("ml");
    let cfg = presets::get("maxw-ls-200-small").unwrap();
    let (id, reference, s) = run_fresh(&dir.path("ref.db"), &cfg);
    let store = Store::open(dir.path("ref.db"), Durability::Normal).unwrap();

    let map = store.open_loop_map(id).unwrap();
    assert_eq!(
        map.len(),
        8,
        "the preset's coarse map has 8 frequencies at dc 50 %"
    );
    assert!(
        map.iter()
            .all(|p| p.dc == 0.5 && p.j_w.is_finite() && p.c_mu > 0.0)
    );
    let best_point = map.iter().max_by(|a, b| a.j_w.total_cmp(&b.j_w)).unwrap();
    let o = s.open_loop.as_ref().expect("an open-loop reference");
    assert_eq!((o.f, o.dc), (best_point.f, best_point.dc));

    let gens = store.generations(id).unwrap();
    assert_eq!(gens.len(), 3);
    for g in &gens {
        // The unforced flow normalised by itself.
        assert_eq!(g.unforced.j, 1.0);
        assert!(g.unforced.k > 0.0 && g.unforced.w > 0.0);
        // Each generation re-measures with its own seed.
        let ol = g.open_loop.unwrap();
        assert!(ol.measured.j.is_finite() && ol.measured.j > 0.0);
    }
    assert_ne!(gens[0].unforced.seed, gens[1].unforced.seed);
    for role in [
        mlc::store::TraceRole::Unforced,
        mlc::store::TraceRole::OpenLoop,
        mlc::store::TraceRole::Best,
    ] {
        let t = store.trace(id, 1, role).unwrap().unwrap();
        assert_eq!(t.channels.len(), 22, "{role:?}: the command and 21 probes");
        assert_eq!(t.n_samples, 1000, "{role:?}: the last second at 1 kHz");
    }
    assert!(s.c_mu.is_finite() && s.c_mu >= 0.0);
    assert!(s.best.j.is_finite() && s.best.j > 0.0);

    // Stop in generation 2, resume: the noisy plant's rows are reproduced exactly.
    let mut store = Store::open(dir.path("s.db"), Durability::Normal).unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let opts = RunOptions::default();
    let stop = opts.stop.clone();
    let end = campaign::run(&mut store, id, &opts, &mut |e| {
        if let campaign::EventKind::Evaluation { generation: 2, .. } = e.kind {
            stop.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    })
    .unwrap();
    assert_eq!(end, RunEnd::Stopped);
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    assert!(matches!(end, RunEnd::Finished(_)));
    assert_eq!(store.content_hash(id).unwrap(), reference);
}

#[test]
fn resume_between_the_last_commit_and_the_generation_row_completes_it_identically() {
    // A kill can land after a generation's last evaluation is committed but before the
    // generation is marked complete (best, statistics, trace). Recreate that state by hand.
    let dir = TempDir::new("window");
    let cfg = small_gmfm(2, 40, 20, 21);
    let db = dir.path("w.db");
    let (id, reference, summary) = run_fresh(&db, &cfg);
    {
        let conn = rusqlite::Connection::open(&db).unwrap();
        conn.execute_batch(
            "UPDATE generations SET complete = 0, best_individual_id = NULL, best_j = NULL, \
             statistics_json = NULL WHERE generation = 2; \
             DELETE FROM traces WHERE generation = 2; \
             UPDATE campaigns SET status = 'running';",
        )
        .unwrap();
    }
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    assert_ne!(store.content_hash(id).unwrap(), reference);
    let before = store.evaluation_count(id).unwrap();
    let RunEnd::Finished(s) =
        campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap()
    else {
        panic!("resume did not finish");
    };
    assert_eq!(
        store.evaluation_count(id).unwrap(),
        before,
        "nothing is re-evaluated"
    );
    assert_eq!(store.content_hash(id).unwrap(), reference);
    assert_eq!(s.best.lisp, summary.best.lisp);
}
