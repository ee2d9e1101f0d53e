//! Closed-loop equivalence: the same law run by the JIT and by the reference interpreter on the
//! same plant and seed gives identical actuation and sensor traces, bit for bit, over 10 s of
//! plant time, for many random laws (every input kind, the full operator set, on/off and
//! continuous actuators, the mixing layer, and the verification plant GMFM with its own cost).

use mlc::gp::ops::ALL_OPS;
use mlc::gp::{Expr, Interpreter};
use mlc::jit::Compiler;
use mlc::jit::sample::LawSampler;
use mlc::law::Law;
use mlc::plant::{ActuatorKind, Plant};
use mlc::rt::oscillator::Oscillator;
use mlc::rt::{EpisodeConfig, EpisodeRunner, InputConfig, UnforcedLaw, run_episode};
use mlc::sim::Gmfm;
use mlc::sim::mixing_layer::{MixingLayer, MlConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Run `expr` through both paths on fresh plants from `make`; assert identical traces.
/// Returns whether the law's actuation was non-trivial (not constant).
fn check<P: Plant>(make: &dyn Fn() -> P, cfg: &EpisodeConfig, expr: &Expr, seed: u64) -> bool {
    let plant = make();
    let mut runner = EpisodeRunner::new(&plant, cfg.clone()).unwrap();
    let layout = runner.layout();
    let compiler = Compiler::new().unwrap();
    let jit = compiler.compile(expr, &layout).unwrap();
    let interp = Interpreter::new(expr, &layout).unwrap();
    let mut run = |law: &dyn Law| {
        let mut p = make();
        runner.run(law, &mut p, seed).unwrap()
    };
    let a = run(&jit);
    let b = run(&interp);
    let (ta, tb) = (a.traces.as_ref().unwrap(), b.traces.as_ref().unwrap());
    assert_eq!(
        bits(&ta.commands),
        bits(&tb.commands),
        "actuation differs for {expr}"
    );
    assert_eq!(
        bits(&ta.sensors),
        bits(&tb.sensors),
        "sensors differ for {expr}"
    );
    assert_eq!(a.counters, b.counters, "{expr}");
    assert_eq!(
        a.own_cost.map(f64::to_bits),
        b.own_cost.map(f64::to_bits),
        "{expr}"
    );
    assert_eq!(
        a.costs.as_ref().map(|c| c.k.to_bits()),
        b.costs.as_ref().map(|c| c.k.to_bits())
    );
    let first = ta.commands[0];
    ta.commands.iter().any(|&c| c != first)
}

#[test]
fn jit_and_interpreter_close_the_loop_identically() {
    let inputs = InputConfig {
        harmonics_hz: vec![7.0, 55.0],
        last_actuation: true,
        filtered_cutoff_hz: Some(15.0),
        ..Default::default()
    };
    let cfg = EpisodeConfig {
        settle: 2.0,
        duration: 8.0, // 10 s of plant time in all
        inputs: inputs.clone(),
        traces: true,
        ..Default::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut varied = 0;
    let mut n = 0;
    for kind in [
        ActuatorKind::OnOff,
        ActuatorKind::Continuous {
            min: -1.0,
            max: 1.0,
        },
    ] {
        let layout = inputs.layout(3, 1);
        let mut sampler = LawSampler::new(&ALL_OPS, 3);
        sampler.layout = layout;
        for _ in 0..40 {
            let size = rng.random_range(3..40);
            let expr = sampler.expr(&mut rng, size, 1);
            let seed = rng.random_range(0..1000u64);
            varied += check(&|| Oscillator::new(kind), &cfg, &expr, seed) as usize;
            n += 1;
        }
    }
    // the test means something only if many laws actually switch the actuator
    assert!(
        varied >= n / 4,
        "only {varied} of {n} laws varied their actuation"
    );

    // the mixing layer (7 feedback u', 21 probes, on/off jets with the whole actuator chain)
    let cfg = EpisodeConfig {
        settle: 2.0,
        duration: 8.0,
        inputs: inputs.clone(),
        traces: true,
        ..Default::default()
    };
    let mut sampler = LawSampler::new(&ALL_OPS, 7);
    sampler.layout = inputs.layout(7, 1);
    let ml = || MixingLayer::new(MlConfig::ls200()).unwrap();
    let mut varied = 0;
    for _ in 0..15 {
        let size = rng.random_range(3..40);
        let expr = sampler.expr(&mut rng, size, 1);
        let seed = rng.random_range(0..1000u64);
        varied += check(&ml, &cfg, &expr, seed) as usize;
    }
    assert!(
        varied >= 3,
        "only {varied} mixing-layer laws varied their actuation"
    );

    // GMFM (4 feedback states, continuous forcing, own cost), 10 s of its time per run too
    let g = Gmfm::new();
    let dt = g.dt();
    let cfg = EpisodeConfig {
        settle: 0.0,
        duration: 10.0_f64.max(dt),
        probe_costs: false,
        traces: true,
        inputs: InputConfig {
            raw_sensors: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let mut sampler = LawSampler::new(&ALL_OPS, g.feedback_sensors().len());
    sampler.layout = cfg.inputs.layout(g.feedback_sensors().len(), 1);
    for _ in 0..20 {
        let size = rng.random_range(3..30);
        let expr = sampler.expr(&mut rng, size, 1);
        check(&Gmfm::new, &cfg, &expr, 1);
    }
}

/// A verification plant defines its own evaluation: the loop runs exactly the steps its cost is
/// defined over, on raw states, without probe costs (kept here, not in `rt`'s unit tests: `rt`
/// never imports `sim`).
#[test]
fn verification_plants_run_the_steps_their_cost_is_defined_over() {
    let mut g = Gmfm::new();
    let cfg = EpisodeConfig::for_plant(&g);
    assert!(cfg.inputs.raw_sensors && !cfg.probe_costs);
    let layout = cfg.inputs.layout(g.feedback_sensors().len(), 1);
    let zero = UnforcedLaw::for_plant(&g, layout.len());
    let ep = run_episode(&zero, &mut g, &cfg, 0).unwrap();
    assert_eq!(Some(ep.ticks as usize), g.own_cost_steps());
    // docs/plant.md §4.1: b = 0 gives J = 0.100
    let j = ep.own_cost.unwrap();
    assert!((j - 0.1).abs() < 0.005, "J = {j}");
    let osc = Oscillator::new(ActuatorKind::OnOff);
    assert_eq!(EpisodeConfig::for_plant(&osc), EpisodeConfig::default());
}
