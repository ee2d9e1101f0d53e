//! `mlc loop`, `mlc law` and `mlc rig-sim`, run as a user runs them: the documented JSON keys,
//! the unforced normalisation, and a rig-sim process that is killed under a running loop.

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use mlc::gp::{Expr, Interpreter};
use mlc::plant::Plant;
use mlc::rt::{EpisodeConfig, RigConfig, RigPlant, run_episode};
use serde_json::Value;

fn mlc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run mlc")
}

fn json(o: &Output) -> Value {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("JSON on stdout")
}

#[test]
fn loop_json_has_the_documented_keys() {
    let v = json(&mlc(&[
        "loop",
        "(- S0 (* 0.5 S2))",
        "--model",
        "osc",
        "--seconds",
        "2",
        "--json",
    ]));
    assert_eq!(v["ticks"], 2000);
    for k in ["p50", "p99", "p999", "max"] {
        assert!(v["period_error_us"][k].is_number(), "{k}: {v}");
    }
    for k in ["p50", "p99"] {
        assert!(v["law_call_ns"][k].is_number(), "{k}");
    }
    assert_eq!(v["overruns"], 0, "an unpaced run has no deadlines to miss");
    for k in ["sched_fifo", "mlockall", "timer_slack"] {
        assert_eq!(v["granted"][k], false, "not requested when unpaced: {k}");
    }
    assert!(v["costs"]["k"].as_f64().unwrap() > 0.0);
    assert_eq!(v["valid"], true);
}

#[test]
fn loop_on_the_mixing_layer_and_bad_arguments() {
    let v = json(&mlc(&["loop", "(- S3 0.1)", "--seconds", "3", "--json"]));
    assert_eq!(v["ticks"], 3000);
    let o = mlc(&["loop", "(- S3 0.1)", "--seconds=-1"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--seconds"));
    let o = mlc(&["loop", "(- S7 0.1)", "--seconds", "1"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("S7"));
}

#[test]
fn law_json_is_normalised_by_the_unforced_run() {
    let keys = ["j_k", "j_w", "k", "w", "c_mu", "duty_cycle"];
    let v = json(&mlc(&[
        "law",
        "(- S3 0.1)",
        "--flow",
        "ls",
        "--x",
        "200",
        "--seed",
        "3",
        "--json",
    ]));
    for k in keys {
        assert!(v[k].is_number(), "{k}: {v}");
    }
    let d = v["duty_cycle"].as_f64().unwrap();
    assert!(d > 0.0 && d < 1.0);
    // a law that never switches the jets on is the unforced run: J = 1 exactly, no momentum
    let off = json(&mlc(&["law", "(- -1 (* 0 S0))", "--seed", "3", "--json"]));
    assert_eq!(off["j_k"], 1.0);
    assert_eq!(off["j_w"], 1.0);
    assert_eq!(off["duty_cycle"], 0.0);
    let o = mlc(&["law", "(- S3 0.1)", "--flow", "xs"]);
    assert!(!o.status.success());
    let o = mlc(&["law", "(- S3 0.1)", "--x", "0"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--x"));
}

struct Rig(Child);

impl Drop for Rig {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start `mlc rig-sim` on a free port; returns the child and its address.
fn rig_sim(extra: &[&str]) -> (Rig, SocketAddr) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(["rig-sim", "--listen", "127.0.0.1:0", "--spin-us", "50"])
        // host stalls of tens of ms happen here; the rig's watchdog is not under test
        .args(["--watchdog-periods", "500"])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn rig-sim");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .parse()
        .unwrap();
    (Rig(child), addr)
}

#[test]
fn loop_against_rig_sim_process_then_the_rig_is_killed() {
    let (rig, addr) = rig_sim(&["--flow", "ls", "--x", "200"]);
    let a = addr.to_string();
    let v = json(&mlc(&[
        "loop",
        "(- S3 0.1)",
        "--plant",
        "rig",
        "--rig",
        &a,
        "--seconds",
        "1",
        "--rig-timeout-ms",
        "500",
        "--no-rt",
        "--json",
    ]));
    assert_eq!(v["ticks"], 1000);
    assert_eq!(v["valid"], true, "{v}");
    assert_eq!(v["rig"]["accepted"], 1001);
    assert_eq!(v["rig"]["malformed"], 0);
    assert_eq!(v["granted"]["requested"], false);

    // the same rig, now from this process; kill it mid-run
    let mut plant = RigPlant::connect(
        addr,
        RigConfig {
            timeout: Duration::from_millis(200),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(plant.n_sensors(), 21);
    assert_eq!(plant.feedback_sensors().len(), 7);
    let cfg = EpisodeConfig {
        settle: 0.2,
        duration: 0.8,
        traces: true,
        ..Default::default()
    };
    let layout = cfg.inputs.layout(7, 1);
    let law = Interpreter::new(&Expr::parse("(+ 1 (* 0 S0))").unwrap(), &layout).unwrap();
    let mut rig = rig;
    let killer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        rig.0.kill().unwrap();
        rig.0.wait().unwrap();
    });
    let ep = run_episode(&law, &mut plant, &cfg, 1).unwrap();
    killer.join().unwrap();
    assert_eq!(ep.ticks, 1000, "the loop ran to the end");
    assert!(!ep.valid);
    assert!(
        ep.status.to_string().contains("plant fault"),
        "{}",
        ep.status
    );
    assert!(ep.counters.timeouts + ep.counters.disconnects > 0);
    let cmds = &ep.traces.unwrap().commands;
    assert_eq!(cmds.first(), Some(&1.0));
    assert_eq!(
        cmds.last(),
        Some(&0.0),
        "safe command (jets off) after the rig died"
    );
}
