//! The dashboard's browser tests, run as part of `cargo test --release`: this test writes a
//! campaign of 100 000 evaluations (60 000 in its first generation) straight through `mlc::store::Store` (the fixture the
//! scrolling test loads), then runs `node --test tests/e2e/` (node's test runner, playwright-core
//! driving Debian's chromium) against the release binary under test.
//!
//! It never downloads a browser. Without chromium, node or `tests/e2e/node_modules` it fails
//! when `CI=true` (a CI that skipped the browser tests would be green for nothing) and otherwise
//! says loudly that it did not run.

use std::path::{Path, PathBuf};
use std::process::Command;

use mlc::campaign::presets;
use mlc::gp::population::GenerationStats;
use mlc::store::{
    CampaignStatus, Durability, EvaluationRow, IndividualRow, NewCampaign, OpenLoopRefRow,
    ReferenceRow, Store,
};

const CHROMIUM: &str = "/usr/bin/chromium";
const GENERATIONS: u32 = 5;
/// The paper's shape: a large first generation, smaller ones after (60 000 + 4 x 10 000).
const FIRST: u32 = 60_000;
const REST: u32 = 10_000;

fn size_of(g: u32) -> u32 {
    if g == 1 { FIRST } else { REST }
}

fn e2e_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("e2e")
}

fn missing_prerequisites() -> Vec<String> {
    let mut missing = Vec::new();
    if !Path::new(CHROMIUM).exists() {
        missing.push(format!("{CHROMIUM} (apt-get install -y chromium)"));
    }
    if Command::new("node").arg("--version").output().is_err() {
        missing.push("node".into());
    }
    if !e2e_dir().join("node_modules/playwright-core").exists() {
        missing.push("tests/e2e/node_modules (npm ci in tests/e2e)".into());
    }
    missing
}

/// A deterministic 64-bit mix (splitmix64), so the fixture is the same on every run.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn unit(z: u64) -> f64 {
    (mix(z) >> 11) as f64 / (1u64 << 53) as f64
}

/// Writes a finished max-W campaign of FIRST + (GENERATIONS - 1) x REST evaluations; returns its id.
fn write_fixture(db: &Path) -> i64 {
    let mut cfg = presets::get("maxw-ls-200").expect("the maxw-ls-200 preset");
    cfg.name = "fixture: 100 000 evaluations".into();
    cfg.gp.generations = GENERATIONS as usize;
    let mut config: serde_json::Value = serde_json::to_value(&cfg).expect("config as JSON");
    config["gp"]["population"] = serde_json::json!({"first": FIRST, "rest": REST});
    let config_json = config.to_string();
    let mut store = Store::open(db, Durability::Normal).expect("open the fixture store");
    let id = store
        .create_campaign(&NewCampaign {
            name: &cfg.name,
            config_json: &config_json,
            seed: 1,
            code_version: "e2e-fixture",
        })
        .expect("create the fixture campaign");
    let ops = [
        "random",
        "elitism",
        "replication",
        "crossover",
        "mutation_subtree",
    ];
    let mut prev: Vec<u64> = Vec::new();
    let mut best_so_far: (u64, f64) = (0, f64::NEG_INFINITY);
    for g in 1..=GENERATIONS {
        let unforced = ReferenceRow {
            seed: mix(g as u64),
            j: 1.0,
            k: 0.02,
            w: 0.011,
        };
        let open_loop = OpenLoopRefRow {
            f: 21.4,
            dc: 0.5,
            measured: ReferenceRow {
                seed: mix(100 + g as u64),
                j: 1.18 + 0.02 * unit(7 * g as u64),
                k: 0.02,
                w: 0.013,
            },
        };
        store
            .begin_generation(id, g, &unforced, Some(&open_loop))
            .expect("begin generation");
        let mut inds = Vec::with_capacity(size_of(g) as usize);
        let mut evals = Vec::with_capacity(size_of(g) as usize);
        let mut costs = Vec::with_capacity(size_of(g) as usize);
        let mut this: Vec<u64> = Vec::with_capacity(size_of(g) as usize);
        for slot in 0..size_of(g) {
            let k = (g as u64) << 32 | slot as u64;
            let op = if g == 1 {
                "random"
            } else if slot == 0 {
                "elitism"
            } else {
                ops[1 + (mix(k) % 4) as usize]
            };
            let hash = if op == "elitism" {
                best_so_far.0
            } else {
                mix(k)
            };
            let (a, b) = (unit(k ^ 1) * 4.0 - 2.0, unit(k ^ 2) * 60.0);
            let lisp = format!("(tanh (* {a:.4} (sin (* {b:.3} S{}))))", slot % 21);
            let pick = |n: u64| {
                prev.get((mix(k ^ n) % prev.len().max(1) as u64) as usize)
                    .copied()
            };
            let (pa, pb) = match op {
                "random" => (None, None),
                "crossover" => (pick(3), pick(4)),
                _ => (pick(3), None),
            };
            if op != "elitism" {
                inds.push(IndividualRow {
                    hash,
                    lisp,
                    depth: 4,
                    size: 6,
                    parent_a: pa,
                    parent_b: pb,
                    operation: op.into(),
                    first_generation: g,
                });
            }
            // J improves with the generations, with a spread and some bad values.
            let bad = mix(k ^ 5).is_multiple_of(97);
            let j = if bad {
                f64::NAN
            } else {
                0.7 + 0.25 * unit(k ^ 6) + 0.05 * g as f64 * unit(k ^ 8)
            };
            let j = if op == "elitism" { best_so_far.1 } else { j };
            let cost = if bad { 1e36 } else { 1.0 / j };
            evals.push(EvaluationRow {
                individual: hash,
                generation: g,
                slot,
                repetition: 0,
                seed: mix(k ^ 9),
                cost,
                j,
                k: 0.02 * j,
                w: 0.011 * j,
                c_mu: 0.001,
                duty: 0.4 + 0.2 * unit(k ^ 10),
                dominant_hz: 10.0 + 40.0 * unit(k ^ 11),
                bad,
                wall_ns: 1_000_000,
                bad_reason: None,
            });
            costs.push((true, bad, cost));
            if j.is_finite() && j > best_so_far.1 {
                best_so_far = (hash, j);
            }
            this.push(hash);
        }
        store.insert_individuals(id, &inds).expect("individuals");
        store.insert_evaluations(id, &evals).expect("evaluations");
        let st = GenerationStats::from_costs(size_of(g) as usize, costs.iter().copied());
        let j = |c: Option<f64>| c.map(|c| 1.0 / c);
        let stats = serde_json::json!({
            "cost": st,
            "j": {"best": j(st.best), "q1": j(st.q3), "median": j(st.median), "q3": j(st.q1),
                  "min": j(st.worst), "max": j(st.best)},
            "breeding": serde_json::Value::Null,
        });
        store
            .complete_generation(id, g, best_so_far.0, best_so_far.1, &stats.to_string())
            .expect("complete generation");
        prev = this;
    }
    store
        .set_status(id, CampaignStatus::Finished, None)
        .expect("status");
    id
}

#[test]
fn dashboard_in_a_real_browser() {
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let missing = missing_prerequisites();
    if !missing.is_empty() {
        let msg = format!("browser tests cannot run, missing: {}", missing.join(", "));
        assert!(!ci, "{msg}");
        eprintln!("NOT RUN: {msg}");
        return;
    }
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("e2e-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("temp dir");
    let fixture = tmp.join("fixture-100k.db");
    let t0 = std::time::Instant::now();
    let fixture_id = write_fixture(&fixture);
    eprintln!(
        "fixture: campaign {fixture_id} with {} evaluations written in {:.1} s",
        FIRST + (GENERATIONS - 1) * REST,
        t0.elapsed().as_secs_f64()
    );
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("e2e-output");
    std::fs::create_dir_all(&out).expect("output dir");
    let status = Command::new("node")
        .args(["--test", "--test-concurrency=1", "--test-reporter=spec"])
        .arg(e2e_dir())
        .env("MLC_BIN", env!("CARGO_BIN_EXE_mlc"))
        .env("MLC_E2E_FIXTURE_DB", &fixture)
        .env("MLC_E2E_FIXTURE_ID", fixture_id.to_string())
        .env("MLC_E2E_TMP", &tmp)
        .env("MLC_E2E_OUT", &out)
        .status()
        .expect("run node --test");
    eprintln!("screenshots in {}", out.display());
    assert!(status.success(), "browser tests failed: {status}");
    let _ = std::fs::remove_dir_all(&tmp);
}
