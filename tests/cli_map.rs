//! `mlc map` end to end: JSON shape, and clear errors for bad input.

use std::process::Command;

fn mlc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(args)
        .output()
        .expect("run mlc")
}

/// `mlc ARGS` that must succeed, its stdout parsed as JSON.
fn json(args: &[&str]) -> serde_json::Value {
    let out = mlc(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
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
    // The table of the same map names J_W's minimum and how many points are below 1 (the
    // table's row "J_W > 1 everywhere"), counted as the JSON's points give them.
    let below = pts
        .iter()
        .filter(|p| p["j_w"].as_f64().unwrap() < 1.0)
        .count();
    let table = mlc(&["map", "--flow", "ls", "--x", "200", "--seed", "3"]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains(&format!("({below} of 240 points below 1)")),
        "{text}"
    );
    assert!(text.contains("one noise seed"), "{text}");
    // At LS, 200 mm the map is also scored against the calibration table, on the same points.
    assert!(
        text.contains("the calibration table of docs/plant.md"),
        "{text}"
    );
    let table = &v["calibration_table"];
    let min_w = pts
        .iter()
        .map(|p| p["j_w"].as_f64().unwrap())
        .fold(f64::INFINITY, f64::min);
    assert_eq!(table["jw_min"].as_f64(), Some(min_w));
    assert_eq!(table["jk_max"], v["best_k"]["j_k"]);
    assert_eq!(table["jw_min_each"].as_array().map(|a| a.len()), Some(1));
}

/// Elsewhere the table does not apply: the map has no calibration table.
#[test]
fn map_elsewhere_has_no_calibration_table() {
    let out = mlc(&["map", "--flow", "ls", "--x", "500", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["points"].is_array() && v.get("calibration_table").is_none());
    let hs = mlc(&["map", "--flow", "hs", "--x", "200"]);
    let text = String::from_utf8_lossy(&hs.stdout);
    assert!(
        hs.status.success() && text.contains("open-loop map"),
        "{text}"
    );
    assert!(!text.contains("calibration table"), "{text}");
}

/// With several seeds the table also reads its rows over every point on each seed's own map:
/// the smallest J_W of each equals that seed's single map's.
#[test]
fn map_of_several_seeds_reads_each_seed_map() {
    let both = json(&["map", "--seed", "4", "--seeds", "2", "--json"]);
    let each: Vec<f64> = ["4", "5"]
        .iter()
        .map(|s| {
            json(&["map", "--seed", s, "--json"])["calibration_table"]["jw_min"]
                .as_f64()
                .unwrap()
        })
        .collect();
    let table = &both["calibration_table"];
    let read: Vec<f64> = table["jw_min_each"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(read, each);
    // The mean map's own minimum is not below the smallest of the seeds' minima.
    assert!(table["jw_min"].as_f64().unwrap() >= each[0].min(each[1]));
    let text = mlc(&["map", "--seed", "4", "--seeds", "2"]);
    let text = String::from_utf8_lossy(&text.stdout);
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("on each seed's map"))
        .collect();
    assert_eq!(rows.len(), 2, "{text}");
    assert!(rows.iter().all(|l| l.contains(" of 2 ")), "{text}");
    // One seed: its map is the mean map, and the per-seed rows are left out.
    let one = mlc(&["map", "--seed", "4"]);
    assert!(!String::from_utf8_lossy(&one.stdout).contains("on each seed's map"));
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
    // A custom flow names the field at fault, by position, or the range it breaks.
    let out = mlc(&["map", "--flow", "6,fast,0.8"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("field 2 (u2, m/s)") && err.contains("\"fast\""),
        "{err}"
    );
    let out = mlc(&["map", "--flow", "6,7,0.8"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("u2 = 7") && err.contains("u2 < u1"), "{err}");
    let out = mlc(&["law", "(- S3 0.1)", "--flow", "6,1.5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("U1,U2,THETA_MM") && err.contains("got 2"),
        "{err}"
    );
    let out = mlc(&["map", "--flow", "6,1.5,60"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("theta (field 3, mm) = 60") && err.contains("< 50 mm"),
        "{err}"
    );
    let out = mlc(&["map", "--x", "-5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--x = -5"));
    let out = mlc(&["map", "--x", "0"]);
    assert!(!out.status.success());
}

/// `--constants FILE` scores another calibration: the shipped constants written to a file give
/// the shipped map exactly; a malformed or missing file is a clear error naming it.
#[test]
fn map_with_a_constants_file() {
    let dir = std::env::temp_dir().join(format!("mlc-cli-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("shipped.json");
    let shipped = mlc::sim::mixing_layer::MlConstants::default();
    std::fs::write(&file, serde_json::to_string(&shipped).unwrap()).unwrap();
    let path = file.to_str().unwrap();
    let a = mlc(&["map", "--x", "500", "--json"]);
    let b = mlc(&["map", "--x", "500", "--json", "--constants", path]);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    assert_eq!(a.stdout, b.stdout);
    // Another constant set gives another map.
    let mut other = shipped;
    other.kappa_p *= 0.5;
    std::fs::write(&file, serde_json::to_string(&other).unwrap()).unwrap();
    let c = mlc(&["map", "--x", "500", "--json", "--constants", path]);
    assert!(c.status.success());
    assert_ne!(a.stdout, c.stdout);
    // A file that is not a set of constants fails, and the error names the file and the fault.
    let rejected = |contents: &str| {
        std::fs::write(&file, contents).unwrap();
        let out = mlc(&["map", "--constants", path]);
        assert!(!out.status.success(), "accepted: {contents}");
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(err.contains("shipped.json"), "{err}");
        err
    };
    let err = rejected("{\"mu\": \"high\"}");
    assert!(err.contains("`mu` must be a number"), "{err}");
    // A misspelt constant is named, not ignored; a missing one too.
    let mut text = serde_json::to_value(shipped).unwrap();
    let mu = text.as_object_mut().unwrap().remove("mu").unwrap();
    let err = rejected(&text.to_string());
    assert!(err.contains("`mu` is missing"), "{err}");
    text.as_object_mut().unwrap().insert("mu_".into(), mu);
    let err = rejected(&text.to_string());
    assert!(err.contains("unknown constant `mu_`"), "{err}");
    let err = rejected("{\"mu\": 1.0,");
    assert!(
        err.contains("not valid JSON") && err.contains("column"),
        "{err}"
    );
    let missing = mlc(&["map", "--constants", "/nonexistent/c.json"]);
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/nonexistent/c.json"));
    std::fs::remove_dir_all(&dir).ok();
}

/// `--seeds N` is the point-by-point mean of the maps of seeds `seed .. seed + N - 1`, with the
/// optima of the mean; a count out of range is named.
#[test]
fn map_over_several_seeds_is_the_mean_map() {
    let a = json(&["map", "--x", "500", "--seed", "4", "--json"]);
    let b = json(&["map", "--x", "500", "--seed", "5", "--json"]);
    let m = json(&["map", "--x", "500", "--seed", "4", "--seeds", "2", "--json"]);
    assert_eq!(m["seeds"], 2);
    let pts = |v: &serde_json::Value| v["points"].as_array().unwrap().clone();
    let (pa, pb, pm) = (pts(&a), pts(&b), pts(&m));
    assert_eq!(pm.len(), 240);
    for i in 0..pm.len() {
        for key in ["j_k", "j_w", "c_mu"] {
            let mean = 0.5 * (pa[i][key].as_f64().unwrap() + pb[i][key].as_f64().unwrap());
            assert!(
                (pm[i][key].as_f64().unwrap() - mean).abs() < 1e-12,
                "{i} {key}"
            );
        }
    }
    let best = m["best_w"]["j_w"].as_f64().unwrap();
    assert!(pm.iter().all(|p| p["j_w"].as_f64().unwrap() <= best));
    assert_ne!(
        a["best_w"], m["best_w"],
        "the mean map's optimum is its own"
    );
    let out = mlc(&["map", "--seeds", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seeds = 0"));
}

/// `--flow U1,U2,THETA_MM`: a custom flow with the high-speed condition's numbers runs the
/// high-speed flow (the same law, seed and costs), and other numbers another flow.
#[test]
fn law_on_a_custom_flow() {
    let run = |flow: &str| json(&["law", "(- S3 0.1)", "--flow", flow, "--x", "500", "--json"]);
    let hs = run("hs");
    let like_hs = run("9,1.7,0.81");
    for key in ["j_k", "j_w", "k", "w", "k_u", "w_u", "duty_cycle"] {
        assert_eq!(like_hs[key], hs[key], "{key}");
    }
    // C_mu divides by theta, and 0.81 mm * 1e-3 is not the double 0.81e-3 m.
    let (a, b) = (
        like_hs["c_mu"].as_f64().unwrap(),
        hs["c_mu"].as_f64().unwrap(),
    );
    assert!((a - b).abs() < 1e-12 * b, "{a} {b}");
    assert_eq!(like_hs["flow"], "9,1.7,0.81");
    // What the text resolved to: the high-speed condition's numbers and its turbulent layer.
    let fc = &like_hs["flow_condition"];
    assert_eq!(
        (fc["u1"].as_f64(), fc["u2"].as_f64()),
        (Some(9.0), Some(1.7))
    );
    assert_eq!(fc["turbulent_bl"], true);
    assert_eq!(hs["flow_condition"]["turbulent_bl"], true);
    let other = run("6,1.5,0.8");
    assert_ne!(other["k_u"], hs["k_u"]);
    assert!(other["k_u"].as_f64().unwrap() > 0.0 && other["j_w"].as_f64().unwrap() > 0.0);
}
