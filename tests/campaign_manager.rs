//! The campaign manager as the server drives it: a queue with one campaign at a time, stop at
//! an evaluation boundary and resume to the same stored rows as an uninterrupted run, a queued
//! campaign stopped before its turn, delete refused while busy, a shutdown that leaves its
//! campaigns to the next start, and a failing campaign that says so. Tiny mean-field campaigns
//! (an evaluation is 5000 RK4 steps), so each test runs in a second or two.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, mpsc};
use std::time::Duration;

use mlc::campaign::{
    self, CampaignConfig, CampaignError, EndReason, Event, EventKind, Manager, ManagerOptions,
    RunState, presets,
};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{CampaignStatus, Durability, NewCampaign, Store};

mod common;
use common::TempDir;

const WAIT: Option<Duration> = Some(Duration::from_secs(120));

fn small_gmfm(seed: u64) -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.gp.generations = 3;
    c.gp.population = PopulationSizes::FirstRest(FirstRest {
        first: 60,
        rest: 30,
    });
    c.seed = seed;
    c
}

/// Every event the manager delivered, in order.
#[derive(Clone, Default)]
struct Recorder(Arc<Mutex<Vec<Event>>>);

impl Recorder {
    fn events(&self, id: i64) -> Vec<EventKind> {
        let v = self.0.lock().unwrap();
        v.iter()
            .filter(|e| e.campaign_id == id)
            .map(|e| e.kind.clone())
            .collect()
    }
    /// Index in the whole sequence of the first event of `id` matching `f`.
    fn index(&self, id: i64, f: impl Fn(&EventKind) -> bool) -> Option<usize> {
        let v = self.0.lock().unwrap();
        v.iter().position(|e| e.campaign_id == id && f(&e.kind))
    }
}

/// A manager whose sink records every event and calls `hook` with the manager and the number
/// of fresh evaluations seen so far — on the campaign's thread, as the server's sink runs.
type Hook = Box<dyn Fn(&Manager, &Event, u64) + Send + Sync>;

fn manager(db: &PathBuf, hook: Option<Hook>) -> (Manager, Recorder) {
    let rec = Recorder::default();
    let me: Arc<OnceLock<Manager>> = Arc::new(OnceLock::new());
    let seen = AtomicU64::new(0);
    let (r, m2) = (rec.clone(), me.clone());
    let sink: campaign::EventSink = Arc::new(move |e: &Event| {
        r.0.lock().unwrap().push(e.clone());
        if let EventKind::Evaluation {
            replayed: false, ..
        } = e.kind
        {
            seen.fetch_add(1, Ordering::SeqCst);
        }
        if let (Some(h), Some(m)) = (&hook, m2.get()) {
            h(m, e, seen.load(Ordering::SeqCst));
        }
    });
    let m = Manager::new(ManagerOptions::new(db), sink).unwrap();
    let _ = me.set(m.clone());
    (m, rec)
}

fn status(db: &PathBuf, id: i64) -> CampaignStatus {
    Store::open(db, Durability::Normal)
        .unwrap()
        .campaign(id)
        .unwrap()
        .unwrap()
        .status
}

fn hash(db: &PathBuf, id: i64) -> u64 {
    Store::open(db, Durability::Normal)
        .unwrap()
        .content_hash(id)
        .unwrap()
}

fn evaluations(db: &PathBuf, id: i64) -> u64 {
    Store::open(db, Durability::Normal)
        .unwrap()
        .evaluation_count(id)
        .unwrap()
}

#[test]
fn one_at_a_time_the_second_waits_for_the_first() {
    let dir = TempDir::new("queue");
    let (m, rec) = manager(&dir.path("m.db"), None);
    let a = m.submit(small_gmfm(1)).unwrap();
    let b = m.submit(small_gmfm(2)).unwrap();
    assert_eq!(m.state(a), RunState::Running);
    assert_eq!(m.state(b), RunState::Queued { position: 0 });
    assert_eq!(
        m.active(),
        vec![
            (a, RunState::Running),
            (b, RunState::Queued { position: 0 })
        ]
    );
    assert_eq!(status(&dir.path("m.db"), b), CampaignStatus::Created);
    assert!(m.progress(b).is_none());
    // Busy campaigns are neither deleted nor resumed twice.
    assert!(matches!(m.delete(a), Err(CampaignError::Conflict(_))));
    assert!(matches!(m.delete(b), Err(CampaignError::Conflict(_))));
    assert!(matches!(m.resume(a), Err(CampaignError::Conflict(_))));
    assert!(matches!(m.resume(b), Err(CampaignError::Conflict(_))));
    assert!(m.wait(b, WAIT));
    assert_eq!(m.state(a), RunState::Idle);
    assert_eq!(m.state(b), RunState::Idle);
    for id in [a, b] {
        assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Finished);
        let ev = rec.events(id);
        assert!(matches!(
            ev[0],
            EventKind::Started {
                resumed: false,
                committed: 0,
                ..
            }
        ));
        assert_eq!(
            ev.last(),
            Some(&EventKind::Ended {
                reason: EndReason::Finished
            })
        );
        let gens = ev
            .iter()
            .filter(|e| matches!(e, EventKind::Generation { .. }))
            .count();
        assert_eq!(gens, 3);
        let n = ev
            .iter()
            .filter(|e| matches!(e, EventKind::Evaluation { .. }))
            .count() as u64;
        assert_eq!(n, evaluations(&dir.path("m.db"), id));
    }
    // b started only after a had ended.
    let a_end = rec.index(a, EventKind::is_last).unwrap();
    let b_start = rec
        .index(b, |e| matches!(e, EventKind::Started { .. }))
        .unwrap();
    assert!(
        a_end < b_start,
        "b started at {b_start}, before a ended at {a_end}"
    );
    // Finished: resume is a no-op, delete works, then the id is unknown.
    m.resume(a).unwrap();
    assert_eq!(m.state(a), RunState::Idle);
    m.delete(a).unwrap();
    assert!(matches!(m.delete(a), Err(CampaignError::NoCampaign(x)) if x == a));
    assert!(matches!(m.stop(a), Err(CampaignError::NoCampaign(_))));
    assert!(matches!(m.resume(a), Err(CampaignError::NoCampaign(_))));
    assert!(
        !m.stop(b).unwrap(),
        "stopping an idle campaign is not a stop"
    );
    assert!(m.shutdown(Duration::from_secs(5)));
}

#[test]
fn stop_mid_generation_then_resume_ends_like_an_uninterrupted_run() {
    let dir = TempDir::new("stop");
    let progress = Arc::new(Mutex::new(None));
    let p2 = progress.clone();
    // Stop at the 5th evaluation of generation 2.
    let in_gen2 = AtomicU64::new(0);
    let at = Arc::new(AtomicU64::new(0));
    let at2 = at.clone();
    let hook: Hook = Box::new(move |m, e, seen| {
        if let EventKind::Evaluation { generation: 2, .. } = e.kind
            && in_gen2.fetch_add(1, Ordering::SeqCst) + 1 == 5
        {
            at2.store(seen, Ordering::SeqCst);
            *p2.lock().unwrap() = m.progress(e.campaign_id);
            assert!(m.stop(e.campaign_id).unwrap());
        }
    });
    let (m, rec) = manager(&dir.path("m.db"), Some(hook));
    let id = m.submit(small_gmfm(5)).unwrap();
    assert!(m.wait(id, WAIT));
    assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Stopped);
    let committed = evaluations(&dir.path("m.db"), id);
    let expected = campaign::expected_evaluations(&small_gmfm(5));
    let at = at.load(Ordering::SeqCst);
    assert!(
        (at..expected).contains(&committed),
        "{committed} committed of {expected}, stopped at {at}"
    );
    assert_eq!(
        rec.events(id).last(),
        Some(&EventKind::Ended {
            reason: EndReason::Stopped
        })
    );
    // What the progress said at that evaluation.
    let p = progress
        .lock()
        .unwrap()
        .clone()
        .expect("no progress while running");
    assert_eq!(p.campaign_id, id);
    assert_eq!(p.evaluations, at);
    assert_eq!(p.expected, expected);
    assert_eq!((p.generation, p.generations, p.completed), (2, 3, 1));
    assert!(p.rate.is_some_and(|r| r > 0.0) && p.eta_s.is_some_and(|t| t > 0.0));
    assert!(p.best_j.is_some());
    assert!(m.progress(id).is_none());

    m.resume(id).unwrap();
    assert!(m.wait(id, WAIT));
    assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Finished);
    let resumed = rec.events(id);
    let started = resumed
        .iter()
        .rfind(|e| matches!(e, EventKind::Started { .. }))
        .unwrap();
    assert!(
        matches!(started, EventKind::Started { resumed: true, committed: c, .. } if *c == committed)
    );
    // The same config run without a stop, in the same database: the same rows.
    let (m2, _) = manager(&dir.path("m.db"), None);
    let reference = m2.submit(small_gmfm(5)).unwrap();
    assert!(m2.wait(reference, WAIT));
    assert_eq!(
        hash(&dir.path("m.db"), id),
        hash(&dir.path("m.db"), reference)
    );
}

#[test]
fn a_queued_campaign_stopped_before_its_turn_never_runs() {
    let dir = TempDir::new("queued-stop");
    let (m, rec) = manager(&dir.path("m.db"), None);
    let a = m.submit(small_gmfm(1)).unwrap();
    let b = m.submit(small_gmfm(2)).unwrap();
    assert!(m.stop(b).unwrap());
    assert_eq!(m.state(b), RunState::Idle);
    assert_eq!(status(&dir.path("m.db"), b), CampaignStatus::Stopped);
    assert_eq!(
        rec.events(b),
        vec![EventKind::Ended {
            reason: EndReason::Stopped
        }]
    );
    assert!(m.wait(a, WAIT));
    assert_eq!(status(&dir.path("m.db"), b), CampaignStatus::Stopped);
    assert_eq!(evaluations(&dir.path("m.db"), b), 0);
    // It can be deleted now, and was never started.
    m.delete(b).unwrap();
    assert_eq!(rec.events(b).len(), 1);
}

#[test]
fn shutdown_leaves_campaigns_running_for_the_next_start() {
    let dir = TempDir::new("shutdown");
    let (tx, rx) = mpsc::channel::<()>();
    let tx = Mutex::new(tx);
    let hook: Hook = Box::new(move |_, e, seen| {
        if seen != 40 || !matches!(e.kind, EventKind::Evaluation { .. }) {
            return;
        }
        let _ = tx.lock().unwrap().send(());
        // Hold the campaign here (a sink must not block; this one does on purpose) so the
        // shutdown lands mid-campaign.
        std::thread::sleep(Duration::from_millis(300));
    });
    let (m, rec) = manager(&dir.path("m.db"), Some(hook));
    let a = m.submit(small_gmfm(7)).unwrap();
    let b = m.submit(small_gmfm(8)).unwrap();
    rx.recv_timeout(Duration::from_secs(60)).unwrap();
    assert!(
        m.shutdown(Duration::from_secs(30)),
        "the campaign did not stop in time"
    );
    assert_eq!(m.state(a), RunState::Idle);
    assert_eq!(m.state(b), RunState::Idle);
    assert!(matches!(
        m.submit(small_gmfm(9)),
        Err(CampaignError::Conflict(_))
    ));
    let db = dir.path("m.db");
    // a stopped mid-run keeps status running (b never started: still created).
    assert_eq!(status(&db, a), CampaignStatus::Running);
    assert_eq!(status(&db, b), CampaignStatus::Created);
    let committed = evaluations(&db, a);
    assert!(committed >= 40 && committed < campaign::expected_evaluations(&small_gmfm(7)));
    assert_eq!(
        rec.events(a).last(),
        Some(&EventKind::Ended {
            reason: EndReason::Stopped
        })
    );
    drop(m);

    // The next start takes both up again, oldest first, and a ends as if never interrupted.
    let (m, rec) = manager(&db, None);
    assert_eq!(m.resume_interrupted().unwrap(), vec![a, b]);
    assert_eq!(m.state(b), RunState::Queued { position: 0 });
    assert!(m.wait(b, WAIT));
    assert_eq!(status(&db, a), CampaignStatus::Finished);
    assert_eq!(status(&db, b), CampaignStatus::Finished);
    assert!(matches!(
        rec.events(a)[0],
        EventKind::Started { resumed: true, committed: c, .. } if c == committed
    ));
    assert!(m.resume_interrupted().unwrap().is_empty());
    let reference = m.submit(small_gmfm(7)).unwrap();
    assert!(m.wait(reference, WAIT));
    assert_eq!(hash(&db, a), hash(&db, reference));
}

#[test]
fn a_failing_campaign_emits_failed_and_is_marked_failed() {
    let dir = TempDir::new("failed");
    let db = dir.path("m.db");
    let (m, rec) = manager(&db, None);
    // A stored config that no longer parses (written by a newer mlc, or damaged).
    let id = Store::open(&db, Durability::Normal)
        .unwrap()
        .create_campaign(&NewCampaign {
            name: "broken",
            config_json: "{\"gp\": {\"generations\": \"many\"}}",
            seed: 1,
            code_version: campaign::CODE_VERSION,
        })
        .unwrap();
    assert_eq!(m.resume_interrupted().unwrap(), vec![id]);
    assert!(m.wait(id, WAIT));
    let ev = rec.events(id);
    assert_eq!(ev.len(), 1, "{ev:?}");
    let EventKind::Failed { error } = &ev[0] else {
        panic!("not a failure: {ev:?}");
    };
    assert!(error.contains("does not parse"), "{error}");
    let row = Store::open(&db, Durability::Normal)
        .unwrap()
        .campaign(id)
        .unwrap()
        .unwrap();
    assert_eq!(row.status, CampaignStatus::Failed);
    assert_eq!(row.message.as_deref(), Some(error.as_str()));
    // A failed campaign may be resumed (it fails again here) and deleted.
    m.resume(id).unwrap();
    assert!(m.wait(id, WAIT));
    assert_eq!(status(&db, id), CampaignStatus::Failed);
    m.delete(id).unwrap();
    // Submit validates first: nothing is stored for an invalid config.
    let mut bad = small_gmfm(1);
    bad.gp.generations = 0;
    assert!(matches!(m.submit(bad), Err(CampaignError::Config(_))));
    assert!(
        Store::open(&db, Durability::Normal)
            .unwrap()
            .campaigns()
            .unwrap()
            .is_empty()
    );
}

#[test]
fn a_panicking_sink_does_not_stop_the_campaign() {
    let dir = TempDir::new("panic");
    let sink: campaign::EventSink = Arc::new(|e: &Event| {
        if let EventKind::Evaluation { slot: 3, .. } = e.kind {
            panic!("a buggy sink");
        }
    });
    let m = Manager::new(ManagerOptions::new(dir.path("m.db")), sink).unwrap();
    let id = m.submit(small_gmfm(3)).unwrap();
    assert!(m.wait(id, WAIT));
    assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Finished);
}

#[test]
fn two_slots_run_two_campaigns_at_once_and_the_third_waits() {
    let dir = TempDir::new("two");
    let rec = Recorder::default();
    let r = rec.clone();
    let sink: campaign::EventSink = Arc::new(move |e: &Event| r.0.lock().unwrap().push(e.clone()));
    let opts = ManagerOptions {
        concurrent: 2,
        parallelism: Some(1),
        ..ManagerOptions::new(dir.path("m.db"))
    };
    let m = Manager::new(opts, sink).unwrap();
    let ids: Vec<i64> = (1..=3).map(|s| m.submit(small_gmfm(s)).unwrap()).collect();
    assert_eq!(m.state(ids[0]), RunState::Running);
    assert_eq!(m.state(ids[1]), RunState::Running);
    assert_eq!(m.state(ids[2]), RunState::Queued { position: 0 });
    for &id in &ids {
        assert!(m.wait(id, WAIT));
        assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Finished);
    }
    // The third started only once one of the first two had ended.
    let third = rec
        .index(ids[2], |e| matches!(e, EventKind::Started { .. }))
        .unwrap();
    let first_end = ids[..2]
        .iter()
        .map(|&id| rec.index(id, EventKind::is_last).unwrap())
        .min()
        .unwrap();
    assert!(first_end < third);
    // Running beside another changed nothing: the first gives the rows of a run alone.
    let alone = m.submit(small_gmfm(1)).unwrap();
    assert!(m.wait(alone, WAIT));
    assert_eq!(
        hash(&dir.path("m.db"), ids[0]),
        hash(&dir.path("m.db"), alone)
    );
    // Deleting one while the others are idle works and leaves the rest alone.
    m.delete(ids[1]).unwrap();
    assert_eq!(status(&dir.path("m.db"), ids[0]), CampaignStatus::Finished);
    assert!(m.shutdown(Duration::from_secs(5)));
}

#[test]
fn a_rig_that_does_not_answer_fails_its_campaign_with_the_reason() {
    let dir = TempDir::new("rig");
    // A bound UDP socket that never answers: every RESET times out.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = silent.local_addr().unwrap();
    let mut cfg: CampaignConfig = serde_json::from_value(serde_json::json!({
        "plant": "rig",
        "rig": {"addr": addr.to_string(), "timeout_ms": 50, "handshake_timeout_ms": 100},
        "goal": "max_w",
        "t": 0.5,
        "settle": 0.5,
        "references": {"open_loop": "none"},
        "parallelism": 1,
        "trace_seconds": 0.2,
        "seed": 5
    }))
    .unwrap();
    cfg.gp.generations = 1;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 6, rest: 4 });
    cfg.gp.tournament_size = 3;
    let (m, rec) = manager(&dir.path("m.db"), None);
    let id = m.submit(cfg).unwrap();
    assert!(m.wait(id, WAIT));
    let ev = rec.events(id);
    let Some(EventKind::Failed { error }) = ev.last() else {
        panic!("no failure: {ev:?}");
    };
    assert!(error.contains(&addr.to_string()), "{error}");
    assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Failed);
    assert_eq!(ev.iter().filter(|e| e.is_last()).count(), 1, "{ev:?}");
}

#[test]
fn a_user_stop_under_way_at_shutdown_stays_a_stop() {
    let dir = TempDir::new("stop-then-shutdown");
    let (tx, rx) = mpsc::channel::<()>();
    let tx = Mutex::new(tx);
    let hook: Hook = Box::new(move |m, e, seen| {
        if seen != 20 || !matches!(e.kind, EventKind::Evaluation { .. }) {
            return;
        }
        assert!(m.stop(e.campaign_id).unwrap());
        let _ = tx.lock().unwrap().send(());
        // Keep the campaign inside its stop while the shutdown comes.
        std::thread::sleep(Duration::from_millis(300));
    });
    let (m, _) = manager(&dir.path("m.db"), Some(hook));
    let id = m.submit(small_gmfm(4)).unwrap();
    rx.recv_timeout(Duration::from_secs(60)).unwrap();
    assert!(m.shutdown(Duration::from_secs(30)));
    assert_eq!(status(&dir.path("m.db"), id), CampaignStatus::Stopped);
    let (m, _) = manager(&dir.path("m.db"), None);
    assert!(m.resume_interrupted().unwrap().is_empty());
}
