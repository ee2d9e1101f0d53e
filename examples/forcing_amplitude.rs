//! How strongly the two mixing-layer models answer the forcing's amplitude and on-time
//! (docs/plant.md, section 3.6): the clean square wave at each station's reference frequency,
//! with the jets opened to a fraction `a` of their stroke while on (a = 1: the nominal wave),
//! with a shorter duty cycle, and chattered (each on-tick off with probability q, which removes
//! on-time and weakens the fundamental more than the same on-time taken from the end of each
//! period does). J_K and J_W against each model's own unforced run, means over seeds 1-3.
//!
//! `cargo run --release --example forcing_amplitude`

use mlc::analysis::CostSpec;
use mlc::sim::mixing_layer::{Flow, MixingLayer, MlConfig};
use mlc::sim::openloop::{flicker, jittered_square, run_schedule};
use mlc::sim::vortex_blob::{BlobDrive, blob_driven, blob_spec};

const SEEDS: u64 = 3;
const FLICKER_STREAM: u64 = 0x77;

fn band(cfg: MlConfig, schedule: &[f64], seed: u64) -> (f64, f64) {
    let mut plant = MixingLayer::new(cfg).unwrap();
    let r = run_schedule(&mut plant, schedule, seed, CostSpec::default()).unwrap();
    (r.k, r.w)
}

fn blob(flow: Flow, x: f64, schedule: &[f64], seed: u64) -> (f64, f64) {
    let r = blob_driven(flow, x, BlobDrive::Schedule(schedule), seed, blob_spec()).unwrap();
    (r.run.k, r.run.w)
}

fn main() {
    let conditions = [
        ("LS 200 mm", Flow::ls(), 0.2, 19.0),
        ("HS 200 mm", Flow::hs(), 0.2, 31.6),
        ("LS 500 mm", Flow::ls(), 0.5, 9.3),
    ];
    // (label, on-level a, dc, chatter q)
    let cases = [
        ("a 1.0 dc 50", 1.0, 0.5, 0.0),
        ("a 0.8 dc 50", 0.8, 0.5, 0.0),
        ("a 0.6 dc 50", 0.6, 0.5, 0.0),
        ("a 0.4 dc 50", 0.4, 0.5, 0.0),
        ("a 0.2 dc 50", 0.2, 0.5, 0.0),
        ("a 1.0 dc 15", 1.0, 0.15, 0.0),
        ("a 1.0 dc 30", 1.0, 0.3, 0.0),
        ("a 1.0 dc 40", 1.0, 0.4, 0.0),
        ("a 1.0 dc 70", 1.0, 0.7, 0.0),
        ("a 1.0 dc 50 q 0.2", 1.0, 0.5, 0.2),
    ];
    let ticks = CostSpec::default()
        .total_ticks()
        .max(blob_spec().total_ticks());
    for (name, flow, x, f) in conditions {
        let cfg = MlConfig::new(flow, x);
        let seeds: Vec<u64> = (1..=SEEDS).collect();
        let band0: Vec<_> = seeds.iter().map(|&s| band(cfg, &[], s)).collect();
        let blob0: Vec<_> = seeds.iter().map(|&s| blob(flow, x, &[], s)).collect();
        println!("{name}, {f} Hz: band J_K J_W | blob J_K J_W");
        for (label, a, dc, q) in cases {
            let (mut r, n) = ([0.0; 4], SEEDS as f64);
            for (i, &seed) in seeds.iter().enumerate() {
                let mut sch = jittered_square(f, dc, 0.0, ticks, 1e-3, 0).unwrap();
                flicker(&mut sch, q, seed ^ FLICKER_STREAM).unwrap();
                sch.iter_mut().for_each(|b| *b *= a);
                let (k, w) = band(cfg, &sch, seed);
                let (kb, wb) = blob(flow, x, &sch, seed);
                r[0] += k / band0[i].0 / n;
                r[1] += w / band0[i].1 / n;
                r[2] += kb / blob0[i].0 / n;
                r[3] += wb / blob0[i].1 / n;
            }
            println!(
                "  {label:20} {:6.3} {:6.3} | {:6.3} {:6.3}",
                r[0], r[1], r[2], r[3]
            );
        }
    }
}
