//! `mlc run --set PATH=VALUE` as a user runs it: overrides merge into a preset or a config file
//! (the same path as the server's `{"preset": ..., "set": {...}}`), and a bad path or value is
//! refused by name before anything is stored.

use std::process::Command;

use mlc::store::{Durability, Store};

mod common;
use common::TempDir;

fn mlc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn run_with_set_overrides_a_preset_and_a_config_file() {
    let dir = TempDir::new("run");
    let db = dir.0.join("o.db");
    let db = db.to_str().unwrap();
    let out = mlc(&[
        "run",
        "--preset",
        "gmfm",
        "--db",
        db,
        "--json",
        "--quiet",
        "--set",
        "gp.generations=2",
        "--set",
        "gp.population=[20, 12]",
        "--set",
        "name=tiny gmfm",
    ]);
    assert!(out.status.success(), "{out:?}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["campaign_id"], 1);
    let store = Store::open(db, Durability::Normal).unwrap();
    let row = store.campaign(1).unwrap().unwrap();
    assert_eq!(row.name, "tiny gmfm");
    let cfg: serde_json::Value = serde_json::from_str(&row.config_json).unwrap();
    assert_eq!(cfg["gp"]["generations"], 2);
    assert_eq!(cfg["gp"]["population"], serde_json::json!([20, 12]));
    assert_eq!(store.generations(1).unwrap().len(), 2);

    // A config file in the preset form, with one more override on the command line; the same
    // config and seed as the first campaign finds it finished, so --new makes another.
    let file = dir.0.join("req.json");
    std::fs::write(
        &file,
        r#"{"preset": "gmfm", "set": {"gp.generations": 3, "gp.population": [20, 12]}}"#,
    )
    .unwrap();
    let out = mlc(&[
        "run",
        "--config",
        file.to_str().unwrap(),
        "--db",
        db,
        "--json",
        "--quiet",
        "--set",
        "gp.generations=2",
        "--set",
        "name=tiny gmfm",
        "--new",
    ]);
    assert!(out.status.success(), "{out:?}");
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["campaign_id"], 2);
    let store = Store::open(db, Durability::Normal).unwrap();
    assert_eq!(
        store.content_hash(1).unwrap(),
        store.content_hash(2).unwrap(),
        "the same overrides through a file gave other results"
    );
}

#[test]
fn run_refuses_a_bad_override_by_name() {
    let dir = TempDir::new("bad");
    let db = dir.0.join("b.db");
    let db = db.to_str().unwrap();
    for (set, named) in [
        ("gp.generatoins=3", "gp.generatoins"),
        ("gp.generations=many", "gp.generations"),
        ("gp.generations=0", "gp.generations"),
        ("gp.generations", "PATH=VALUE"),
    ] {
        let out = mlc(&["run", "--preset", "gmfm", "--db", db, "--set", set]);
        assert!(!out.status.success(), "{set}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(named), "{set}: {err}");
    }
    let store = Store::open(db, Durability::Normal).unwrap();
    assert!(
        store.campaigns().unwrap().is_empty(),
        "a refused config was stored"
    );
}

#[test]
fn run_with_set_can_create_a_section_the_preset_omits() {
    // The preset's JSON has no `command` (it is the default); `--set command.program=...` makes
    // it. The program writes a constant cost, so the campaign runs through the external plant.
    let dir = TempDir::new("section");
    let program = dir.path("plant.sh");
    std::fs::write(
        &program,
        "#!/bin/sh\necho '{\"cost\": 0.25}' > \"$MLC_RESULT\"\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(&program, std::fs::Permissions::from_mode(0o755)).unwrap();
    let db = dir.path("s.db");
    let db = db.to_str().unwrap();
    let set_program = format!("command.program={}", program.display());
    let work = format!("command.work_dir={}", dir.path("work").display());
    let out = mlc(&[
        "run",
        "--preset",
        "gmfm",
        "--db",
        db,
        "--json",
        "--quiet",
        "--set",
        "plant=command",
        "--set",
        "references.open_loop=none",
        "--set",
        &set_program,
        "--set",
        &work,
        "--set",
        "command.sensors=4",
        "--set",
        "t=1.0",
        "--set",
        "gp.generations=1",
        "--set",
        "gp.population=[8]",
        "--set",
        "retry.max_attempts=1",
    ]);
    assert!(out.status.success(), "{out:?}");
    let store = Store::open(db, Durability::Normal).unwrap();
    let c = &store.campaigns().unwrap()[0];
    let evals = store.evaluations(c.id).unwrap();
    assert!(!evals.is_empty());
    assert!(evals.iter().all(|e| e.cost == 0.25 && !e.bad), "{evals:?}");
    // A misspelt field of the created section is refused by its name.
    let out = mlc(&[
        "run",
        "--preset",
        "gmfm",
        "--db",
        db,
        "--set",
        "command.programm=x",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("command.programm"), "{err}");
}
