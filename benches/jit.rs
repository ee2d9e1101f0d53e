//! Criterion benches for the JIT: call time JIT vs interpreter on the same seeded laws, and
//! compile time per law (own module) and per batch (one module), for ~10/30/100-node laws of the
//! arithmetic and the paper operator sets. `mlc bench` prints the same comparison as one table.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use mlc::gp::expr::Expr;
use mlc::gp::interp::Interpreter;
use mlc::gp::ops::{ARITH_OPS, Op, PAPER_OPS};
use mlc::jit::Compiler;
use mlc::jit::sample::LawSampler;
use mlc::law::{InputLayout, Law};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const LAWS: usize = 50;
const SETS: [(&str, &[Op]); 2] = [("arith", &ARITH_OPS), ("paper", &PAPER_OPS)];
const SIZES: [usize; 3] = [10, 30, 100];

fn laws(ops: &[Op], nodes: usize) -> (Vec<Expr>, InputLayout) {
    let sampler = LawSampler::new(ops, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(nodes as u64);
    let exprs = (0..LAWS)
        .map(|_| sampler.expr(&mut rng, nodes, 1))
        .collect();
    (exprs, sampler.layout)
}

fn inputs(layout: &InputLayout) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    (0..16)
        .map(|_| {
            (0..layout.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect()
        })
        .collect()
}

fn run_all<L: Law>(laws: &[L], inputs: &[Vec<f64>], out: &mut [f64]) {
    for law in laws {
        for x in inputs {
            law.eval(black_box(x), out);
            black_box(&out);
        }
    }
}

fn calls(c: &mut Criterion) {
    let compiler = Compiler::new().unwrap();
    let mut g = c.benchmark_group("call");
    for (set, ops) in SETS {
        for nodes in SIZES {
            let (exprs, layout) = laws(ops, nodes);
            let xs = inputs(&layout);
            let jits = compiler.compile_batch(&exprs, &layout).unwrap();
            let interps: Vec<Interpreter> = exprs
                .iter()
                .map(|e| Interpreter::new(e, &layout).unwrap())
                .collect();
            let mut out = [0.0];
            g.throughput(Throughput::Elements((exprs.len() * xs.len()) as u64));
            let id = format!("{set}/{nodes}");
            g.bench_function(BenchmarkId::new("jit", &id), |b| {
                b.iter(|| run_all(&jits, &xs, &mut out))
            });
            g.bench_function(BenchmarkId::new("interp", &id), |b| {
                b.iter(|| run_all(&interps, &xs, &mut out))
            });
        }
    }
    g.finish();
}

fn compile(c: &mut Criterion) {
    let compiler = Compiler::new().unwrap();
    let mut g = c.benchmark_group("compile");
    for (set, ops) in SETS {
        for nodes in [10, 30] {
            let (exprs, layout) = laws(ops, nodes);
            let id = format!("{set}/{nodes}");
            g.throughput(Throughput::Elements(1));
            g.bench_function(BenchmarkId::new("one_module_per_law", &id), |b| {
                let mut k = 0usize;
                b.iter_batched(
                    || {
                        k = (k + 1) % exprs.len();
                        &exprs[k]
                    },
                    |e| compiler.compile(e, &layout).unwrap(),
                    BatchSize::SmallInput,
                )
            });
            g.throughput(Throughput::Elements(exprs.len() as u64));
            g.bench_function(BenchmarkId::new("batch", &id), |b| {
                b.iter(|| compiler.compile_batch(&exprs, &layout).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    targets = calls, compile
}
criterion_main!(benches);
