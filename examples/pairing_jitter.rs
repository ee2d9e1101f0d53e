//! Which part of the band model makes it prefer a clean period (docs/plant.md, section 3.6):
//! open-loop square waves at F Hz, dc 50 %, whose periods jitter by sigma (rms, relative), at
//! LS 200 mm, J_K and J_W as means over seeds 1-6, each normalised by its own seed's unforced
//! run, for the shipped constants and with pairing off (`kappa_p` = 0).
//!
//! `cargo run --release --example pairing_jitter [-- F]` (F defaults to 19 Hz).

use mlc::analysis::CostSpec;
use mlc::sim::mixing_layer::{MixingLayer, MlConfig, MlConstants, RigConstants};
use mlc::sim::openloop::{jittered_square, run_schedule};

const SEEDS: u64 = 6;
const SIGMAS: [f64; 4] = [0.0, 0.1, 0.2, 0.3];
/// The jitter draws' own stream, not the plant's.
const JITTER_STREAM: u64 = 0x55;

fn costs(c: MlConstants, schedule: &[f64], seed: u64) -> (f64, f64) {
    let mut plant =
        MixingLayer::with_constants(MlConfig::ls200(), c, RigConstants::default()).unwrap();
    let r = run_schedule(&mut plant, schedule, seed, CostSpec::default()).unwrap();
    (r.k, r.w)
}

fn main() {
    let f: f64 = std::env::args()
        .nth(1)
        .map_or(19.0, |a| a.parse().expect("F must be a number (Hz)"));
    let shipped = MlConstants::default();
    let variants = [
        ("shipped", shipped),
        (
            "kappa_p = 0",
            MlConstants {
                kappa_p: 0.0,
                ..shipped
            },
        ),
    ];
    let ticks = CostSpec::default().total_ticks();
    println!("square waves at {f} Hz, dc 50 %, LS 200 mm; means over seeds 1-{SEEDS}");
    println!(
        "{:16} {:>5}  {:>6}  {:>6}",
        "constants", "sigma", "J_K", "J_W"
    );
    for (name, c) in variants {
        let unforced: Vec<(f64, f64)> = (1..=SEEDS).map(|s| costs(c, &[], s)).collect();
        let n = SEEDS as f64;
        let (k0, w0) = unforced
            .iter()
            .fold((0.0, 0.0), |(k, w), u| (k + u.0 / n, w + u.1 / n));
        println!("{name:16} unforced K {k0:.4} m^2/s^2, W {w0:.4} m");
        for sigma in SIGMAS {
            let (mut jk, mut jw) = (0.0, 0.0);
            for (seed, (k0, w0)) in (1..=SEEDS).zip(&unforced) {
                let schedule =
                    jittered_square(f, 0.5, sigma, ticks, 1e-3, seed ^ JITTER_STREAM).unwrap();
                let (k, w) = costs(c, &schedule, seed);
                jk += k / k0;
                jw += w / w0;
            }
            println!("{name:16} {sigma:5.1}  {:6.3}  {:6.3}", jk / n, jw / n);
        }
    }
}
