//! Zero allocation per tick, proven with a counting global allocator. One test function only, so
//! no other test of this binary allocates concurrently while the counter is read. The loop and
//! episode checks count the test thread's own allocations (a per-thread counter): a
//! process-wide count once saw one allocation from elsewhere in the process during a loaded
//! full test run. The live-loop check must count the loop's own thread, so it reads the
//! process-wide counter: an allocation elsewhere in the process during its 50 ms would still
//! fail it (not seen so far; a per-thread count would need the loop thread to register).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use mlc::gp::{Expr, Interpreter};
use mlc::jit::Compiler;
use mlc::law::Law;
use mlc::plant::ActuatorKind;
use mlc::rt::oscillator::Oscillator;
use mlc::rt::{EpisodeConfig, EpisodeRunner, InputConfig, LiveConfig, LiveLoop, Loop, TimingStats};
use mlc::sim::mixing_layer::{MixingLayer, MlConfig};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);
thread_local! {
    // const-initialised and without a destructor: reading it never allocates.
    static THREAD_ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    ALLOCS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_ALLOCS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Allocations in the whole process so far.
fn allocs() -> u64 {
    ALLOCS.load(Ordering::SeqCst)
}

/// Allocations made by the calling thread so far.
fn allocs_here() -> u64 {
    THREAD_ALLOCS.with(Cell::get)
}

fn inputs() -> InputConfig {
    InputConfig {
        harmonics_hz: vec![13.0],
        last_actuation: true,
        filtered_cutoff_hz: Some(20.0),
        ..Default::default()
    }
}

#[test]
fn no_allocation_per_tick() {
    let cont = ActuatorKind::Continuous {
        min: -1.0,
        max: 1.0,
    };
    let expr =
        Expr::parse("(+ (* 0.5 (sin S0)) (- (tanh S1) (/ B0 (log (exp (+ F2 H0))))))").unwrap();
    let cfg = inputs();
    let layout = cfg.layout(3, 1);
    let compiler = Compiler::new().unwrap();
    let jit = compiler.compile(&expr, &layout).unwrap();
    let interp = Interpreter::new(&expr, &layout).unwrap();
    let laws: [&dyn Law; 2] = [&jit, &interp];

    // 1. the bare tick: exactly zero allocations over 20 000 ticks, for both law kinds
    for law in laws {
        let mut plant = Oscillator::new(cont);
        let mut lp = Loop::new(&plant, &cfg).unwrap();
        lp.check_law(law).unwrap();
        lp.reset(&mut plant, 5).unwrap();
        let mut timing = TimingStats::new(1_000_000);
        lp.tick(law, &mut plant, &mut timing); // warm-up
        let before = allocs_here();
        for _ in 0..20_000 {
            lp.tick(law, &mut plant, &mut timing);
        }
        assert_eq!(allocs_here() - before, 0, "allocations in 20 000 ticks");
        assert_eq!(lp.ticks(), 20_001);
    }

    // the same on the mixing layer (its 7 feedback sensors, 21 probes, aux signals)
    {
        let layout = cfg.layout(7, 1);
        let e = Expr::parse("(- (* 0.8 S3) (tanh (+ F0 (* H0 B0))))").unwrap();
        let law = compiler.compile(&e, &layout).unwrap();
        let mut plant = MixingLayer::new(MlConfig::ls200()).unwrap();
        let mut lp = Loop::new(&plant, &cfg).unwrap();
        lp.reset(&mut plant, 5).unwrap();
        let mut timing = TimingStats::new(1_000_000);
        lp.tick(&law, &mut plant, &mut timing);
        let before = allocs_here();
        for _ in 0..20_000 {
            lp.tick(&law, &mut plant, &mut timing);
        }
        assert_eq!(
            allocs_here() - before,
            0,
            "allocations in 20 000 mixing-layer ticks"
        );
    }

    // 2. the episode runner (costs, actuation record, traces): allocations do not grow with length
    for traces in [false, true] {
        let count = |duration: f64| {
            let mut plant = Oscillator::new(ActuatorKind::OnOff);
            let ep_cfg = EpisodeConfig {
                settle: 0.5,
                duration,
                inputs: inputs(),
                traces,
                ..Default::default()
            };
            let mut runner = EpisodeRunner::new(&plant, ep_cfg).unwrap();
            runner.run(&jit, &mut plant, 1).unwrap(); // warm-up
            let before = allocs_here();
            let ep = runner.run(&jit, &mut plant, 2).unwrap();
            let n = allocs_here() - before;
            assert!(ep.costs.is_some());
            n
        };
        let short = count(1.0);
        let long = count(8.0);
        assert_eq!(
            short, long,
            "episode allocations grow with length (traces {traces})"
        );
    }

    // 3. the live loop thread: no allocation while it runs and while it takes swaps
    let plant = Oscillator::new(ActuatorKind::OnOff);
    let live_cfg = LiveConfig {
        inputs: inputs(),
        settle: 0.01,
        duration: 0.02,
        ..Default::default()
    };
    let mut live = LiveLoop::start(plant, Box::new(jit.clone()), live_cfg).unwrap();
    let mut spare: Vec<Box<dyn Law>> = (0..50)
        .map(|k| -> Box<dyn Law> {
            if k % 2 == 0 {
                Box::new(jit.clone())
            } else {
                Box::new(interp.clone())
            }
        })
        .collect();
    let mut retired = Vec::with_capacity(64);
    while live.ticks() < 1000 {
        std::thread::yield_now();
    }
    let before = allocs();
    let t0 = live.ticks();
    while let Some(law) = spare.pop() {
        let mut law = law;
        loop {
            match live.try_swap(law) {
                Ok(_) => break,
                Err(mlc::rt::SwapError::Busy(l)) => law = l,
                Err(e) => panic!("{e}"),
            }
            if let Some(r) = live.try_retired() {
                retired.push(r);
            }
            std::hint::spin_loop();
        }
        // let the loop run a few ticks with each law
        let t = live.ticks();
        while live.ticks() < t + 20 {
            if let Some(r) = live.try_retired() {
                retired.push(r);
            }
            std::hint::spin_loop();
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    let ticks = live.ticks() - t0;
    let n = allocs() - before;
    assert_eq!(n, 0, "allocations in {ticks} live ticks with 50 swaps");
    let report = live.stop();
    assert_eq!(report.swaps, 50);
    assert!(ticks > 1000);
}
