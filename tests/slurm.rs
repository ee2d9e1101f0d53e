//! The Slurm evaluator on a real cluster (`.ci/slurm-up` makes a one-node one on localhost): a
//! small mean-field campaign runs through job arrays, one array task is cancelled with `scancel`
//! while it runs, the campaign resubmits its requests, and the campaign ends with the same
//! results (`Store::results_hash`: every row but the config) as the same campaign in process.
//!
//! Without Slurm (`sinfo` does not answer) it fails when `CI=true` (a CI without the cluster would
//! be green for nothing) and otherwise says loudly that it did not run.

use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use mlc::campaign::event::EvaluationState;
use mlc::campaign::{
    self, CampaignConfig, EvaluatorConfig, EventKind, RunEnd, RunOptions, SlurmSettings, presets,
};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{Durability, Store};

mod common;
use common::TempDir;

/// True when a Slurm controller answers; false (after saying so) when it does not and this is
/// not CI; a failure under `CI=true`.
fn slurm_or_skip() -> bool {
    let answer = Command::new("sinfo").args(["-h", "-o", "%T"]).output();
    let ok = answer
        .as_ref()
        .is_ok_and(|o| o.status.success() && !o.stdout.is_empty());
    if ok {
        return true;
    }
    let why = match &answer {
        Err(e) => format!("sinfo could not be started: {e}"),
        Ok(o) => format!(
            "sinfo answered {:?} / {:?}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
    };
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("CI=true but no Slurm cluster answers ({why}); .ci/slurm-up starts one (as root)");
    }
    eprintln!(
        "\n*** tests/slurm.rs DID NOT RUN: no Slurm cluster ({why}); run .ci/slurm-up as root ***\n"
    );
    false
}

fn small_gmfm() -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.name = "slurm test".into();
    c.gp.generations = 2;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first: 12, rest: 8 });
    c.seed = 7;
    c
}

fn run(db: &Path, cfg: &CampaignConfig, on_event: &mut dyn FnMut(&EventKind)) -> (i64, u64) {
    let mut store = Store::open(db, Durability::Normal).unwrap();
    let id = campaign::create(&store, cfg).unwrap();
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |e| {
        on_event(&e.kind)
    })
    .unwrap();
    assert!(matches!(end, RunEnd::Finished(_)), "{end:?}");
    (id, store.results_hash(id).unwrap())
}

#[test]
fn a_campaign_through_job_arrays_resubmits_a_cancelled_task_and_matches_in_process() {
    if !slurm_or_skip() {
        return;
    }
    let dir = TempDir::new("campaign");
    let cfg = small_gmfm();
    let (_, in_process) = run(&dir.path("in-process.db"), &cfg, &mut |_| {});

    // The nodes run `mlc worker` through this wrapper: the first array task 1 it sees sleeps, so
    // it is surely running when the test cancels it (every other task starts at once).
    let work = dir.path("work");
    std::fs::create_dir_all(&work).unwrap();
    let wrapper = dir.path("mlc-wrapper.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nif [ \"$SLURM_ARRAY_TASK_ID\" = 1 ] && mkdir {marker} 2>/dev/null; then sleep 60; fi\nexec {mlc} \"$@\"\n",
            marker = dir.path("slept").display(),
            mlc = env!("CARGO_BIN_EXE_mlc"),
        ),
    )
    .unwrap();
    Command::new("chmod")
        .arg("+x")
        .arg(&wrapper)
        .status()
        .unwrap();
    let mut slurm = cfg.clone();
    slurm.evaluator = EvaluatorConfig::Slurm(SlurmSettings {
        work_dir: work.display().to_string(),
        chunk: 3,
        poll_ms: 200,
        time_limit: Some("5".into()),
        mlc: Some(wrapper.display().to_string()),
        ..SlurmSettings::default()
    });
    let cancelled: Arc<Mutex<Option<String>>> = Arc::default();
    let lost = Arc::new(Mutex::new(Vec::<String>::new()));
    let retried = AtomicBool::new(false);
    let running_on = Arc::new(Mutex::new(Vec::<String>::new()));
    let (_, through_slurm) = run(&dir.path("slurm.db"), &slurm, &mut |k| {
        let EventKind::EvaluationState { attempt, state, .. } = k else {
            return;
        };
        if *attempt > 1 {
            retried.store(true, Ordering::SeqCst);
        }
        match state {
            EvaluationState::Running { job, node } => {
                running_on.lock().unwrap().push(node.clone());
                let mut c = cancelled.lock().unwrap();
                if c.is_none() && job.ends_with("_1") && *attempt == 1 {
                    let st = Command::new("scancel").arg(job).status().unwrap();
                    assert!(st.success(), "scancel {job}");
                    *c = Some(job.clone());
                }
            }
            EvaluationState::Lost { reason, .. } => lost.lock().unwrap().push(reason.clone()),
            EvaluationState::Queued { .. } => {}
        }
    });
    let cancelled = cancelled.lock().unwrap().clone();
    let job = cancelled.expect("no array task 1 was seen running, so none was cancelled");
    let lost = lost.lock().unwrap().clone();
    assert!(
        !lost.is_empty() && lost.iter().all(|r| r.contains(&job)),
        "the cancelled task's requests were not reported lost: {lost:?}"
    );
    assert!(
        lost.iter()
            .any(|r| r.contains("CANCELLED") || r.contains("no record")),
        "{lost:?}"
    );
    assert!(
        retried.load(Ordering::SeqCst),
        "the lost requests were not resubmitted"
    );
    let nodes = running_on.lock().unwrap().clone();
    assert!(
        !nodes.is_empty() && nodes.iter().all(|n| !n.is_empty()),
        "running tasks without their node: {nodes:?}"
    );
    assert_eq!(
        through_slurm, in_process,
        "the campaign through Slurm differs from the in-process one"
    );
    // Nothing of the campaign is left in the queue.
    let q = Command::new("squeue")
        .args(["-h", "-o", "%j %T"])
        .output()
        .unwrap();
    let prefix = format!("mlc-s{}-", slurm.seed);
    let left: Vec<String> = String::from_utf8_lossy(&q.stdout)
        .lines()
        .filter(|l| l.starts_with(&prefix))
        .map(str::to_string)
        .collect();
    assert!(left.is_empty(), "jobs left behind: {left:?}");
}
