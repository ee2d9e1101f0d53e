//! Every law of the vendored OpenMLC corpus (tests/data/openmlc-laws.txt, 21 252 laws) parses,
//! prints back to the same law, compiles, and agrees JIT vs interpreter bit for bit on inputs
//! that include every edge value.

mod common;

use common::{identical, same};
use mlc::gp::expr::Expr;
use mlc::gp::interp::Interpreter;
use mlc::jit::sample::EDGE_VALUES;
use mlc::jit::{Compiler, CompilerOptions};
use mlc::law::{InputLayout, Law};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CORPUS: &str = include_str!("data/openmlc-laws.txt");
const CORPUS_LAWS: usize = 21_252;
/// Laws per module: the corpus compiles as a few large batches.
const BATCH: usize = 1_000;

fn inputs() -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut v = EDGE_VALUES.to_vec();
    v.extend((0..24).map(|_| rng.random_range(-2.0..2.0)));
    v.extend((0..8).map(|_| rng.random_range(-1000.0..1000.0)));
    v
}

#[test]
fn every_corpus_law_parses_prints_compiles_and_agrees() {
    let mut laws = Vec::with_capacity(CORPUS_LAWS);
    for (line_no, line) in CORPUS.lines().enumerate() {
        let e = Expr::parse(line).unwrap_or_else(|err| panic!("line {}: {err}", line_no + 1));
        let printed = e.to_lisp();
        let back = Expr::parse(&printed)
            .unwrap_or_else(|err| panic!("line {}: reprint {printed:?}: {err}", line_no + 1));
        assert!(
            identical(&e, &back),
            "line {}: {line} -> {printed}",
            line_no + 1
        );
        assert_eq!(
            back.to_lisp(),
            printed,
            "line {}: printing is not stable",
            line_no + 1
        );
        laws.push(e);
    }
    assert_eq!(laws.len(), CORPUS_LAWS);

    // The corpus is single-sensor (see its README); a law needing more fails to compile here.
    let layout = InputLayout::sensors(1);
    let values = inputs();
    // The kernels called (the default) and inline: both must agree with the interpreter.
    for inline_kernels in [false, true] {
        let compiler = Compiler::with_options(CompilerOptions {
            inline_kernels,
            ..CompilerOptions::default()
        })
        .unwrap();
        check_corpus(&laws, &layout, &values, &compiler);
    }
}

fn check_corpus(laws: &[Expr], layout: &InputLayout, values: &[f64], compiler: &Compiler) {
    let mut pairs = 0usize;
    let mut x = vec![0.0; layout.len()];
    for (chunk_no, chunk) in laws.chunks(BATCH).enumerate() {
        let jits = compiler.compile_batch(chunk, layout).unwrap();
        for (k, (law, jit)) in chunk.iter().zip(&jits).enumerate() {
            let line = chunk_no * BATCH + k + 1;
            let interp = Interpreter::new(law, layout).unwrap();
            let reparsed = Interpreter::new(&Expr::parse(&law.to_lisp()).unwrap(), layout).unwrap();
            let mut a = vec![0.0; law.n_outputs()];
            let mut b = vec![0.0; law.n_outputs()];
            let mut c = vec![0.0; law.n_outputs()];
            for (i, &v) in values.iter().enumerate() {
                // Every input gets the value; with several inputs they also get different ones.
                for (j, slot) in x.iter_mut().enumerate() {
                    *slot = if j == 0 {
                        v
                    } else {
                        values[(i + j * 7) % values.len()]
                    };
                }
                jit.eval(&x, &mut a);
                interp.eval(&x, &mut b);
                reparsed.eval(&x, &mut c);
                for o in 0..a.len() {
                    assert!(
                        same(a[o], b[o]),
                        "line {line}: {law}: jit {:e} vs interpreter {:e} on {x:?}",
                        a[o],
                        b[o]
                    );
                    assert!(
                        same(b[o], c[o]),
                        "line {line}: reprinted law differs on {x:?}"
                    );
                }
                pairs += 1;
            }
        }
    }
    assert_eq!(pairs, CORPUS_LAWS * values.len());
    eprintln!(
        "{CORPUS_LAWS} corpus laws x {} inputs: 0 mismatches (kernels inline: {})",
        values.len(),
        compiler.options().inline_kernels
    );
}
