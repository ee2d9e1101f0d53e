//! One control step of each simulated plant (the mixing layer's budget is 200 ns: 1 ms of plant
//! time, all sub-steps, all 21 probes), under an on/off command that switches every few periods.

use criterion::{Criterion, criterion_group, criterion_main};
use mlc::plant::Plant;
use mlc::sim::mixing_layer::{MixingLayer, MlConfig};
use mlc::sim::{Gmfm, Lorenz};
use std::hint::black_box;

fn bench_plants(c: &mut Criterion) {
    let mut g = c.benchmark_group("plant_step");
    let mut ml = MixingLayer::new(MlConfig::ls200()).unwrap();
    let mut s = [0.0; 21];
    ml.reset(1, &mut s).unwrap();
    let mut t = 0usize;
    g.bench_function("mixing_layer_ls200", |b| {
        b.iter(|| {
            t += 1;
            let cmd = if (t / 23).is_multiple_of(2) { 1.0 } else { 0.0 };
            ml.step(black_box(&[cmd]), &mut s).unwrap();
            black_box(s[10])
        })
    });
    let mut ml5 = MixingLayer::new(MlConfig::new(mlc::sim::Flow::hs(), 0.5)).unwrap();
    ml5.reset(1, &mut s).unwrap();
    g.bench_function("mixing_layer_hs500", |b| {
        b.iter(|| {
            t += 1;
            let cmd = if (t / 11).is_multiple_of(2) { 1.0 } else { 0.0 };
            ml5.step(black_box(&[cmd]), &mut s).unwrap();
            black_box(s[10])
        })
    });
    let mut gm = Gmfm::new();
    gm.reset(0, &mut s).unwrap();
    g.bench_function("gmfm", |b| {
        b.iter(|| {
            gm.step(black_box(&[0.1]), &mut s).unwrap();
            black_box(s[0])
        })
    });
    let mut lo = Lorenz::new();
    lo.reset(0, &mut s).unwrap();
    g.bench_function("lorenz", |b| {
        b.iter(|| {
            lo.step(black_box(&[0.0]), &mut s).unwrap();
            black_box(s[0])
        })
    });
    g.finish();
}

criterion_group!(benches, bench_plants);
criterion_main!(benches);
