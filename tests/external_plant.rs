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

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("mlc-ext-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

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
    };
    c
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
    cfg.gp.generations = 1;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 4, rest: 4 });
    cfg.gp.tournament_size = 2;
    cfg.gp.reevaluation.best = 0;
    cfg.final_statistics.candidates = 0;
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
    cfg.gp.generations = 1;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 4, rest: 4 });
    cfg.gp.tournament_size = 2;
    cfg.gp.reevaluation.best = 0;
    cfg.final_statistics.candidates = 0;
    cfg.retry.max_attempts = 2;
    let (store, id) = run(&dir.0.join("c.db"), &cfg);
    for e in store.evaluations(id).unwrap() {
        assert!(!e.bad && e.cost == 0.5, "{e:?}");
    }
}
