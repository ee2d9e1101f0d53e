//! JIT == interpreter, bit for bit (NaN-ness compared, not payloads), over random laws of depth
//! 1..=10 using every operator and every input kind, MIMO included, with inputs drawn often from
//! the edge values. The run itself checks that it covered what it claims (pairs, operators,
//! input kinds, MIMO, depths).

mod common;

use std::cell::{Cell, RefCell};
use std::collections::BTreeSet;

use common::{expr_strategy, input_strategy, layout_strategy, same};
use mlc::gp::expr::{Expr, NodeKind};
use mlc::gp::interp::Interpreter;
use mlc::gp::ops::ALL_OPS;
use mlc::jit::{Compiler, CompilerOptions, RegAlloc};
use mlc::law::{InputLayout, Law};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

const CASES: u32 = 160;
const LAWS_PER_CASE: usize = 16;
const INPUTS_PER_CASE: usize = 100;

/// Fixed by default so CI is reproducible; set MLC_PROPTEST_SEED to explore other streams.
fn seed() -> u64 {
    std::env::var("MLC_PROPTEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x6d6c_635f_6a69_7431)
}

#[derive(Debug, Clone)]
struct Case {
    layout: InputLayout,
    laws: Vec<Expr>,
    inputs: Vec<Vec<f64>>,
    /// Which compiler: 0 default; 1 without Cranelift's optimiser; 2 without constant folding;
    /// 3 backtracking allocator.
    variant: usize,
}

fn case_strategy() -> impl Strategy<Value = Case> {
    layout_strategy().prop_flat_map(|layout| {
        (
            prop::collection::vec(expr_strategy(layout), LAWS_PER_CASE),
            prop::collection::vec(
                prop::collection::vec(input_strategy(), layout.len()),
                INPUTS_PER_CASE,
            ),
            0..4usize,
        )
            .prop_map(move |(laws, inputs, variant)| Case {
                layout,
                laws,
                inputs,
                variant,
            })
    })
}

#[test]
fn jit_matches_interpreter_bit_for_bit() {
    let compilers = [
        Compiler::new().unwrap(),
        // opt_level speed: Cranelift's e-graph rewrites on top of the lowering's own must not
        // change a bit either.
        Compiler::with_options(CompilerOptions {
            optimize: true,
            ..CompilerOptions::default()
        })
        .unwrap(),
        // Folding off makes every operator meet constant operands in machine code too.
        Compiler::with_options(CompilerOptions {
            fold_constants: false,
            ..CompilerOptions::default()
        })
        .unwrap(),
        Compiler::with_options(CompilerOptions {
            regalloc: RegAlloc::Backtracking,
            ..CompilerOptions::default()
        })
        .unwrap(),
        // The kernels' inline translation (branches, cold out-of-line paths) inside laws.
        Compiler::with_options(CompilerOptions {
            inline_kernels: true,
            ..CompilerOptions::default()
        })
        .unwrap(),
    ];

    let pairs = Cell::new(0usize);
    let mimo = Cell::new(0usize);
    let ops_seen = RefCell::new(BTreeSet::new());
    let kinds_seen = RefCell::new(BTreeSet::new());
    let depths = RefCell::new(BTreeSet::new());

    let config = Config {
        cases: CASES,
        failure_persistence: None,
        ..Config::default()
    };
    let seed = seed();
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner =
        TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &bytes));

    let result = runner.run(&case_strategy(), |case| {
        let compiler = &compilers[case.variant];
        let jits = compiler
            .compile_batch(&case.laws, &case.layout)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        for (law, jit) in case.laws.iter().zip(&jits) {
            let interp = Interpreter::new(law, &case.layout)
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(jit.n_outputs(), law.n_outputs());
            prop_assert_eq!(jit.n_inputs(), case.layout.len());
            let mut a = vec![0.0; law.n_outputs()];
            let mut b = vec![0.0; law.n_outputs()];
            for x in &case.inputs {
                jit.eval(x, &mut a);
                interp.eval(x, &mut b);
                for k in 0..a.len() {
                    prop_assert!(
                        same(a[k], b[k]),
                        "law {} output {}: jit {:e} ({:#x}) vs interpreter {:e} ({:#x}) on inputs {:?} (compiler {:?})",
                        law, k, a[k], a[k].to_bits(), b[k], b[k].to_bits(), x, compiler.options()
                    );
                }
                pairs.set(pairs.get() + 1);
            }
            if law.n_outputs() > 1 {
                mimo.set(mimo.get() + 1);
            }
            depths.borrow_mut().insert(law.depth());
            for n in law.outputs().iter().flat_map(|t| t.nodes()) {
                match n.kind {
                    NodeKind::Op(op) => {
                        ops_seen.borrow_mut().insert(op);
                    }
                    NodeKind::Input(kind, _) => {
                        kinds_seen.borrow_mut().insert(kind);
                    }
                    NodeKind::Const(_) => {}
                }
            }
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("seed {seed}: {e}");
    }

    let pairs = pairs.get();
    assert!(pairs >= 100_000, "only {pairs} (law, input) pairs");
    assert!(mimo.get() > 0, "no MIMO law generated");
    assert_eq!(
        ops_seen.borrow().len(),
        ALL_OPS.len(),
        "operators: {:?}",
        ops_seen.borrow()
    );
    assert_eq!(
        kinds_seen.borrow().len(),
        4,
        "input kinds: {:?}",
        kinds_seen.borrow()
    );
    let depths = depths.borrow();
    assert_eq!(depths.first(), Some(&1), "depths: {depths:?}");
    assert_eq!(depths.last(), Some(&10), "depths: {depths:?}");
    eprintln!(
        "{pairs} (law, input) pairs, {} MIMO laws, depths {depths:?}, 0 mismatches",
        mimo.get()
    );
}

#[test]
fn raw_pointer_matches_eval() {
    let c = Compiler::new().unwrap();
    let e = Expr::parse("(root (+ S0 (sin H0)) (/ B0 F0))").unwrap();
    let layout = e.required_layout();
    let law = c.compile(&e, &layout).unwrap();
    let x = [0.25, -1.5, 1e-4, -0.0];
    let mut via_eval = [0.0; 2];
    let mut via_raw = [0.0; 2];
    law.eval(&x, &mut via_eval);
    // SAFETY: 4 inputs and 2 outputs as the layout says; `law` keeps the code alive.
    unsafe { (law.raw())(x.as_ptr(), via_raw.as_mut_ptr()) };
    assert_eq!(via_eval.map(f64::to_bits), via_raw.map(f64::to_bits));
    assert_eq!(via_eval[1], 1e-4 / -1e-3);
}
