//! A campaign against a rig over UDP: `RigServer` serves the simulated mixing layer on
//! 127.0.0.1 in lockstep (no wall-clock pacing, so the test is quick), and the campaign runs
//! `plant: "rig"` against it — one evaluation at a time, references measured on the rig every
//! generation, a rig stall recorded as a bad value, a rig that goes away stopping the campaign
//! with a clear error (and what it measured kept).

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use mlc::campaign::{self, CampaignConfig, CampaignError, EventKind, RunEnd, RunOptions};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::plant::{ActuatorKind, Plant, PlantFault};
use mlc::rt::{RigServer, RigServerConfig, RigServerStats};
use mlc::sim::mixing_layer::{Flow, MixingLayer, MlConfig, X200};
use mlc::store::{CampaignStatus, Store};

/// The simulated mixing layer; on the episode started by reset number `stall_reset` (1-based)
/// it stalls once for 500 ms at step 300, as a rig whose acquisition hangs.
struct Stalling {
    inner: MixingLayer,
    stall_reset: Option<u64>,
    resets: u64,
    steps: u64,
}

impl Plant for Stalling {
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    fn n_actuators(&self) -> usize {
        self.inner.n_actuators()
    }
    fn actuator_kind(&self) -> ActuatorKind {
        self.inner.actuator_kind()
    }
    fn safe_command(&self, out: &mut [f64]) {
        self.inner.safe_command(out)
    }
    fn n_sensors(&self) -> usize {
        self.inner.n_sensors()
    }
    fn feedback_sensors(&self) -> &[usize] {
        self.inner.feedback_sensors()
    }
    fn cost_probes(&self) -> &[usize] {
        self.inner.cost_probes()
    }
    fn reset(&mut self, seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.resets += 1;
        self.steps = 0;
        self.inner.reset(seed, sensors)
    }
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.steps += 1;
        if self.stall_reset == Some(self.resets) && self.steps == 300 {
            std::thread::sleep(Duration::from_millis(500));
        }
        self.inner.step(actuation, sensors)
    }
}

struct Rig {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<RigServerStats>>,
}

impl Rig {
    fn start(stall_reset: Option<u64>) -> Rig {
        Rig::start_at("127.0.0.1:0".parse().unwrap(), stall_reset)
    }

    fn start_at(listen: SocketAddr, stall_reset: Option<u64>) -> Rig {
        let plant = Stalling {
            inner: MixingLayer::new(MlConfig::new(Flow::ls(), X200)).unwrap(),
            stall_reset,
            resets: 0,
            steps: 0,
        };
        let cfg = RigServerConfig {
            lockstep: true,
            spin_ns: 0,
            // host stalls of tens of ms happen on this shared VM; not what this test checks
            watchdog_periods: 500,
            ..Default::default()
        };
        let mut server = RigServer::bind(listen, Box::new(plant), cfg).unwrap();
        let addr = server.local_addr().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = Some(std::thread::spawn(move || server.serve(&s)));
        Rig { addr, stop, thread }
    }

    /// Stop serving and close the socket.
    fn stop(&mut self) -> Option<RigServerStats> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().map(|t| t.join().unwrap())
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop();
    }
}

/// 2 generations of 6 then 4, T = 0.5 s, settle 0.5 s, the open-loop reference given.
fn config(addr: SocketAddr) -> CampaignConfig {
    let mut c: CampaignConfig = serde_json::from_value(serde_json::json!({
        "name": "rig test",
        "plant": "rig",
        "rig": {"addr": addr.to_string(), "timeout_ms": 200, "handshake_timeout_ms": 400},
        "goal": "max_w",
        "t": 0.5,
        "settle": 0.5,
        "references": {"open_loop": {"given": {"f": 40.0, "dc": 0.5}}},
        "parallelism": 1,
        "trace_seconds": 0.2,
        // The rig path's episode and evaluation counts below are the GP run's own; the final
        // statistics (tests/final_statistics.rs) would add re-evaluations of the best.
        "final_statistics": {"candidates": 0},
        "seed": 5
    }))
    .unwrap();
    c.gp.generations = 2;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first: 6, rest: 4 });
    c.gp.tournament_size = 3;
    c.gp.reevaluation.best = 1;
    c.gp.reevaluation.times = 1;
    c.validate().unwrap();
    c
}

#[test]
fn a_campaign_runs_on_a_rig_one_evaluation_at_a_time() {
    // Reset 1 and 2 are generation 1's references; reset 4 is its second evaluation.
    let mut rig = Rig::start(Some(4));
    let cfg = config(rig.addr);
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let mut refs = Vec::new();
    let mut evaluated = 0;
    let end = campaign::run(
        &mut store,
        id,
        &RunOptions::default(),
        &mut |e| match &e.kind {
            EventKind::References {
                generation,
                unforced,
                open_loop,
                ..
            } => refs.push((*generation, *unforced, *open_loop)),
            EventKind::Evaluation { replayed, .. } => {
                assert!(!replayed);
                evaluated += 1;
            }
            _ => {}
        },
    )
    .unwrap();
    let stats = rig.stop().unwrap();
    let RunEnd::Finished(summary) = end else {
        panic!("the rig campaign did not finish: {end:?}");
    };

    // Every evaluation the engine asked for is stored: 6 + 1 re-evaluation, 4 + 1.
    let evals = store.evaluations(id).unwrap();
    assert_eq!(evals.len(), evaluated);
    assert_eq!(evals.len(), 12, "{evals:?}");
    // The stalled episode is a bad value, not a crash; the others are measurements from the
    // rig's probes, with no C_mu (a rig has no mass-flow signal).
    let bad: Vec<_> = evals.iter().filter(|e| e.bad).collect();
    assert_eq!(bad.len(), 1, "{evals:?}");
    assert_eq!((bad[0].generation, bad[0].slot), (1, 1));
    assert_eq!(bad[0].cost, mlc::gp::BAD_COST);
    for e in evals.iter().filter(|e| !e.bad) {
        assert!(
            e.j.is_finite() && e.j > 0.0 && e.k > 0.0 && e.w > 0.0,
            "{e:?}"
        );
        assert!(e.c_mu.is_nan(), "{e:?}");
    }

    // References measured on the rig at the start of each generation, with the given forcing.
    assert_eq!(refs.iter().map(|r| r.0).collect::<Vec<_>>(), vec![1, 2]);
    let gens = store.generations(id).unwrap();
    assert_eq!(gens.len(), 2);
    for ((g, unforced, open_loop), row) in refs.iter().zip(&gens) {
        assert_eq!(row.generation, *g);
        assert!(row.complete);
        assert!(unforced.k > 0.0 && unforced.w > 0.0);
        assert_eq!(row.unforced.w.to_bits(), unforced.w.to_bits());
        let o = open_loop.expect("an open-loop reference");
        assert_eq!((o.f, o.dc), (40.0, 0.5));
        assert!(o.measured.j.is_finite() && o.measured.j > 0.0);
    }
    // Two measurements on a noisy rig are two numbers.
    assert_ne!(refs[0].1.w.to_bits(), refs[1].1.w.to_bits());

    // The summary names a best law, measured by good evaluations.
    assert!(!summary.best.lisp.is_empty());
    assert!(summary.best.j.is_finite() && summary.best.j > 0.0);
    assert!(summary.c_mu.is_nan());
    let ol = summary.open_loop.expect("open-loop summary");
    assert_eq!((ol.f, ol.dc), (40.0, 0.5));
    assert_eq!(
        store.campaign(id).unwrap().unwrap().status,
        CampaignStatus::Finished
    );

    // Strictly one at a time over one connection: the rig saw one controller, and its resets
    // are the references (2 per generation), the evaluations and each generation's best trace.
    assert_eq!(stats.resets, 2 * 2 + 12 + 2, "{stats:?}");
    assert_eq!(stats.foreign, 0, "{stats:?}");
}

#[test]
fn a_rig_that_goes_away_stops_the_campaign_with_an_error_and_keeps_what_it_measured() {
    let mut rig = Rig::start(None);
    let cfg = config(rig.addr);
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let mut evaluated = 0;
    let mut rig_stop = Some(rig.stop.clone());
    let err = campaign::run(&mut store, id, &RunOptions::default(), &mut |e| {
        if let EventKind::Evaluation { .. } = e.kind {
            evaluated += 1;
            if evaluated == 3
                && let Some(s) = rig_stop.take()
            {
                // the rig is switched off between two evaluations
                s.store(true, Ordering::Relaxed);
            }
        }
    })
    .unwrap_err();
    rig.stop();
    assert!(
        matches!(&err, CampaignError::Rig { addr, what }
            if *addr == cfg.rig.addr && what.contains("RESET")),
        "{err}"
    );
    // The campaign is failed with the reason; the three measured evaluations are stored. The
    // rig may still have answered the next RESET before it saw its stop flag: that episode then
    // lost the rig mid-way and is stored as a bad value.
    let row = store.campaign(id).unwrap().unwrap();
    assert_eq!(row.status, CampaignStatus::Failed);
    assert!(row.message.unwrap_or_default().contains("rig at"));
    let stored = store.evaluations(id).unwrap();
    assert!(stored.len() == 3 || stored.len() == 4, "{stored:?}");
    assert!(stored[..3].iter().all(|e| !e.bad), "{stored:?}");
    assert!(stored[3..].iter().all(|e| e.bad), "{stored:?}");
    let before = stored.len() as u64;

    // The rig is back on the same address: the campaign resumes with the stored references of
    // generation 1 and evaluates only what is missing.
    let mut back = Rig::start_at(rig.addr, None);
    let mut replayed = 0u64;
    let mut measured_refs = Vec::new();
    let end = campaign::run(
        &mut store,
        id,
        &RunOptions::default(),
        &mut |e| match &e.kind {
            EventKind::Evaluation { replayed: true, .. } => replayed += 1,
            EventKind::References { generation, .. } => measured_refs.push(*generation),
            _ => {}
        },
    )
    .unwrap();
    let stats = back.stop().unwrap();
    assert!(matches!(end, RunEnd::Finished(_)), "{end:?}");
    assert_eq!(replayed, before);
    assert_eq!(measured_refs, vec![1, 2]);
    assert_eq!(store.evaluations(id).unwrap().len(), 12);
    // generation 1's references came from the store: the missing evaluations, 2 references of
    // generation 2, 2 best traces
    assert_eq!(stats.resets, 12 - before + 2 + 2, "{stats:?}");
}
