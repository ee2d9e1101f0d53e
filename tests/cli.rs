//! The `mlc eval` and `mlc bench` commands, run as a user runs them.

use std::process::{Command, Output};

use serde_json::Value;

fn mlc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run mlc")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn eval_prints_infix_and_both_outputs() {
    let o = mlc(&["eval", "(+ (* 0.5 S0) (sin S1))", "--inputs", "2,0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("0.5 * S0 + sin(S1)"), "{out}");
    let row = out
        .lines()
        .find(|l| l.starts_with("b0"))
        .expect("an output row");
    assert_eq!(row.split_whitespace().collect::<Vec<_>>(), ["b0", "1", "1"]);
}

#[test]
fn eval_json_has_the_documented_keys_and_non_finite_strings() {
    let o = mlc(&[
        "eval",
        "(root (/ S0 S1) (log H0) (* (* S0 1e300) 1e300))",
        "--inputs",
        "-0.5,0,nan",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(
        v["lisp"],
        "(root (/ S0 S1) (log H0) (* (* S0 1e300) 1e300))"
    );
    assert_eq!(
        v["infix"],
        "b0 = S0 / S1; b1 = log(H0); b2 = S0 * 1e300 * 1e300"
    );
    for side in ["jit", "interp"] {
        assert_eq!(v[side][0], -500.0, "{v}");
        assert_eq!(v[side][1], "NaN", "{v}");
        assert_eq!(v[side][2], "-inf", "{v}");
    }
    assert_eq!(v["agree"], true);
}

#[test]
fn eval_rejects_a_bad_law_with_the_column_marked() {
    let o = mlc(&["eval", "(+ S0 (foo S1))", "--inputs", "1,2"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("column 8: unknown operator 'foo'"), "{err}");
    assert!(err.contains("  (+ S0 (foo S1))\n         ^"), "{err}");
}

#[test]
fn eval_checks_the_input_count_and_explicit_layout() {
    let o = mlc(&["eval", "(+ S0 S1)", "--inputs", "1"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("expects 2 input(s) (S0..S1), got 1"),
        "{}",
        stderr(&o)
    );

    let o = mlc(&["eval", "(+ S0 H0)", "--sensors", "1", "--inputs", "1"]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("input H0 out of range"),
        "{}",
        stderr(&o)
    );

    // An explicit layout may be larger than what the law uses: H0 sits after three sensors.
    let o = mlc(&[
        "eval",
        "(- H0 S0)",
        "--sensors",
        "3",
        "--harmonics",
        "1",
        "--inputs",
        "1,2,3,10",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    assert_eq!(v["jit"][0], 9.0);
}

#[test]
fn bench_reports_rows_for_a_law_file() {
    let dir = std::env::temp_dir().join(format!("mlc-cli-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("laws.txt");
    std::fs::write(
        &file,
        "# two laws\n(+ S0 (* 0.5 S1))\n\n(root (sin S0) (exp S1))\n",
    )
    .unwrap();
    let o = mlc(&[
        "bench",
        "--laws",
        file.to_str().unwrap(),
        "--json",
        "--calls",
        "2000",
    ]);
    std::fs::remove_dir_all(&dir).ok();
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    let rows = v.as_array().expect("a list of rows");
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(r["set"], "laws.txt");
    assert_eq!(r["nodes"], 4.5); // (5 + 2 + 2) / 2
    for key in [
        "jit_ns",
        "interp_ns",
        "ratio",
        "compile_p50_us",
        "compile_p99_us",
        "compile_cpu_p50_us",
    ] {
        assert!(r[key].as_f64().is_some_and(|x| x > 0.0), "{key}: {r}");
    }
}

#[test]
fn bench_rejects_a_bad_law_file_line() {
    let dir = std::env::temp_dir().join(format!("mlc-cli-badbench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.txt");
    std::fs::write(&file, "(+ S0 S1)\n(sin (* S0 0.5)\n").unwrap();
    let o = mlc(&["bench", "--laws", file.to_str().unwrap()]);
    std::fs::remove_dir_all(&dir).ok();
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("bad.txt:2: column 1: unbalanced parenthesis"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bench_gp_reports_breeding_for_100_and_1000_and_recovery() {
    let o = mlc(&["bench", "gp", "--json", "--samples", "2", "--recovery", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: Value = serde_json::from_str(&stdout(&o)).expect("JSON");
    let rows = v["breeding"].as_array().expect("a list of rows");
    assert_eq!(
        rows.iter()
            .map(|r| r["population"].as_u64())
            .collect::<Vec<_>>(),
        [Some(100), Some(1000)]
    );
    for r in rows {
        assert_eq!(r["samples"], 2);
        let (lo, med, hi) = (
            r["min_us"].as_f64().unwrap(),
            r["median_us"].as_f64().unwrap(),
            r["max_us"].as_f64().unwrap(),
        );
        assert!(0.0 < lo && lo <= med && med <= hi, "{r}");
    }
    let rec = &v["recovery"];
    assert_eq!(rec["seeds"], 2);
    let hits = rec["recovered"].as_u64().expect("a count");
    assert!(hits <= 2);
    assert_eq!(rec["rate"].as_f64(), Some(hits as f64 / 2.0));
    // `mlc bench`'s own flags belong to the JIT mode.
    assert!(!mlc(&["bench", "--json", "gp"]).status.success());
}
