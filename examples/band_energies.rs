//! Where a chattered command's energy goes in the band model (docs/plant.md, section 3.6): the
//! time-mean energy of every band at the rake, |a_m|^2 (m^2/s^2), for the unforced flow, the
//! clean square wave at F Hz (dc 50 %), the same wave chattered (each on-tick off with
//! probability q, `sim::openloop::flicker`) and the clean wave with the chattered wave's on-time
//! (dc 50 % (1 - q)), LS 200 mm, means over seeds 1-3, with J_K and J_W.
//!
//! `cargo run --release --example band_energies [-- F X_MM]` (19 Hz, 200 mm by default).

use mlc::analysis::{CostAccumulator, CostSpec};
use mlc::plant::Plant;
use mlc::sim::mixing_layer::{Flow, MixingLayer, MlConfig, NB, NP, SUBSTEPS};
use mlc::sim::openloop::{flicker, jittered_square};

const SEEDS: u64 = 3;
const FLICKER_STREAM: u64 = 0x77;

fn run(cfg: MlConfig, schedule: &[f64], seed: u64) -> (f64, f64, [f64; NB]) {
    let spec = CostSpec::default();
    let mut plant = MixingLayer::new(cfg).unwrap();
    let mut s = [0.0; NP];
    plant.reset(seed, &mut s).unwrap();
    let mut acc = CostAccumulator::new(NP, spec).unwrap();
    let settle = spec.settle_ticks();
    let mut e = [0.0; NB];
    let mut n = 0.0;
    for t in 0..spec.total_ticks() {
        let b = schedule.get(t).copied().unwrap_or(0.0);
        plant.step_fractions(&[b; SUBSTEPS], &mut s);
        acc.feed(&s);
        if t >= settle {
            let a = plant.band_amplitudes();
            for m in 0..NB {
                e[m] += a[m] * a[m];
            }
            n += 1.0;
        }
    }
    let c = acc.costs();
    (c.k, c.w, e.map(|v| v / n))
}

fn main() {
    let mut args = std::env::args().skip(1);
    let f: f64 = args.next().map_or(19.0, |a| a.parse().expect("F (Hz)"));
    let x: f64 = args.next().map_or(200.0, |a| a.parse().expect("X (mm)")) / 1000.0;
    let cfg = MlConfig::new(Flow::ls(), x);
    let ticks = CostSpec::default().total_ticks();
    let bands = MixingLayer::new(cfg).unwrap().band_frequencies();
    let unforced: Vec<_> = (1..=SEEDS).map(|s| run(cfg, &[], s)).collect();
    print!("{:24} {:>6} {:>6}", "forcing", "J_K", "J_W");
    for fb in bands {
        print!(" {:>8}", format!("{fb:.1}Hz"));
    }
    println!();
    let cases: Vec<(String, f64, f64)> = vec![
        ("unforced".into(), -1.0, 0.0),
        ("clean dc 50".into(), 0.5, 0.0),
        ("chatter q 0.1".into(), 0.5, 0.1),
        ("clean dc 45".into(), 0.45, 0.0),
        ("chatter q 0.2".into(), 0.5, 0.2),
        ("clean dc 40".into(), 0.4, 0.0),
        ("chatter q 0.3".into(), 0.5, 0.3),
        ("clean dc 35".into(), 0.35, 0.0),
    ];
    for (name, dc, q) in cases {
        let (mut jk, mut jw, mut e) = (0.0, 0.0, [0.0; NB]);
        for (seed, u) in (1..=SEEDS).zip(&unforced) {
            let r = if dc < 0.0 {
                *u
            } else {
                let mut sch = jittered_square(f, dc, 0.0, ticks, 1e-3, 0).unwrap();
                flicker(&mut sch, q, seed ^ FLICKER_STREAM).unwrap();
                run(cfg, &sch, seed)
            };
            jk += r.0 / u.0 / SEEDS as f64;
            jw += r.1 / u.1 / SEEDS as f64;
            for (em, rm) in e.iter_mut().zip(r.2) {
                *em += rm / SEEDS as f64;
            }
        }
        print!("{name:24} {jk:6.3} {jw:6.3}");
        for v in e {
            print!(" {v:8.4}");
        }
        println!();
    }
}
