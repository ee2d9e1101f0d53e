//! Runs N control steps of the simulated mixing layer under the criterion bench's on/off
//! command, for instruction counts (`perf stat -e instructions`, callgrind), which stay
//! meaningful on a loaded machine where wall-clock times do not. Usage:
//! `plant_steps ls200|hs500 N` (for instruction counts, run with N = 0 too and subtract:
//! construction warms up 4000 steps). Prints the loop's CPU time per step to stderr.

use mlc::plant::Plant;
use mlc::sim::Flow;
use mlc::sim::mixing_layer::{MixingLayer, MlConfig};
use std::hint::black_box;

/// This thread's CPU time (ns): unlike wall-clock time, not inflated while other processes
/// hold the core (cache and frequency effects of a loaded machine remain).
fn cpu_time() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec we pass.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e9 + ts.tv_nsec as f64
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (cfg, half) = match args.get(1).map(String::as_str) {
        Some("hs500") => (MlConfig::new(Flow::hs(), 0.5), 11),
        _ => (MlConfig::ls200(), 23),
    };
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(200_000);
    let mut ml = MixingLayer::new(cfg).expect("valid config");
    let mut s = [0.0; 21];
    ml.reset(1, &mut s).expect("reset");
    let mut acc = 0.0;
    let t0 = cpu_time();
    for t in 0..n {
        let cmd = if (t / half).is_multiple_of(2) {
            1.0
        } else {
            0.0
        };
        ml.step(black_box(&[cmd]), &mut s).expect("step");
        acc += s[10];
    }
    let ns = (cpu_time() - t0) / n.max(1) as f64;
    eprintln!("{ns:.1} ns/step (thread CPU time)");
    println!("{acc}");
}
