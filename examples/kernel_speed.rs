//! Per-kernel cost: the `libm` crate called directly, the JIT's call of it, and the JIT's inline
//! translation, on the same inputs (best of 9 passes each, interleaved). A measurement, not a
//! test: `cargo run --release --example kernel_speed`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use mlc::gp::ops::{LIBM, LibmFn};
use mlc::jit::{Compiler, CompilerOptions, RegAlloc};
use rand::{RngExt, SeedableRng};

fn best(inputs: &[f64], f: impl Fn(f64) -> f64) -> f64 {
    let mut best = Duration::MAX;
    for _ in 0..9 {
        let t = Instant::now();
        let mut acc = 0.0;
        for &x in inputs {
            acc += f(black_box(x));
        }
        black_box(acc);
        best = best.min(t.elapsed());
    }
    best.as_nanos() as f64 / inputs.len() as f64
}

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let compilers: Vec<(String, Compiler)> = [RegAlloc::SinglePass, RegAlloc::Backtracking]
        .into_iter()
        .flat_map(|regalloc| {
            [false, true].map(|inline_kernels| {
                (
                    format!(
                        "{regalloc:?}/{}",
                        if inline_kernels { "inline" } else { "call" }
                    ),
                    Compiler::with_options(CompilerOptions {
                        regalloc,
                        inline_kernels,
                        ..CompilerOptions::default()
                    })
                    .unwrap(),
                )
            })
        })
        .collect();
    for f in LIBM {
        let (lo, hi) = match f {
            LibmFn::Log => (1e-3, 4.0),
            LibmFn::Tanh => (-3.0, 3.0),
            _ => (-4.0, 4.0),
        };
        let inputs: Vec<f64> = (0..100_000).map(|_| rng.random_range(lo..hi)).collect();
        let mut line = format!("{f:?}: crate {:.2} ns", best(&inputs, |x| f.call(x)));
        for (name, c) in &compilers {
            let k = c.compile_kernel(f).unwrap();
            line += &format!(", {name} {:.2}", best(&inputs, |x| k.call(x)));
        }
        println!("{line}");
    }
}
