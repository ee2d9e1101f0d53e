//! The C and Python forms of a law (`Expr::to_code`, the request's `law.c` / `law.python`)
//! against the reference interpreter. They call the system's libm for sin, cos, exp, log and
//! tanh where the interpreter calls the `libm` crate, so the claims are, and are checked as:
//! - laws without those five (arithmetic, protected division, abs, sqrt, heaviside) give the
//!   interpreter's bits in C and in Python;
//! - each protected operator at and within a few ulp of its threshold (division's 1e-3, log's
//!   1e-3, exp's 700) takes the interpreter's branch: at most 1 ulp from it (the kernel's own
//!   difference), never another class (NaN, infinite, finite);
//! - C and Python give each other's bits on every law (both call the same libm);
//! - on random laws of every operator the share of bit-identical outputs, of outputs within 4
//!   ulp and of outputs of another class are measured, printed and bounded (a flipped branch
//!   downstream of a 1-ulp kernel difference can move an output arbitrarily, so no ulp bound
//!   holds for every output).
//!
//! On CI (`CI=true`) a missing cc or python3 fails the tests.

use std::fmt::Write as _;
use std::io::Write as _;
use std::process::{Command, Stdio};

use mlc::gp::Interpreter;
use mlc::gp::expr::{Expr, Lang, code_prelude};
use mlc::gp::ops::{ALL_OPS, DIV_EPS, EXP_MAX, LOG_EPS, Op};
use mlc::jit::sample::{EDGE_VALUES, LawSampler};
use mlc::law::{InputLayout, Law};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod common;
use common::{TempDir, have_tool, same};

/// How the printed C must be compiled to compute what it says (docs/external-plant.md).
const C_FLAGS: [&str; 3] = ["-O2", "-ffp-contract=off", "-fno-builtin"];

/// One batch of laws over one layout and the inputs to run each on.
struct Case {
    laws: Vec<Expr>,
    layout: InputLayout,
    /// (law index, inputs)
    rows: Vec<(usize, Vec<f64>)>,
}

fn stdin_text(case: &Case) -> String {
    let mut s = String::new();
    for (k, x) in &case.rows {
        let _ = write!(s, "{k}");
        for v in x {
            let _ = write!(s, " {:x}", v.to_bits());
        }
        s.push('\n');
    }
    s
}

fn c_program(case: &Case) -> String {
    let mut s = code_prelude(Lang::C);
    s.push_str("#include <stdio.h>\n#include <string.h>\n#include <stdint.h>\n");
    for (k, e) in case.laws.iter().enumerate() {
        let _ = writeln!(s, "static void law_{k}(const double *x, double *out) {{");
        for (j, c) in e.to_code(&case.layout).iter().enumerate() {
            let _ = writeln!(s, "    out[{j}] = {c};");
        }
        s.push_str("}\n");
    }
    let n = case.layout.len();
    let _ = writeln!(
        s,
        "int main(void) {{\n    int k; double x[{n}], out[4]; uint64_t b;\n    \
         while (scanf(\"%d\", &k) == 1) {{\n        \
         for (int i = 0; i < {n}; i++) {{ if (scanf(\"%llx\", (unsigned long long *)&b) != 1) return 2; memcpy(&x[i], &b, 8); }}\n        \
         int m = 0;\n        switch (k) {{"
    );
    for (k, e) in case.laws.iter().enumerate() {
        let _ = writeln!(
            s,
            "        case {k}: law_{k}(x, out); m = {}; break;",
            e.n_outputs()
        );
    }
    s.push_str(
        "        default: return 3;\n        }\n        \
         for (int j = 0; j < m; j++) { memcpy(&b, &out[j], 8); printf(j ? \" %llx\" : \"%llx\", (unsigned long long)b); }\n        \
         printf(\"\\n\");\n    }\n    return 0;\n}\n",
    );
    s
}

fn python_program(case: &Case) -> String {
    let mut s = code_prelude(Lang::Python);
    s.push_str("import struct, sys\n");
    for (k, e) in case.laws.iter().enumerate() {
        let _ = writeln!(
            s,
            "def law_{k}(x): return [{}]",
            e.to_code(&case.layout).join(", ")
        );
    }
    let names: Vec<String> = (0..case.laws.len()).map(|k| format!("law_{k}")).collect();
    let _ = writeln!(s, "LAWS = [{}]", names.join(", "));
    s.push_str(
        "def f(t): return struct.unpack('<d', struct.pack('<Q', int(t, 16)))[0]\n\
         def h(v): return '%x' % struct.unpack('<Q', struct.pack('<d', v))[0]\n\
         out = []\n\
         for line in sys.stdin:\n    \
             t = line.split()\n    \
             out.append(' '.join(h(v) for v in LAWS[int(t[0])]([f(w) for w in t[1:]])))\n\
         sys.stdout.write('\\n'.join(out) + '\\n')\n",
    );
    s
}

fn run(program: &[&str], dir: &std::path::Path, input: &str) -> Vec<Vec<f64>> {
    let mut child = Command::new(program[0])
        .args(&program[1..])
        .current_dir(dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let text = input.to_string();
    let feeder = std::thread::spawn(move || stdin.write_all(text.as_bytes()));
    let out = child.wait_with_output().unwrap();
    feeder.join().unwrap().unwrap();
    assert!(out.status.success(), "{program:?}: {}", out.status);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            l.split_whitespace()
                .map(|w| f64::from_bits(u64::from_str_radix(w, 16).unwrap()))
                .collect()
        })
        .collect()
}

/// Each row's outputs.
type Outputs = Vec<Vec<f64>>;

/// The interpreter's, C's and Python's outputs of every row.
fn evaluate(case: &Case, tag: &str) -> Option<[Outputs; 3]> {
    if !have_tool("cc") || !have_tool("python3") {
        return None;
    }
    let dir = TempDir::new(tag);
    std::fs::write(dir.path("laws.c"), c_program(case)).unwrap();
    std::fs::write(dir.path("laws.py"), python_program(case)).unwrap();
    // No contraction into fused multiply-adds (the interpreter rounds every operation), and no
    // folding of sin(0.24) at compile time (GCC folds it correctly rounded, the run-time libm
    // may not: C would then differ from Python, which calls the libm).
    let st = Command::new("cc")
        .args(C_FLAGS)
        .args(["-o", "laws", "laws.c", "-lm"])
        .current_dir(&dir.0)
        .status()
        .unwrap();
    assert!(st.success(), "cc failed on the printed laws");
    let input = stdin_text(case);
    let c = run(&[dir.path("laws").to_str().unwrap()], &dir.0, &input);
    let py = run(&["python3", "laws.py"], &dir.0, &input);
    let interp: Vec<Vec<f64>> = case
        .rows
        .iter()
        .map(|(k, x)| {
            let e = &case.laws[*k];
            let mut out = vec![0.0; e.n_outputs()];
            Interpreter::new(e, &case.layout).unwrap().eval(x, &mut out);
            out
        })
        .collect();
    assert_eq!(c.len(), case.rows.len());
    assert_eq!(py.len(), case.rows.len());
    Some([interp, c, py])
}

/// Distance in units in the last place between two finite doubles (sign-magnitude order).
fn ulps(a: f64, b: f64) -> u64 {
    let key = |x: f64| {
        let b = x.to_bits() as i64;
        if b < 0 { i64::MIN - b } else { b }
    };
    key(a).abs_diff(key(b))
}

fn class(x: f64) -> u8 {
    if x.is_nan() {
        0
    } else if x.is_infinite() {
        1
    } else {
        2
    }
}

fn input(rng: &mut ChaCha8Rng) -> f64 {
    match rng.random_range(0..5) {
        0 => EDGE_VALUES[rng.random_range(0..EDGE_VALUES.len())],
        1 => rng.random_range(-2.0..2.0),
        2 => rng.random_range(-800.0..800.0),
        3 => f64::from_bits(rng.random::<u64>()),
        _ => rng.random_range(-1e-2..1e-2),
    }
}

fn random_case(ops: &[Op], seed: u64, n_laws: usize, rows_per_law: usize) -> Case {
    let sampler = LawSampler::new(ops, 3);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let laws: Vec<Expr> = (0..n_laws)
        .map(|k| {
            let size = sampler.feasible_size(1 + rng.random_range(0..40));
            sampler.expr(&mut rng, size, 1 + k % 2)
        })
        .collect();
    let mut rows = Vec::new();
    for k in 0..n_laws {
        for _ in 0..rows_per_law {
            rows.push((k, (0..3).map(|_| input(&mut rng)).collect()));
        }
    }
    Case {
        laws,
        layout: sampler.layout,
        rows,
    }
}

#[test]
fn laws_without_transcendentals_are_exact_in_c_and_python() {
    let ops = [
        Op::Add,
        Op::Sub,
        Op::Mul,
        Op::Div,
        Op::Abs,
        Op::Sqrt,
        Op::Heaviside,
    ];
    let case = random_case(&ops, 1, 200, 100);
    let Some([interp, c, py]) = evaluate(&case, "exact") else {
        return;
    };
    for (i, (want, (c, py))) in interp.iter().zip(c.iter().zip(&py)).enumerate() {
        let (k, x) = &case.rows[i];
        for j in 0..want.len() {
            assert!(
                same(want[j], c[j]) && same(want[j], py[j]),
                "{} at {x:?}: interpreter {}, C {}, Python {}",
                case.laws[*k],
                want[j],
                c[j],
                py[j]
            );
        }
    }
}

#[test]
fn protected_operators_take_the_interpreters_branch_at_their_thresholds() {
    let layout = InputLayout::sensors(2);
    let laws: Vec<Expr> = ["(/ S0 S1)", "(log S0)", "(exp S0)"]
        .iter()
        .map(|s| Expr::parse_with_layout(s, &layout).unwrap())
        .collect();
    let around = |t: f64| -> Vec<f64> {
        let mut v = Vec::new();
        for d in -4i64..=4 {
            let x = f64::from_bits((t.to_bits() as i64 + d) as u64);
            v.push(x);
            v.push(-x);
        }
        v
    };
    let mut rows = Vec::new();
    let specials = [
        0.0,
        -0.0,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1.0,
        -1.0,
    ];
    for b in around(DIV_EPS).into_iter().chain(specials) {
        for a in [1.0, -3.5, 0.0, 1e300, f64::NAN] {
            rows.push((0, vec![a, b]));
        }
    }
    for x in around(LOG_EPS).into_iter().chain(specials) {
        rows.push((1, vec![x, 0.0]));
    }
    for x in around(EXP_MAX)
        .into_iter()
        .chain(specials)
        .chain([710.0, 1e300])
    {
        rows.push((2, vec![x, 0.0]));
    }
    let case = Case { laws, layout, rows };
    let Some([interp, c, py]) = evaluate(&case, "thresholds") else {
        return;
    };
    let mut worst = 0;
    for (i, want) in interp.iter().enumerate() {
        let (k, x) = &case.rows[i];
        for got in [c[i][0], py[i][0]] {
            let w = want[0];
            assert_eq!(
                class(w),
                class(got),
                "{} at {x:?}: {w} vs {got}",
                case.laws[*k]
            );
            if class(w) == 2 {
                let d = ulps(w, got);
                worst = worst.max(d);
                assert!(d <= 1, "{} at {x:?}: {w} vs {got} ({d} ulp)", case.laws[*k]);
            } else {
                assert!(same(w, got) || w.is_nan());
            }
        }
    }
    eprintln!(
        "thresholds: {} rows, largest difference {worst} ulp",
        case.rows.len()
    );
}

#[test]
fn random_laws_of_every_operator_measured_against_the_interpreter() {
    let case = random_case(&ALL_OPS, 2, 200, 100);
    let Some([interp, c, py]) = evaluate(&case, "all") else {
        return;
    };
    let (mut n, mut exact, mut class_differs, mut worst) = (0u64, 0u64, 0u64, 0u64);
    let mut within_4 = 0u64;
    for (i, want) in interp.iter().enumerate() {
        for j in 0..want.len() {
            // C and Python call the same libm: the same bits.
            assert!(
                same(c[i][j], py[i][j]),
                "{} at {:?}: C {} vs Python {}",
                case.laws[case.rows[i].0],
                case.rows[i].1,
                c[i][j],
                py[i][j]
            );
            n += 1;
            let (w, g) = (want[j], c[i][j]);
            if same(w, g) {
                exact += 1;
                within_4 += 1;
            } else if class(w) != class(g) {
                class_differs += 1;
            } else if class(w) == 2 {
                let d = ulps(w, g);
                worst = worst.max(d);
                within_4 += u64::from(d <= 4);
            }
        }
    }
    eprintln!(
        "every operator: {n} outputs, {exact} bit-identical ({:.2} %), {within_4} within 4 ulp, \
         {class_differs} of another class (NaN/inf/finite), largest finite difference {worst} ulp",
        100.0 * exact as f64 / n as f64
    );
    // Measured here (glibc 2.36, seed 2): 87.1 % bit-identical, 97.9 % within 4 ulp, no class
    // difference. A printer bug (a wrong operand order, a missing guard) breaks far more.
    assert!(exact * 100 >= n * 80, "{exact} of {n} bit-identical");
    assert!(within_4 * 100 >= n * 95, "{within_4} of {n} within 4 ulp");
    assert!(
        class_differs * 1000 <= n,
        "{class_differs} of {n} of another class"
    );
}
