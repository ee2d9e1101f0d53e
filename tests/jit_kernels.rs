//! The JIT's inline translation of each `libm` kernel against the crate itself: 10^7 inputs per
//! kernel (release builds) spread over every range-reduction branch, the branch thresholds, the
//! special values (+-0, subnormals, +-inf, NaN payloads, huge arguments) and the protected
//! operators' thresholds, 0 mismatches allowed, NaN payloads and signs included. The same run
//! measures the crate's accuracy against the system C library (printed; see docs/kernels.md).
//! A second test checks the protected operators as compiled laws at their thresholds.

#![allow(clippy::excessive_precision)] // thresholds written as the crate writes them

use std::f64::consts::{FRAC_PI_2, LN_2};

use mlc::gp::expr::Expr;
use mlc::gp::interp::Interpreter;
use mlc::gp::ops::{LIBM, LibmFn};
use mlc::jit::{Compiler, CompilerOptions, RegAlloc};
use mlc::law::{InputLayout, Law};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Inputs per kernel; debug builds (not what CI runs) check fewer.
const N: usize = if cfg!(debug_assertions) {
    200_000
} else {
    10_000_000
};
/// Inputs per kernel for the other register allocator (the code differs only in allocation).
const N_OTHER: usize = N / 10;
const THREADS: usize = 2;

/// High words (sign cleared) where the crate's code changes branch, per kernel.
fn thresholds(f: LibmFn) -> &'static [u32] {
    match f {
        LibmFn::Sin | LibmFn::Cos => &[
            0x3e46_a09e,
            0x3e50_0000,
            0x3fe9_21fb,
            0x3ff9_21fb,
            0x4002_d97c,
            0x4009_21fb,
            0x400f_6a7a,
            0x4012_d97c,
            0x4015_fdbc,
            0x4019_21fb,
            0x401c_463b,
            0x4139_21fb,
            0x7ff0_0000,
        ],
        LibmFn::Exp => &[
            0x3e30_0000,
            0x3fd6_2e42,
            0x3ff0_a2b2,
            0x4086_232b,
            0x4086_2e42,
            0x4087_4910,
            0x7ff0_0000,
        ],
        LibmFn::Log => &[
            0x0000_0000,
            0x0010_0000,
            0x3fe6_a09e,
            0x3ff0_0000,
            0x3ff6_a09e,
            0x7ff0_0000,
        ],
        // tanh's own thresholds, then expm1's at half the argument (tanh calls expm1(+-2|x|)).
        LibmFn::Tanh => &[
            0x0010_0000,
            0x3fd0_58ae,
            0x3fe1_93ea,
            0x4034_0000,
            0x7ff0_0000,
            0x3c80_0000,
            0x3fc6_2e42,
            0x3fe0_a2b2,
            0x4033_687a,
        ],
    }
}

/// Values every kernel is checked on: signed zeros, subnormals, infinities, NaN payloads (quiet,
/// signalling, negative), extremes, and the protected operators' thresholds with neighbours.
fn specials() -> Vec<f64> {
    let mut v = vec![
        0.0,
        -0.0,
        f64::from_bits(1),
        f64::from_bits(0x000f_ffff_ffff_ffff),
        f64::MIN_POSITIVE,
        f64::MAX,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        -f64::NAN,
        f64::from_bits(0x7ff8_0000_dead_beef),
        f64::from_bits(0xfff8_0000_0000_0001),
        f64::from_bits(0x7ff0_0000_0000_0001), // signalling
        f64::from_bits(0xfff4_0000_0000_0000), // signalling, negative
        1.0,
        1e-3,
        700.0,
        709.782712893383973096,
        -708.39641853226410622,
        -745.13321910194110842,
        20.0,
        (1u64 << 20) as f64 * FRAC_PI_2,
    ];
    for x in v.clone() {
        if x.is_finite() {
            v.push(x.next_up());
            v.push(x.next_down());
        }
    }
    let neg: Vec<f64> = v.iter().map(|x| -x).collect();
    v.extend(neg);
    v
}

/// The `i`-th input for kernel `f`: a deterministic mix of every kind of input.
fn input(f: LibmFn, rng: &mut ChaCha8Rng) -> f64 {
    let r: u64 = rng.random();
    let sign = if r >> 63 == 1 { -1.0 } else { 1.0 };
    let pick = (r >> 32) as u32 % 100;
    match pick {
        // Any bit pattern at all (NaN payloads, subnormals, huge; the huge path of sin/cos is
        // slow on all sides, so fewer of these).
        0..5 => f64::from_bits(rng.random()),
        5..15 if !matches!(f, LibmFn::Sin | LibmFn::Cos) => f64::from_bits(rng.random()),
        // Log-uniform magnitude over the kernel's interesting exponents.
        15..45 => {
            let (lo, hi) = match f {
                LibmFn::Sin | LibmFn::Cos => (-60, 24),
                LibmFn::Exp => (-60, 11),
                LibmFn::Log => (-1074, 1024),
                LibmFn::Tanh => (-1030, 6),
            };
            // A random significand with a uniform exponent (subnormals where e < -1022).
            let e: i64 = rng.random_range(lo..hi);
            let m = rng.random::<u64>() >> 12;
            let x = if e >= -1022 {
                f64::from_bits(((e + 1023) as u64) << 52 | m)
            } else {
                f64::from_bits(m >> (-1022 - e).min(52))
            };
            sign * x
        }
        // Uniform over the domain the kernel mostly sees in laws.
        45..70 => match f {
            LibmFn::Sin | LibmFn::Cos => sign * rng.random_range(0.0..20.0),
            LibmFn::Exp => rng.random_range(-750.0..711.0),
            LibmFn::Log => rng.random_range(0.0..4.0),
            LibmFn::Tanh => sign * rng.random_range(0.0..25.0),
        },
        // Near the multiples the reduction subtracts (cancellation cases).
        70..85 => {
            let (unit, kmax) = match f {
                LibmFn::Sin | LibmFn::Cos => (FRAC_PI_2, 1u64 << 21),
                LibmFn::Exp => (LN_2 / 2.0, 2200),
                LibmFn::Log => (std::f64::consts::SQRT_2, 4),
                LibmFn::Tanh => (LN_2 / 4.0, 240),
            };
            let k = rng.random_range(0..kmax) as f64;
            let ulps: i64 = rng.random_range(-64..64);
            let x = k * unit;
            sign * f64::from_bits((x.to_bits() as i64 + ulps) as u64)
        }
        // On and beside a branch threshold, any low word.
        _ => {
            let t = thresholds(f);
            let hw = t[rng.random_range(0..t.len())] as i64 + rng.random_range(-2i64..=2);
            let hw = hw.clamp(0, 0x7fff_ffff) as u64;
            let x = f64::from_bits(hw << 32 | rng.random::<u32>() as u64);
            if rng.random_range(0..4) == 0 {
                f64::from_bits(hw << 32) * sign
            } else {
                sign * x
            }
        }
    }
}

/// Distance in units in the last place between two doubles of the same class.
fn ulps(a: f64, b: f64) -> u64 {
    fn ordered(x: f64) -> i128 {
        let i = x.to_bits() as i64;
        (if i < 0 { i64::MIN - i } else { i }) as i128
    }
    (ordered(a) - ordered(b)).unsigned_abs() as u64
}

fn system(f: LibmFn, x: f64) -> f64 {
    // std's functions call the platform's C library here.
    match f {
        LibmFn::Sin => x.sin(),
        LibmFn::Cos => x.cos(),
        LibmFn::Exp => x.exp(),
        LibmFn::Log => x.ln(),
        LibmFn::Tanh => x.tanh(),
    }
}

#[derive(Default)]
struct Tally {
    checked: usize,
    mismatches: usize,
    first: Option<(f64, f64, f64)>,
    /// Largest ulp distance crate vs system library where both are finite.
    max_ulp: u64,
    max_ulp_at: f64,
    /// Inputs where crate and system library differ at all / differ in class (NaN, inf).
    differ: usize,
    class_differ: usize,
}

fn check_kernel(compiler: &Compiler, f: LibmFn, seed: u64, n: usize) -> Tally {
    let kernel = compiler.compile_kernel(f).unwrap();
    let per = n / THREADS;
    let tallies: Vec<Tally> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..THREADS)
            .map(|t| {
                let kernel = kernel.clone();
                s.spawn(move || {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ ((t as u64) << 32));
                    let mut tally = Tally::default();
                    let specials = if t == 0 { specials() } else { Vec::new() };
                    let mut check = |x: f64| {
                        let (jit, crate_) = (kernel.call(x), f.call(x));
                        tally.checked += 1;
                        if jit.to_bits() != crate_.to_bits() {
                            tally.mismatches += 1;
                            tally.first.get_or_insert((x, jit, crate_));
                        }
                        let sys = system(f, x);
                        if sys.to_bits() != crate_.to_bits() && !(sys.is_nan() && crate_.is_nan()) {
                            tally.differ += 1;
                            if sys.is_finite() && crate_.is_finite() {
                                let u = ulps(sys, crate_);
                                if u > tally.max_ulp {
                                    tally.max_ulp = u;
                                    tally.max_ulp_at = x;
                                }
                            } else {
                                tally.class_differ += 1;
                            }
                        }
                    };
                    for x in specials {
                        check(x);
                    }
                    for _ in 0..per {
                        check(input(f, &mut rng));
                    }
                    tally
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let mut all = Tally::default();
    for t in tallies {
        all.checked += t.checked;
        all.mismatches += t.mismatches;
        all.first = all.first.or(t.first);
        if t.max_ulp > all.max_ulp {
            all.max_ulp = t.max_ulp;
            all.max_ulp_at = t.max_ulp_at;
        }
        all.differ += t.differ;
        all.class_differ += t.class_differ;
    }
    all
}

#[test]
fn inline_kernels_equal_the_libm_crate_bit_for_bit() {
    for regalloc in [RegAlloc::SinglePass, RegAlloc::Backtracking] {
        let compiler = Compiler::with_options(CompilerOptions {
            regalloc,
            inline_kernels: true,
            ..CompilerOptions::default()
        })
        .unwrap();
        let n = if regalloc == RegAlloc::SinglePass {
            N
        } else {
            N_OTHER
        };
        for (i, f) in LIBM.into_iter().enumerate() {
            let start = std::time::Instant::now();
            let t = check_kernel(&compiler, f, 0x6b65_726e + i as u64, n);
            assert!(t.checked >= n, "{f:?}: only {} inputs", t.checked);
            assert_eq!(
                t.mismatches, 0,
                "{f:?} ({regalloc:?}): {} of {} inputs differ from the crate, first (x, jit, crate) = {:?}",
                t.mismatches, t.checked, t.first
            );
            if regalloc == RegAlloc::SinglePass {
                eprintln!(
                    "{f:?}: {} inputs, 0 mismatches ({:.1} s); vs system libm: {} differ ({:.4} %), max {} ulp at {:e}, {} differ in class",
                    t.checked,
                    start.elapsed().as_secs_f64(),
                    t.differ,
                    100.0 * t.differ as f64 / t.checked as f64,
                    t.max_ulp,
                    t.max_ulp_at,
                    t.class_differ
                );
            }
        }
    }
}

#[test]
fn called_kernels_are_the_crate_too() {
    // With inlining off (the default) the JIT calls the crate's C entry points.
    let compiler = Compiler::with_options(CompilerOptions {
        inline_kernels: false,
        ..CompilerOptions::default()
    })
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for f in LIBM {
        let k = compiler.compile_kernel(f).unwrap();
        for _ in 0..10_000 {
            let x = input(f, &mut rng);
            assert_eq!(k.call(x).to_bits(), f.call(x).to_bits(), "{f:?}({x:e})");
        }
    }
}

#[test]
fn protected_operators_agree_at_their_thresholds() {
    // The operators as laws (clamp/guard + kernel), JIT against interpreter, bit for bit.
    for inline_kernels in [false, true] {
        let compiler = Compiler::with_options(CompilerOptions {
            inline_kernels,
            ..CompilerOptions::default()
        })
        .unwrap();
        operators_at_thresholds(&compiler);
    }
}

fn operators_at_thresholds(compiler: &Compiler) {
    let layout = InputLayout::sensors(1);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut edges = specials();
    for t in [700.0f64, 1e-3, 2f64.powi(20) * FRAC_PI_2] {
        let mut x = t;
        let mut y = t;
        for _ in 0..64 {
            x = x.next_up();
            y = y.next_down();
            edges.extend([x, y, -x, -y]);
        }
    }
    for op in ["sin", "cos", "exp", "log", "tanh"] {
        let e = Expr::parse(&format!("({op} S0)")).unwrap();
        let jit = compiler.compile(&e, &layout).unwrap();
        let interp = Interpreter::new(&e, &layout).unwrap();
        let (mut a, mut b) = ([0.0], [0.0]);
        let f = LIBM
            .into_iter()
            .find(|f| format!("{f:?}").to_lowercase() == op)
            .unwrap();
        let randoms = (0..200_000).map(|_| input(f, &mut rng));
        for x in edges.iter().copied().chain(randoms) {
            jit.eval(&[x], &mut a);
            interp.eval(&[x], &mut b);
            assert_eq!(a[0].to_bits(), b[0].to_bits(), "({op} {x:e})");
        }
    }
}
