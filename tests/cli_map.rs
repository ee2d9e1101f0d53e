//! `mlc map` end to end: JSON shape, and clear errors for bad input.

use std::process::Command;

fn mlc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(args)
        .output()
        .expect("run mlc")
}

#[test]
fn map_json_has_points_and_optima() {
    let out = mlc(&["map", "--flow", "ls", "--x", "200", "--seed", "3", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let pts = v["points"].as_array().unwrap();
    assert_eq!(pts.len(), 240);
    for key in ["f", "dc", "j_k", "j_w", "c_mu"] {
        assert!(pts[0][key].is_number(), "{key}");
        assert!(
            v["best_k"][key].is_number()
                && v["best_w"][key].is_number()
                && v["min_k"][key].is_number()
        );
    }
    let best = v["best_k"]["j_k"].as_f64().unwrap();
    assert!(pts.iter().all(|p| p["j_k"].as_f64().unwrap() <= best));
}

#[test]
fn bad_input_gives_clear_errors() {
    let out = mlc(&["map", "--flow", "transonic"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown flow condition") && err.contains("\"ls\""),
        "{err}"
    );
    let out = mlc(&["map", "--x", "-5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--x = -5"));
    let out = mlc(&["map", "--x", "0"]);
    assert!(!out.status.success());
}
