//! The evaluator contract against every evaluator and plant path we have, and the external
//! plant's failures: the GMFM example program (`examples/gmfm_plant.rs`) behind `plant:
//! "command"` must give the built-in GMFM's campaign to the bit (same results hash: every
//! evaluation, reference and generation row); a program that times out, crashes, writes garbage
//! or writes nothing makes bad values with their reasons, and the campaign completes.

use std::path::{Path, PathBuf};

use mlc::campaign::config::{CommandResult, CommandSettings, OpenLoopSource};
use mlc::campaign::{self, CampaignConfig, PlantKind, RunEnd, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::{Durability, Store};

mod common;
use common::TempDir;

/// The example program cargo built next to this test (target/<profile>/examples/).
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile = exe.parent().and_then(Path::parent).unwrap();
    let p = profile.join("examples").join(name);
    assert!(
        p.exists(),
        "{} not built (cargo test builds examples)",
        p.display()
    );
    p
}

fn small_gmfm() -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.gp.generations = 2;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first: 12, rest: 8 });
    c.final_statistics.candidates = 2;
    c.final_statistics.min_evaluations = 2;
    // A shorter episode keeps the test in seconds (the program runs once per evaluation).
    c.t = Some(200.0 * mlc::sim::gmfm::GMFM_DT);
    c.trace_seconds = 0.0;
    c.seed = 7;
    c.parallelism = 2;
    c
}

fn command(cfg: &CampaignConfig, program: &Path, args: &[&str], work: &Path) -> CampaignConfig {
    let mut c = cfg.clone();
    c.plant = PlantKind::Command;
    c.references.open_loop = OpenLoopSource::None;
    c.command = CommandSettings {
        program: program.display().to_string(),
        args: args.iter().map(|s| s.to_string()).collect(),
        timeout_s: 20.0,
        sensors: 4,
        actuators: 1,
        dt: mlc::sim::gmfm::GMFM_DT,
        result: CommandResult::Cost,
        work_dir: Some(work.display().to_string()),
        keep_work_dirs: false,
        ..CommandSettings::default()
    };
    c
}

/// One generation of four, no re-evaluation, no final statistics: a failure test's campaign.
fn one_small_generation(cfg: &mut CampaignConfig) {
    cfg.gp.generations = 1;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 4, rest: 4 });
    cfg.gp.tournament_size = 2;
    cfg.gp.reevaluation.best = 0;
    cfg.final_statistics.candidates = 0;
}

fn run(db: &Path, cfg: &CampaignConfig) -> (Store, i64) {
    let mut store = Store::open(db, Durability::Normal).unwrap();
    let id = campaign::create(&store, cfg).unwrap();
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    assert!(matches!(end, RunEnd::Finished(_)), "{end:?}");
    (store, id)
}

#[test]
fn the_gmfm_program_gives_the_built_in_campaign_to_the_bit() {
    let dir = TempDir::new("contract");
    let base = small_gmfm();
    let (a, ia) = run(&dir.0.join("a.db"), &base);
    let ext = command(&base, &example("gmfm_plant"), &[], &dir.0.join("work"));
    let (b, ib) = run(&dir.0.join("b.db"), &ext);
    let (ea, eb) = (a.evaluations(ia).unwrap(), b.evaluations(ib).unwrap());
    assert_eq!(ea.len(), eb.len());
    for (x, y) in ea.iter().zip(&eb) {
        assert_eq!(
            (x.generation, x.slot, x.repetition, x.seed, x.individual),
            (y.generation, y.slot, y.repetition, y.seed, y.individual)
        );
        assert_eq!(x.j.to_bits(), y.j.to_bits(), "J of {x:?} vs {y:?}");
        assert_eq!(x.cost.to_bits(), y.cost.to_bits());
        assert_eq!(x.bad, y.bad);
        assert!(y.bad_reason.is_none());
    }
    assert_eq!(a.results_hash(ia).unwrap(), b.results_hash(ib).unwrap());
    // Successful work directories are cleaned up.
    let left = std::fs::read_dir(dir.0.join("work"))
        .map(|d| d.count())
        .unwrap_or(0);
    assert_eq!(left, 0);
}

/// A campaign whose program fails as `script` does (a bash script), with no retries: every
/// evaluation is a bad value whose reason contains `why`; the campaign finishes.
fn failing(tag: &str, script: &str, timeout_s: f64, why: &str) {
    let dir = TempDir::new(tag);
    let program = dir.0.join("plant.sh");
    // The references must succeed (they normalise J): the zero law gets a cost.
    let body = format!(
        "#!/bin/bash\nif grep -q '\"lisp\": \"0\"' \"$MLC_REQUEST\"; then echo '{{\"cost\": 1}}' > \"$MLC_RESULT\"; exit 0; fi\n{script}\n"
    );
    std::fs::write(&program, body).unwrap();
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(&program, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut cfg = command(&small_gmfm(), &program, &[], &dir.0.join("work"));
    one_small_generation(&mut cfg);
    cfg.command.timeout_s = timeout_s;
    cfg.retry.max_attempts = 1;
    let (store, id) = run(&dir.0.join("c.db"), &cfg);
    let evals = store.evaluations(id).unwrap();
    assert!(!evals.is_empty());
    for e in &evals {
        assert!(e.bad, "{e:?}");
        assert_eq!(e.cost, mlc::cost::BAD_COST);
        let reason = e.bad_reason.as_deref().unwrap_or("");
        assert!(reason.contains(why), "reason {reason:?} should say {why:?}");
    }
    // The reason is exported too.
    let json = store.export_json(id).unwrap().to_string();
    assert!(json.contains("bad_reason"));
}

#[test]
fn a_program_that_times_out_is_a_bad_value() {
    failing("timeout", "sleep 30", 0.5, "timed out after 0.5 s");
}

#[test]
fn a_program_that_crashes_is_a_bad_value() {
    failing(
        "crash",
        "echo 'solver diverged' >&2; exit 3",
        10.0,
        "exit status 3; stderr: solver diverged",
    );
}

#[test]
fn a_program_that_writes_garbage_is_a_bad_value() {
    failing(
        "garbage",
        "echo 'cost = 3' > \"$MLC_RESULT\"",
        10.0,
        "malformed result.json",
    );
}

#[test]
fn a_program_that_writes_nothing_is_a_bad_value() {
    failing("nothing", "exit 0", 10.0, "wrote no result.json");
}

#[test]
fn a_retryable_failure_is_tried_again() {
    // Fails on the first attempt of each request, succeeds on the second.
    let dir = TempDir::new("retry");
    let program = dir.0.join("plant.sh");
    std::fs::write(
        &program,
        "#!/bin/bash\nif grep -q '\"attempt\": 1' \"$MLC_REQUEST\"; then exit 1; fi\necho '{\"cost\": 0.5}' > \"$MLC_RESULT\"\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(&program, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut cfg = command(&small_gmfm(), &program, &[], &dir.0.join("work"));
    one_small_generation(&mut cfg);
    cfg.retry.max_attempts = 2;
    let (store, id) = run(&dir.0.join("c.db"), &cfg);
    for e in store.evaluations(id).unwrap() {
        assert!(!e.bad && e.cost == 0.5, "{e:?}");
    }
}

/// Whether `cc` can link `law.so` here (on CI a missing one fails).
fn have_cc() -> bool {
    common::have_tool("cc")
}

#[test]
fn the_gmfm_program_on_the_compiled_law_gives_the_built_in_campaign() {
    if !have_cc() {
        return;
    }
    let dir = TempDir::new("shared");
    let base = small_gmfm();
    let (a, ia) = run(&dir.path("a.db"), &base);
    let mut ext = command(&base, &example("gmfm_plant"), &[], &dir.path("work"));
    ext.command.shared_object = true;
    // Keep the directories to see that the program got (and used) the compiled law.
    ext.command.keep_work_dirs = true;
    let (b, ib) = run(&dir.path("b.db"), &ext);
    assert_eq!(a.results_hash(ia).unwrap(), b.results_hash(ib).unwrap());
    let mut seen = 0;
    for d in std::fs::read_dir(dir.path("work")).unwrap() {
        let d = d.unwrap().path();
        let req: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("request.json")).unwrap()).unwrap();
        let c = &req["law"]["compiled"];
        assert_eq!(c["symbol"], "law");
        assert_eq!(c["n_inputs"], 4);
        assert!(d.join(c["shared_library"].as_str().unwrap()).exists());
        assert!(d.join(c["object"].as_str().unwrap()).exists());
        seen += 1;
    }
    assert!(seen > 10, "{seen} work directories");
}

#[test]
fn a_missing_linker_stops_the_campaign_at_its_start_naming_the_field() {
    let dir = TempDir::new("nolinker");
    let mut cfg = command(
        &small_gmfm(),
        &example("gmfm_plant"),
        &[],
        &dir.path("work"),
    );
    cfg.command.shared_object = true;
    cfg.command.linker = "/no/such/cc".to_string();
    let mut store = Store::open(dir.path("c.db"), Durability::Normal).unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let err = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("command.linker") && msg.contains("/no/such/cc"),
        "{msg}"
    );
    assert!(store.evaluations(id).unwrap().is_empty());
    // A linker that runs but fails: a law's link failure would be a bad value with the
    // linker's message; the references are linked too, and a reference that still fails
    // stops the campaign, with that message.
    let mut cfg = command(
        &small_gmfm(),
        &example("gmfm_plant"),
        &[],
        &dir.path("work2"),
    );
    one_small_generation(&mut cfg);
    cfg.command.shared_object = true;
    cfg.command.linker = "false".to_string();
    let mut store = Store::open(dir.path("d.db"), Durability::Normal).unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let err = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap_err();
    assert!(err.to_string().contains("linking law.so"), "{err}");
}

/// A closed loop in Python: the law (its `law.python`) is called each period on the sensors,
/// its Heaviside drives a noisy first-order response; the whole series goes back.
const SERIES_PLANT: &str = r#"#!/usr/bin/env python3
import json, math, os, random
req = json.load(open(os.environ["MLC_REQUEST"]))
ns = {}
exec(req["law"]["python_prelude"], ns)
law = eval("lambda x: [" + ", ".join(req["law"]["python"]) + "]", ns)
rng = random.Random(req["seed"])
n = int(math.ceil((req["settle"] + req["t"]) / req["dt"])) + 1
m = req["sensors"]
s = [0.0] * m
rows, act = [], []
for k in range(n):
    x = s + [0.0] * (len(req["inputs"]) - m)
    b = 1.0 if law(x)[0] > 0.0 else 0.0
    s = [0.9 * v + 0.5 * b * math.sin(0.3 * k + i) + 0.1 * rng.gauss(0.0, 1.0)
         for i, v in enumerate(s)]
    rows.append(s)
    act.append([b])
tmp = req["result_file"] + ".tmp"
with open(tmp, "w") as f:
    json.dump({"sensors": rows, "actuation": act}, f)
os.rename(tmp, req["result_file"])
"#;

#[test]
fn a_time_series_campaign_stores_what_scoring_its_series_gives() {
    if !common::have_tool("python3") {
        return;
    }
    use mlc::analysis::{CostSpec, Goal, costs_of_record, j_k};
    let dir = TempDir::new("series");
    let program = dir.path("plant.py");
    std::fs::write(&program, SERIES_PLANT).unwrap();
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::set_permissions(&program, std::fs::Permissions::from_mode(0o755)).unwrap();
    let mut cfg = command(&small_gmfm(), &program, &[], &dir.path("work"));
    cfg.goal = mlc::campaign::config::Objective::MaxK;
    cfg.command.result = CommandResult::TimeSeries;
    cfg.command.sensors = 2;
    cfg.command.dt = 0.01;
    cfg.command.keep_work_dirs = true;
    cfg.references.policy = Some(mlc::campaign::config::ReferencePolicy::EveryGeneration);
    cfg.references.runs = 1;
    cfg.t = Some(2.0);
    cfg.inputs.tau = 0.2;
    cfg.gp.generations = 2;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 6, rest: 6 });
    cfg.gp.tournament_size = 2;
    cfg.final_statistics.candidates = 0;
    let (store, id) = run(&dir.path("s.db"), &cfg);
    let spec = CostSpec {
        dt: cfg.dt(),
        tau: cfg.inputs.tau,
        settle: cfg.settle_time(),
        t_eval: cfg.t_eval(),
    };
    let score = |name: &str| {
        let text = std::fs::read(dir.path("work").join(name).join("result.json")).unwrap();
        let r: serde_json::Value = serde_json::from_slice(&text).unwrap();
        let flat: Vec<f64> = r["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        costs_of_record(&flat, 2, spec).unwrap()
    };
    // The directory of a request: mlc-<pid>-<key>-a<attempt>.
    let find = |key: &str| -> String {
        std::fs::read_dir(dir.path("work"))
            .unwrap()
            .map(|d| d.unwrap().file_name().to_string_lossy().into_owned())
            .find(|n| n.contains(&format!("-{key}-a")))
            .unwrap_or_else(|| panic!("no work directory for {key}"))
    };
    let refs = store.reference_runs(id).unwrap();
    let evals = store.evaluations(id).unwrap();
    assert!(evals.len() >= 12);
    for r in &refs {
        let c = score(&find(&format!("g{}-ref{}", r.generation, r.run)));
        assert_eq!(
            (r.k.to_bits(), r.w.to_bits()),
            (c.k.to_bits(), c.w.to_bits())
        );
    }
    for e in &evals {
        let c = score(&find(&format!(
            "g{}-s{}-r{}",
            e.generation, e.slot, e.repetition
        )));
        assert_eq!(e.k.to_bits(), c.k.to_bits(), "{e:?}");
        assert_eq!(e.w.to_bits(), c.w.to_bits(), "{e:?}");
        // One reference run per generation here: J = K / K_u of that generation.
        let mine: Vec<_> = refs
            .iter()
            .filter(|r| r.generation == e.generation)
            .collect();
        assert_eq!(mine.len(), 1);
        let j = Goal::MaxK.j(j_k(c.k, mine[0].k), f64::NAN);
        assert_eq!(e.j.to_bits(), j.to_bits(), "{e:?}");
        assert!(!e.bad && e.cost.is_finite());
    }
}
