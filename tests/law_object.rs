//! The law as a compiled object (`jit::emit_object`, `command.shared_object`): `law.o` linked
//! into `law.so` with the system's C compiler, loaded with `dlopen`, must give the reference
//! interpreter's bits on random laws of the paper's operator set (and of every operator) and on
//! inputs at the protected operators' thresholds. The allowed differences are documented: the
//! kernels' rare paths call the C library (sin/cos beyond 2^20 pi/2, exp below -708.39), which
//! may differ in the last bit; every mismatch seen must be a huge sin/cos argument. Also compiles and runs the C example of
//! docs/external-plant.md against an object.

use std::path::Path;
use std::time::{Duration, Instant};

use mlc::gp::expr::{Expr, NodeKind};
use mlc::gp::ops::{ALL_OPS, DIV_EPS, EXP_MAX, LOG_EPS, Op, PAPER_OPS};
use mlc::gp::{Interpreter, expr::Tree};
use mlc::jit::sample::{EDGE_VALUES, LawSampler};
use mlc::jit::{LAW_SYMBOL, emit_object};
use mlc::law::{InputLayout, Law};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::{TempDir, have_tool, same};

type LawFn = unsafe extern "C" fn(*const f64, *mut f64);

/// Where sin/cos leave the inline kernel for the C library (the crate's `|x| >= 2^20 pi/2`,
/// taken a little lower so rounding at the border counts as beyond).
const HUGE_TRIG: f64 = 1.647e6;

/// `law.o` and `law.so` for `expr` in `dir`, named by `tag`; the compile and the link time.
fn build_so(dir: &Path, tag: &str, expr: &Expr, layout: &InputLayout) -> (Duration, Duration) {
    let t = Instant::now();
    let o = emit_object(expr, layout).unwrap();
    std::fs::write(dir.join(format!("{tag}.o")), &o.bytes).unwrap();
    let compile = t.elapsed();
    let t = Instant::now();
    mlc::campaign::command::link_shared_library(
        "cc",
        dir,
        &format!("{tag}.o"),
        &format!("{tag}.so"),
    )
    .unwrap();
    (compile, t.elapsed())
}

/// Inputs: the edge values, values at and beside every protected threshold, ordinary and wide
/// ones, and arbitrary bits.
fn input(rng: &mut ChaCha8Rng) -> f64 {
    let thresholds = [DIV_EPS, LOG_EPS, EXP_MAX];
    match rng.random_range(0..6) {
        0 => EDGE_VALUES[rng.random_range(0..EDGE_VALUES.len())],
        1 => {
            let t = thresholds[rng.random_range(0..thresholds.len())];
            let ulps: i64 = rng.random_range(-3..=3);
            let v = f64::from_bits((t.to_bits() as i64 + ulps) as u64);
            if rng.random_bool(0.5) { -v } else { v }
        }
        2 => rng.random_range(-2.0..2.0),
        3 => rng.random_range(-800.0..800.0),
        4 => f64::from_bits(rng.random::<u64>()),
        _ => rng.random_range(-1e-2..1e-2),
    }
}

/// Whether some sin/cos of `expr` meets a finite argument beyond [`HUGE_TRIG`] at `x`.
fn meets_huge_trig(expr: &Expr, layout: &InputLayout, x: &[f64]) -> bool {
    expr.outputs().iter().any(|t: &Tree| {
        t.nodes().iter().enumerate().any(|(i, n)| {
            if !matches!(n.kind, NodeKind::Op(Op::Sin | Op::Cos)) {
                return false;
            }
            let Some(c) = t.children(i).next() else {
                return false;
            };
            let arg = Expr::new(vec![t.subtree_tree(c)]);
            let mut out = [0.0];
            Interpreter::new(&arg, layout).unwrap().eval(x, &mut out);
            out[0].is_finite() && out[0].abs() >= HUGE_TRIG
        })
    })
}

#[test]
fn law_so_matches_the_interpreter_bit_for_bit() {
    if !have_tool("cc") {
        return;
    }
    let dir = TempDir::new("so");
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    let (mut pairs, mut exact, mut huge, mut laws) = (0u64, 0u64, 0u64, 0usize);
    let (mut compile_times, mut link_times) = (Vec::new(), Vec::new());
    for (set, n_laws) in [(&PAPER_OPS[..], 120usize), (&ALL_OPS[..], 60)] {
        let mut sampler = LawSampler::new(set, 3);
        sampler.layout.harmonics = 1;
        sampler.layout.filtered = 1;
        let layout = sampler.layout;
        for k in 0..n_laws {
            let size = sampler.feasible_size(1 + rng.random_range(0..40));
            let expr = sampler.expr(&mut rng, size, 1 + k % 2);
            let tag = format!("law{laws}");
            laws += 1;
            let (c, l) = build_so(&dir.0, &tag, &expr, &layout);
            compile_times.push(c);
            link_times.push(l);
            // SAFETY: the library is ours, just linked; `law` has the LawFn signature and reads
            // `layout.len()` inputs, writes `n_outputs` outputs (the buffers below).
            let lib = unsafe { libloading::Library::new(dir.path(&format!("{tag}.so"))) }.unwrap();
            let f: libloading::Symbol<LawFn> = unsafe { lib.get(LAW_SYMBOL.as_bytes()) }.unwrap();
            let interp = Interpreter::new(&expr, &layout).unwrap();
            let mut x = vec![0.0; layout.len()];
            let (mut a, mut b) = (vec![0.0; expr.n_outputs()], vec![0.0; expr.n_outputs()]);
            for _ in 0..300 {
                x.iter_mut().for_each(|v| *v = input(&mut rng));
                unsafe { f(x.as_ptr(), a.as_mut_ptr()) };
                interp.eval(&x, &mut b);
                pairs += 1;
                if a.iter().zip(&b).all(|(p, q)| same(*p, *q)) {
                    exact += 1;
                } else {
                    assert!(
                        meets_huge_trig(&expr, &layout, &x),
                        "law {expr} at {x:?}: object {a:?}, interpreter {b:?}"
                    );
                    huge += 1;
                }
            }
        }
    }
    compile_times.sort();
    link_times.sort();
    let p = |v: &[Duration], q: usize| v[(v.len() - 1) * q / 100];
    eprintln!(
        "{laws} laws, {pairs} (law, input) pairs: {exact} bit-identical, {huge} differ where \
         sin/cos met |x| >= 2^20 pi/2 (C library); per law: object p50 {:?} p90 {:?}, \
         cc -shared p50 {:?} p90 {:?}",
        p(&compile_times, 50),
        p(&compile_times, 90),
        p(&link_times, 50),
        p(&link_times, 90)
    );
    assert!(exact >= pairs * 99 / 100, "{exact} of {pairs}");
}

#[test]
fn objects_are_self_contained_but_for_the_c_library() {
    let layout = InputLayout::sensors(2);
    let e = Expr::parse("(+ (* S0 S1) (tanh (/ S1 S0)))").unwrap();
    assert!(emit_object(&e, &layout).unwrap().imports.is_empty());
    // exp's and log's cold paths (results below the normal range, NaN, inf) are the C
    // library's too.
    let e = Expr::parse("(+ (exp (log S0)) (tanh (/ S1 S0)))").unwrap();
    assert_eq!(emit_object(&e, &layout).unwrap().imports, ["exp", "log"]);
    let e = Expr::parse("(* (cos S0) (sin S1))").unwrap();
    assert_eq!(emit_object(&e, &layout).unwrap().imports, ["cos", "sin"]);
}

/// The C example in docs/external-plant.md, between its markers.
fn doc_example() -> String {
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/docs/external-plant.md"
    ))
    .unwrap();
    let start = doc.find("```c\n").expect("the doc has a C example");
    let body = &doc[start + 5..];
    body[..body.find("```").unwrap()].to_string()
}

#[test]
fn the_documented_c_example_links_the_object_and_runs() {
    if !have_tool("cc") {
        return;
    }
    let dir = TempDir::new("doc");
    std::fs::write(dir.path("plant.c"), doc_example()).unwrap();
    // The example's law: its two sensors, as the doc's request would say.
    let layout = InputLayout::sensors(2);
    let e = Expr::parse("(- (* 0.5 S0) (sin (/ S1 S0)))").unwrap();
    std::fs::write(dir.path("law.o"), emit_object(&e, &layout).unwrap().bytes).unwrap();
    let st = std::process::Command::new("cc")
        .args(["-O2", "-o", "plant", "plant.c", "law.o", "-lm"])
        .current_dir(&dir.0)
        .status()
        .unwrap();
    assert!(st.success());
    let out = std::process::Command::new(dir.path("plant"))
        .output()
        .unwrap();
    assert!(out.status.success());
    // The example prints the law's output for each of its sensor pairs, as %.17g.
    let text = String::from_utf8(out.stdout).unwrap();
    let interp = Interpreter::new(&e, &layout).unwrap();
    let mut n = 0;
    for line in text.lines() {
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|w| w.parse().unwrap())
            .collect();
        let mut b = [0.0];
        interp.eval(&v[..2], &mut b);
        assert!(same(v[2], b[0]), "{line}: interpreter {}", b[0]);
        n += 1;
    }
    assert!(n >= 3, "{text}");
}
