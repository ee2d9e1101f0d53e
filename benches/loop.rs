//! Criterion bench of the control loop's per-tick cost, measured side by side in one run: a full
//! tick (inputs with the 2 s moving mean, law call, actuation mapping, plant step) with a JIT law
//! and with the interpreter on the same ~30-node laws, beside the plant step alone and the input
//! building alone, so the loop's own overhead can be read off. Paced timing is `mlc loop --paced`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use mlc::gp::interp::Interpreter;
use mlc::gp::ops::{ARITH_OPS, Op, PAPER_OPS};
use mlc::jit::Compiler;
use mlc::jit::sample::LawSampler;
use mlc::law::Law;
use mlc::plant::{ActuatorKind, Plant};
use mlc::rt::oscillator::Oscillator;
use mlc::rt::{InputBuilder, InputConfig, Loop, TimingStats};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SETS: [(&str, &[Op]); 2] = [("arith", &ARITH_OPS), ("paper", &PAPER_OPS)];
const TICKS: usize = 1000;

fn bench_tick(c: &mut Criterion) {
    let cfg = InputConfig::default();
    let plant = Oscillator::new(ActuatorKind::OnOff);
    let layout = cfg.layout(plant.feedback_sensors().len(), 1);
    let compiler = Compiler::new().unwrap();
    let mut g = c.benchmark_group("loop_tick");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500))
        .sample_size(30)
        .throughput(criterion::Throughput::Elements(TICKS as u64));

    // the plant step alone and the inputs alone: the floor under a tick
    g.bench_function("plant_step_only", |b| {
        let mut p = Oscillator::new(ActuatorKind::OnOff);
        let mut s = [0.0; 5];
        p.reset(1, &mut s).unwrap();
        b.iter(|| {
            for k in 0..TICKS {
                p.step(&[(k & 1) as f64], &mut s).unwrap();
            }
            black_box(&s);
        })
    });
    g.bench_function("inputs_only", |b| {
        let mut ib = InputBuilder::new(&cfg, 3, 1, 1e-3).unwrap();
        let s = [3.0, 3.1, 3.2, 3.3, 3.4];
        let mut out = vec![0.0; layout.len()];
        b.iter(|| {
            for k in 0..TICKS {
                ib.build(k as u64, black_box(&s), &[0, 2, 4], &[0.0], &mut out);
            }
            black_box(&out);
        })
    });

    for (name, ops) in SETS {
        let mut sampler = LawSampler::new(ops, 3);
        sampler.layout = layout;
        let mut rng = ChaCha8Rng::seed_from_u64(30);
        let expr = sampler.expr(&mut rng, 30, 1);
        let jit = compiler.compile(&expr, &layout).unwrap();
        let interp = Interpreter::new(&expr, &layout).unwrap();
        let laws: [(&str, &dyn Law); 2] = [("jit", &jit), ("interp", &interp)];
        for (kind, law) in laws {
            g.bench_with_input(BenchmarkId::new(kind, name), &law, |b, law| {
                let mut p = Oscillator::new(ActuatorKind::OnOff);
                let mut lp = Loop::new(&p, &cfg).unwrap();
                lp.reset(&mut p, 1).unwrap();
                let mut t = TimingStats::new(0);
                b.iter(|| {
                    for _ in 0..TICKS {
                        lp.tick(*law, &mut p, &mut t);
                    }
                    black_box(lp.command());
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, bench_tick);
criterion_main!(benches);
