//! Breeding speed: one generation of 1000 bred from an evaluated generation of 1000 (target
//! < 5 ms), and of 100 (the paper's later generations), with the cost of the first random
//! generation beside them for scale.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use mlc::gp::Engine;
use mlc::gp::bench::evaluated_engine;
use mlc::gp::config::GpConfig;
use mlc::law::InputLayout;

fn breeding(c: &mut Criterion) {
    let mut group = c.benchmark_group("gp");
    for n in [100usize, 1000] {
        let base = evaluated_engine(n, 1);
        group.bench_function(format!("breed_{n}"), |b| {
            b.iter_batched(|| base.clone(), |mut e| e.ask(), BatchSize::PerIteration)
        });
    }
    let config = GpConfig {
        inputs: InputLayout::sensors(3),
        ..GpConfig::default()
    };
    group.bench_function("random_first_generation_1000", |b| {
        b.iter_batched_ref(
            || Engine::new(config.clone()).expect("valid"),
            |e| e.ask(),
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, breeding);
criterion_main!(benches);
