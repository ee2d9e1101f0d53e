//! Compiles the bench's 30-node paper laws over and over, one module per law, and prints the
//! p50 compile time: a steady workload for `perf record` on the compile path alone. A
//! measurement, not a test: `cargo run --release --example compile_loop -- [rounds] [nodes] [none|speed] [reuse|fresh]`.

use std::time::{Duration, Instant};

use mlc::gp::ops::PAPER_OPS;
use mlc::jit::sample::LawSampler;
use mlc::jit::{Compiler, CompilerOptions};
use rand::SeedableRng;

fn main() {
    let mut args = std::env::args().skip(1);
    let rounds: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(20);
    let nodes: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(30);
    // The same laws as `mlc bench`'s paper row of this size (seed 1, 100 laws).
    let sampler = LawSampler::new(&PAPER_OPS, 3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1 + nodes as u64);
    let exprs: Vec<_> = (0..100).map(|_| sampler.expr(&mut rng, nodes, 1)).collect();
    let optimize = args.next().is_some_and(|a| a == "speed");
    let reuse_code_memory = args.next().is_none_or(|a| a != "fresh");
    let compiler = Compiler::with_options(CompilerOptions {
        optimize,
        pass_timing: true,
        reuse_code_memory,
        ..CompilerOptions::default()
    })
    .expect("host ISA");
    let mut times: Vec<Duration> = Vec::with_capacity(rounds * exprs.len());
    for _ in 0..rounds {
        for e in &exprs {
            let t = Instant::now();
            let law = compiler.compile(e, &sampler.layout).expect("compiles");
            times.push(t.elapsed());
            drop(law);
        }
    }
    // Cranelift's own pass timings (its `timing` feature, on by default), summed over the loop.
    let passes = cranelift_codegen::timing::take_current();
    times.sort();
    let us = |d: Duration| d.as_nanos() as f64 / 1e3;
    println!(
        "{} compiles of {nodes}-node paper laws (optimize {optimize}, reuse {reuse_code_memory}): mean {:.1} us, p50 {:.1} us, p90 {:.1} us",
        times.len(),
        us(times.iter().sum::<Duration>()) / times.len() as f64,
        us(times[times.len() / 2]),
        us(times[times.len() * 9 / 10])
    );
    let per = times.len() as f64;
    println!(
        "Cranelift passes {:.1} us a compile:\n{passes}",
        passes.total().as_nanos() as f64 / 1e3 / per
    );
}
