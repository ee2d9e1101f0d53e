//! Hot swap under way: laws handed to a running loop take over between ticks, no tick is lost,
//! and every old law comes back and is dropped on the control side, never in the loop thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use mlc::gp::{Expr, Interpreter};
use mlc::jit::Compiler;
use mlc::law::Law;
use mlc::plant::ActuatorKind;
use mlc::rt::oscillator::Oscillator;
use mlc::rt::{LiveConfig, LiveLoop, Pacing, SwapError};

/// A law that counts its calls and its drops, and notes a drop inside the loop thread.
struct Counted {
    inner: Box<dyn Law>,
    calls: AtomicU64,
    total_calls: Arc<AtomicU64>,
    drops: Arc<AtomicU64>,
    dropped_in_loop: Arc<AtomicU64>,
}

impl Law for Counted {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn eval(&self, i: &[f64], o: &mut [f64]) {
        self.calls.fetch_add(1, Ordering::Relaxed);
        self.inner.eval(i, o)
    }
}

impl Drop for Counted {
    fn drop(&mut self) {
        self.total_calls
            .fetch_add(self.calls.load(Ordering::Relaxed), Ordering::Relaxed);
        self.drops.fetch_add(1, Ordering::SeqCst);
        if std::thread::current().name() == Some("mlc-loop") {
            self.dropped_in_loop.fetch_add(1, Ordering::SeqCst);
        }
    }
}

fn run(n_swaps: u64, pacing: Pacing) {
    let compiler = Compiler::new().unwrap();
    let layout = mlc::law::InputLayout::sensors(3);
    let texts = [
        "(* 3.0 S0)",
        "(- (sin S1) 0.1)",
        "(tanh (+ S2 S0))",
        "(/ S1 S2)",
    ];
    let exprs: Vec<Expr> = texts.iter().map(|t| Expr::parse(t).unwrap()).collect();
    let total_calls = Arc::new(AtomicU64::new(0));
    let drops = Arc::new(AtomicU64::new(0));
    let in_loop = Arc::new(AtomicU64::new(0));
    let make = |k: u64| -> Box<dyn Law> {
        let e = &exprs[k as usize % exprs.len()];
        // alternate JIT code (whose module must be freed) and interpreted laws
        let inner: Box<dyn Law> = if k.is_multiple_of(2) {
            Box::new(compiler.compile(e, &layout).unwrap())
        } else {
            Box::new(Interpreter::new(e, &layout).unwrap())
        };
        Box::new(Counted {
            inner,
            calls: AtomicU64::new(0),
            total_calls: total_calls.clone(),
            drops: drops.clone(),
            dropped_in_loop: in_loop.clone(),
        })
    };
    let cfg = LiveConfig {
        pacing,
        settle: 0.002,
        duration: 0.003,
        ..Default::default()
    };
    // build every law first, so the swaps come as fast as the loop takes them
    let mut laws: Vec<Box<dyn Law>> = (1..=n_swaps).rev().map(make).collect();
    let mut live = LiveLoop::start(Oscillator::new(ActuatorKind::OnOff), make(0), cfg).unwrap();
    let mut segments = Vec::new();
    let mut k = 0;
    while let Some(law) = laws.pop() {
        k += 1;
        // blocks until the loop has taken the previous swap
        assert_eq!(live.swap(law).unwrap(), k);
        // collect (and drop, here) whatever the loop has handed back
        while let Some(r) = live.try_retired() {
            segments.push(r.segment);
        }
    }
    // wait until the last law has taken over, then stop
    while live.swaps() < n_swaps {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let report = live.stop();
    for r in report.laws {
        segments.push(r.segment);
    }
    assert_eq!(report.swaps, n_swaps);
    assert_eq!(
        drops.load(Ordering::SeqCst),
        n_swaps + 1,
        "every law dropped"
    );
    assert_eq!(
        in_loop.load(Ordering::SeqCst),
        0,
        "no law dropped in the loop thread"
    );
    // no tick lost: the segments tile the loop's ticks exactly, each law ran, and the laws were
    // called once per tick in total
    segments.sort_by_key(|s| s.first_tick);
    assert_eq!(segments.len() as u64, n_swaps + 1);
    let mut next = 0;
    for (i, s) in segments.iter().enumerate() {
        assert_eq!(s.id, i as u64, "laws took over in order");
        assert_eq!(
            s.first_tick, next,
            "segment {i} starts where the last ended"
        );
        assert!(s.ticks >= 1, "law {i} ran no tick");
        next += s.ticks;
    }
    assert_eq!(next, report.ticks);
    assert_eq!(total_calls.load(Ordering::SeqCst), report.ticks);
    assert_eq!(report.counters.ticks, report.ticks);
    assert_eq!(report.counters.faults(), 0);
    // laws that ran long enough were scored (settle 2 + T 3 ticks)
    for s in segments.iter().filter(|s| s.ticks >= 5) {
        assert!(s.k.is_some() && s.scored_ticks == 3, "{s:?}");
    }
}

#[test]
fn thousand_swaps_as_fast_as_possible() {
    run(1000, Pacing::AsFastAsPossible);
}

#[test]
fn hundred_swaps_on_the_wall_clock() {
    run(100, Pacing::wall_clock(1e-3));
}

#[test]
fn a_law_of_the_wrong_shape_is_refused_before_it_reaches_the_loop() {
    let layout = mlc::law::InputLayout::sensors(3);
    let e = Expr::parse("(* S0 S1)").unwrap();
    let ok = Interpreter::new(&e, &layout).unwrap();
    let two = Interpreter::new(&Expr::parse("(root S0 S1)").unwrap(), &layout).unwrap();
    let mut live = LiveLoop::start(
        Oscillator::new(ActuatorKind::OnOff),
        Box::new(ok),
        LiveConfig::default(),
    )
    .unwrap();
    match live.try_swap(Box::new(two)) {
        Err(SwapError::Shape(e)) => assert!(e.to_string().contains("2 outputs"), "{e}"),
        other => panic!("expected a shape error, got {other:?}"),
    }
    while live.ticks() == 0 {
        std::thread::yield_now();
    }
    let report = live.stop();
    assert_eq!(report.swaps, 0);
    assert!(report.ticks > 0);
}
