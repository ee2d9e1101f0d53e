//! `mlc sysid --json --figures DIR`: every figure is written as a PNG chart and its data as CSV,
//! and the CSV holds the very numbers of the `--json` report of the same run (parsed back and
//! compared exactly; NaN in a CSV is null in the JSON); without a map J_model is null; bad flags
//! are named. The identification itself is tested in `tests/sysid.rs`.

use std::path::Path;

use serde_json::Value;

fn csv(dir: &Path, name: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("a header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|x| {
                    x.parse::<f64>()
                        .unwrap_or_else(|e| panic!("{name}: {x:?}: {e}"))
                })
                .collect()
        })
        .collect();
    (header, rows)
}

/// The CSV figures every run writes.
const CSVS: [&str; 7] = [
    "hankel_singular_values.csv",
    "impulse_response.csv",
    "errors.csv",
    "order_sweep.csv",
    "bode.csv",
    "j_model.csv",
    "prediction.csv",
];

/// `mlc sysid` on a small, fast identification (LS, x = 200 mm, 4 repeats, order 6, an observer
/// of order 8, 40 Markov parameters) with `extra` flags and its figures in `dir`: the JSON report.
fn small_sysid(dir: &Path, extra: &[&str]) -> Value {
    let _ = std::fs::remove_dir_all(dir);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args([
            "sysid",
            "--flow",
            "ls",
            "--x",
            "200",
            "--repeats",
            "4",
            "--order",
            "6",
            "--observer-order",
            "8",
            "--markov",
            "40",
        ])
        .args(extra)
        .args(["--json", "--quiet", "--figures"])
        .arg(dir)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON")
}

/// `mlc sysid` with the bad flags `args` fails, naming `what` on stderr.
fn refused(args: &[&str], what: &str) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mlc"))
        .arg("sysid")
        .args(args)
        .arg("--quiet")
        .output()
        .expect("runs");
    assert!(!out.status.success(), "{args:?} was accepted");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(what), "{args:?}: {err}");
}

/// A JSON number as the CSV writes it (null: NaN).
fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// `csv` (parsed exactly by Rust) against `json` (parsed by serde_json, whose default parser may
/// be one ulp off): the CSV value is sent through the same JSON text and parser first.
fn same(csv: f64, json: f64) -> bool {
    if csv.is_nan() || json.is_nan() {
        return csv.is_nan() && json.is_nan();
    }
    let through: f64 = serde_json::from_str(&serde_json::to_string(&csv).unwrap()).unwrap();
    through == json
}

fn assert_column(name: &str, col: &str, csv: &[f64], json: &[f64]) {
    assert_eq!(csv.len(), json.len(), "{name}: {col} length");
    for (k, (a, b)) in csv.iter().zip(json).enumerate() {
        assert!(same(*a, *b), "{name}: {col}[{k}]: CSV {a} vs JSON {b}");
    }
}

fn array(v: &Value) -> Vec<f64> {
    v.as_array().expect("an array").iter().map(num).collect()
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    assert!(
        b.len() > 4000,
        "{} has content ({} bytes)",
        path.display(),
        b.len()
    );
    (be(16), be(20))
}

#[test]
fn sysid_figures_are_pngs_and_csvs_of_the_json_numbers() {
    let dir = std::env::temp_dir().join(format!("mlc-cli-sysid-{}", std::process::id()));
    let v = small_sysid(&dir, &["--map-seeds", "1", "--probe", "7"]);

    for png in [
        "bode_magnitude.png",
        "bode_phase.png",
        "hankel_singular_values.png",
        "prediction_probe7.png",
        "errors.png",
        "j_model.png",
    ] {
        assert_eq!(png_size(&dir.join(png)), (1000, 560), "{png}");
    }

    // Hankel singular values.
    let (h, rows) = csv(&dir, "hankel_singular_values.csv");
    assert_eq!(h, ["k", "sigma", "sigma_rel"]);
    let sv = array(&v["hankel_singular_values"]);
    let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
    assert_column("hankel", "sigma", &col(1), &sv);
    let (_, exact) = csv(&dir, "hankel_singular_values.csv");
    // sigma_rel is sigma / sigma_1 of the exact values.
    for r in &exact {
        assert_eq!(r[2], r[1] / exact[0][1]);
    }

    // Bode: frequency, then magnitude and phase of every probe.
    let (h, rows) = csv(&dir, "bode.csv");
    assert_eq!(h.len(), 1 + 2 * 21);
    let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
    assert_column("bode", "f_hz", &col(0), &array(&v["bode"]["freq_hz"]));
    for p in [0, 7, 10, 20] {
        assert_eq!(h[1 + 2 * p], format!("mag_{p}"));
        assert_column(
            "bode",
            &h[1 + 2 * p],
            &col(1 + 2 * p),
            &array(&v["bode"]["magnitude"][p]),
        );
        assert_column(
            "bode",
            &h[2 + 2 * p],
            &col(2 + 2 * p),
            &array(&v["bode"]["phase_rad"][p]),
        );
    }

    // Errors per probe.
    let (h, rows) = csv(&dir, "errors.csv");
    let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
    for (i, key) in h.iter().enumerate().skip(1) {
        assert_column("errors", key, &col(i), &array(&v[key.as_str()]));
    }

    // J_model beside the map: every (f, dc) row.
    let (h, rows) = csv(&dir, "j_model.csv");
    assert_eq!(
        h,
        ["f", "dc", "j_model", "j_k_map", "j_w_map", "dropped_share"]
    );
    let points = v["j_model"].as_array().unwrap();
    assert_eq!(rows.len(), points.len());
    for (r, p) in rows.iter().zip(points) {
        for (i, key) in h.iter().enumerate() {
            assert!(
                same(r[i], num(&p[key.as_str()])),
                "j_model {key}: {} vs {}",
                r[i],
                p[key.as_str()]
            );
        }
    }
    assert!(
        rows.iter().all(|r| r[2].is_finite() && r[3].is_finite()),
        "a map was run: J_model and J_K are numbers"
    );

    // The held-out window of the reconstruction figure.
    let (h, rows) = csv(&dir, "prediction.csv");
    let w = &v["prediction_window"];
    let col = |i: usize| rows.iter().map(|r| r[i]).collect::<Vec<f64>>();
    assert_column("prediction", "command", &col(1), &array(&w["command"]));
    let p = 7;
    assert_eq!(h[2 + 2 * p], format!("measured_{p}"));
    assert_column(
        "prediction",
        "measured_7",
        &col(2 + 2 * p),
        &array(&w["measured"][p]),
    );
    assert_column(
        "prediction",
        "predicted_7",
        &col(3 + 2 * p),
        &array(&w["predicted"][p]),
    );
    let (t0, dt) = (num(&w["t0_s"]), num(&w["dt"]));
    for (k, r) in rows.iter().enumerate() {
        assert!(
            (r[0] - (t0 + k as f64 * dt)).abs() < 1e-9,
            "prediction t_s[{k}]"
        );
    }

    // The order sweep.
    let (h, rows) = csv(&dir, "order_sweep.csv");
    let sweep = v["order_sweep"].as_array().unwrap();
    assert_eq!(rows.len(), sweep.len());
    for (r, o) in rows.iter().zip(sweep) {
        for (i, key) in h.iter().enumerate() {
            assert!(same(r[i], num(&o[key.as_str()])), "order sweep {key}");
        }
    }

    // A probe outside the rake is refused before anything runs.
    refused(&["--probe", "21"], "--probe 21");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn without_a_map_j_model_is_null_and_bad_flags_are_named() {
    let dir = std::env::temp_dir().join(format!("mlc-cli-sysid-nomap-{}", std::process::id()));
    let v = small_sysid(&dir, &["--map-seeds", "0"]);
    assert_eq!(v["order"], 6);
    assert_eq!(v["request"]["repeats"], 4);
    assert_eq!(v["prediction_error"].as_array().map(Vec::len), Some(21));
    // Without a map there is no K_u: J_model is null, not a made-up number.
    assert!(v["k_u"].is_null() && v["j_model"][0]["j_model"].is_null());
    for f in CSVS {
        let (_, rows) = csv(&dir, f);
        assert!(rows.len() > 1, "{f}");
    }
    let (h, _) = csv(&dir, "bode.csv");
    assert_eq!(h.len(), 1 + 2 * 21);
    refused(&["--repeats", "1"], "repeats");
    std::fs::remove_dir_all(&dir).ok();
}
