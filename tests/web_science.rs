//! The science jobs of the API, `/sysid` and `/robust`: their answers are the library's own
//! reports for the same inputs (compared number by number with a direct call), their progress
//! reaches SSE clients, a running job can be cancelled, and bad bodies are refused with the field
//! at fault before any thread starts. Sizes are small, so each job takes a second or two.

#[path = "web/support.rs"]
mod support;

use std::time::Duration;

use axum::http::Method;
use serde_json::{Value, json};

use mlc::analysis::sysid::OkidOptions;
use mlc::campaign::config::FlowCondition;
use mlc::campaign::robust::{RobustRequest, Subject, campaign_robustness, robustness};
use mlc::campaign::sysid::{SysidRequest, run_sysid};
use mlc::campaign::{self, CampaignConfig, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::sim::mixing_layer::MlConfig;
use mlc::store::{Durability, Store};
use support::*;

/// A small identification: 4 repeats, a short observer, no map unless asked.
fn small_sysid(map_seeds: u64) -> Value {
    json!({"flow": "ls", "x": 200, "order": 6, "repeats": 4, "observer_order": 8, "markov": 40,
           "t_run": 10, "map_seeds": map_seeds, "seed": 3})
}

fn small_sysid_request(map_seeds: u64) -> SysidRequest {
    SysidRequest {
        order: 6,
        repeats: 4,
        t_run: 10.0,
        seed: 3,
        map_seeds,
        okid: OkidOptions {
            observer_order: 8,
            markov: 40,
            ..OkidOptions::default()
        },
        ..SysidRequest::new(MlConfig::ls200())
    }
}

async fn wait_job(r: &axum::Router, path: &str, timeout: Duration) -> Value {
    wait_for(path, timeout, || async {
        get(r, path).await.json()["status"] != "running"
    })
    .await;
    get(r, path).await.json()
}

/// A report as a client reads it: serialised to JSON text and parsed back (the server's answer
/// goes through the same text and parser).
fn as_read<T: serde::Serialize>(report: &T) -> Value {
    serde_json::from_str(&serde_json::to_string(report).unwrap()).unwrap()
}

/// Both reports without their wall times (the only thing two runs may not share).
fn without_timing(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("timing");
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sysid_job_answers_what_the_library_computes() {
    let dir = TempDir::new("sysid-job");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let a = post_json(r, "/api/v1/sysid", &small_sysid(1)).await;
    assert_eq!(a.status, 202, "{}", a.text());
    let s = a.json();
    let id = s["id"].as_u64().unwrap();
    assert_eq!(
        a.headers["location"],
        format!("/api/v1/sysid/{id}").as_str()
    );
    assert_eq!(s["kind"], "sysid");
    assert_eq!(s["status"], "running");
    // 4 identification + 4 held-out runs + 1 map seed.
    assert_eq!(s["total"], 9);
    assert_eq!(s["request"]["okid"]["observer_order"], 8);
    let done = wait_job(r, &format!("/api/v1/sysid/{id}"), Duration::from_secs(120)).await;
    assert_eq!(done["status"], "finished", "{}", done["error"]);
    assert_eq!(
        (done["done"].as_u64(), done["fraction"].as_f64()),
        (Some(9), Some(1.0))
    );
    let want = run_sysid(&small_sysid_request(1), &|_, _| {}).unwrap();
    let want = as_read(&want);
    let got = done["result"].clone();
    // Spot checks that say what is compared, then the whole report.
    assert_eq!(got["order"], 6);
    assert_eq!(
        got["hankel_singular_values"],
        want["hankel_singular_values"]
    );
    assert_eq!(got["bode"]["magnitude"][10], want["bode"]["magnitude"][10]);
    assert_eq!(got["prediction_error"], want["prediction_error"]);
    assert_eq!(got["j_model"], want["j_model"]);
    assert!(got["k_u"].as_f64().is_some_and(|k| k > 0.0));
    assert_eq!(without_timing(got), without_timing(want));
    // An ended job is forgotten on DELETE.
    let d = call(r, Method::DELETE, &format!("/api/v1/sysid/{id}"), None, &[]).await;
    assert_eq!(d.status, 204);
    let g = get(r, &format!("/api/v1/sysid/{id}")).await;
    assert_eq!(
        (g.status.as_u16(), g.error_code().as_str()),
        (404, "not_found")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sysid_progress_reaches_an_event_stream_and_a_job_can_be_cancelled() {
    let dir = TempDir::new("sysid-sse");
    let srv = serve(options(&dir)).await;
    let (st, text) = http(srv.addr, "POST", "/api/v1/sysid", Some(&small_sysid(0))).await;
    assert_eq!(st, 202, "{text}");
    let id = serde_json::from_str::<Value>(&text).unwrap()["id"]
        .as_u64()
        .unwrap();
    let mut sse = SseClient::connect(srv.addr, &format!("/api/v1/sysid/{id}/events"), &[]).await;
    assert_eq!(sse.status, 200);
    let events = sse.until_end(Duration::from_secs(120)).await;
    let last = events.last().expect("events");
    assert_eq!(last.event, "finished", "{events:?}");
    let progress: Vec<Value> = events
        .iter()
        .filter(|e| e.event == "progress")
        .map(|e| e.json())
        .collect();
    assert!(!progress.is_empty());
    let dones: Vec<u64> = progress
        .iter()
        .map(|p| p["done"].as_u64().unwrap())
        .collect();
    assert!(dones.windows(2).all(|w| w[0] <= w[1]), "{dones:?}");
    let final_progress = progress.last().unwrap();
    assert_eq!(final_progress["done"], 8);
    assert_eq!(final_progress["total"], 8);
    assert_eq!(final_progress["status"], "finished");
    // The stream of an ended job: its last snapshot and the end, at once.
    let mut again = SseClient::connect(srv.addr, &format!("/api/v1/sysid/{id}/events"), &[]).await;
    let ev = again.until_end(Duration::from_secs(10)).await;
    let names: Vec<&str> = ev.iter().map(|e| e.event.as_str()).collect();
    assert_eq!(names, ["progress", "finished"]);

    // A long job: a second one is refused while it runs, and DELETE stops it.
    let long = json!({"repeats": 2000, "map_seeds": 0});
    let (st, text) = http(srv.addr, "POST", "/api/v1/sysid", Some(&long)).await;
    assert_eq!(st, 202, "{text}");
    let long_id = serde_json::from_str::<Value>(&text).unwrap()["id"]
        .as_u64()
        .unwrap();
    let (st, text) = http(srv.addr, "POST", "/api/v1/sysid", Some(&small_sysid(0))).await;
    assert_eq!(st, 409, "{text}");
    assert!(
        text.contains(&format!("DELETE /api/v1/sysid/{long_id}")),
        "{text}"
    );
    let (st, text) = http(
        srv.addr,
        "DELETE",
        &format!("/api/v1/sysid/{long_id}"),
        None,
    )
    .await;
    assert_eq!(st, 202, "{text}");
    assert!(text.contains("\"stopping\":true"), "{text}");
    let mut sse =
        SseClient::connect(srv.addr, &format!("/api/v1/sysid/{long_id}/events"), &[]).await;
    let ev = sse.until_end(Duration::from_secs(60)).await;
    assert_eq!(ev.last().map(|e| e.event.as_str()), Some("cancelled"));
    let (_, text) = http(srv.addr, "GET", &format!("/api/v1/sysid/{long_id}"), None).await;
    let s: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(s["status"], "cancelled");
    assert!(
        s["done"].as_u64().unwrap() < 4000,
        "stopped early: {}",
        s["done"]
    );
    assert!(s["result"].is_null());
    let _ = srv.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_sysid_bodies_name_their_field() {
    let dir = TempDir::new("sysid-bad");
    let t = test_app(&options(&dir));
    let r = &t.router;
    for (body, field, code) in [
        (json!({"flow": "xs"}), "flow", "invalid_field"),
        (
            json!({"flow": {"custom": {"u1": 5.0, "u2": 6.0, "theta_mm": 0.5}}}),
            "flow.custom.u2",
            "out_of_range",
        ),
        (json!({"x": 0}), "x", "out_of_range"),
        (json!({"x": 5000}), "x", "out_of_range"),
        (json!({"order": 0}), "order", "out_of_range"),
        (json!({"repeats": 1}), "repeats", "out_of_range"),
        (json!({"repeats": 1_000_000}), "repeats", "out_of_range"),
        (json!({"t_run": 0.5}), "t_run", "out_of_range"),
        (json!({"map_seeds": 1000}), "map_seeds", "out_of_range"),
        // ERA's Hankel matrix of 40 Markov parameters has 20 columns.
        (json!({"markov": 40, "order": 21}), "order", "out_of_range"),
        // OKID needs 2 + 45 l samples: 10 s at 4 ms is 2500, so l <= 55.
        (
            json!({"t_run": 10, "observer_order": 56}),
            "observer_order",
            "out_of_range",
        ),
        (json!({"markov": 2}), "markov", "out_of_range"),
        (json!({"repeat": 4}), "repeat", "invalid_field"),
        (json!({"order": "six"}), "order", "invalid_field"),
    ] {
        let a = post_json(r, "/api/v1/sysid", &body).await;
        assert_eq!(a.status, 422, "{body}: {}", a.text());
        assert_eq!(a.error_code(), code, "{body}");
        assert_eq!(a.json()["error"]["field"], field, "{body}: {}", a.text());
    }
    // The boundaries themselves are accepted by the same rules (not run: checked directly).
    let ok = SysidRequest {
        t_run: 10.0,
        okid: OkidOptions {
            observer_order: 55,
            markov: 40,
            ..OkidOptions::default()
        },
        order: 20,
        ..SysidRequest::default()
    };
    assert!(ok.validate().is_ok(), "{:?}", ok.validate());
    let a = get(r, "/api/v1/sysid/99").await;
    assert_eq!(a.status, 404);
}

fn two_flows(t: f64) -> CampaignConfig {
    let mut c = CampaignConfig {
        t: Some(t),
        ..CampaignConfig::default()
    };
    c.mixing_layer.flow = vec![FlowCondition::Ls, FlowCondition::Hs];
    c
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robust_job_answers_what_the_library_computes() {
    let dir = TempDir::new("robust-job");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let body = json!({"forcing": {"f": 19.0, "dc": 0.5}, "train": "ls", "test": "hs",
                      "evaluations": 2, "t": 1.0, "seed": 3});
    let a = post_json(r, "/api/v1/robust", &body).await;
    assert_eq!(a.status, 202, "{}", a.text());
    let id = a.json()["id"].as_u64().unwrap();
    // Two conditions x (2 unforced + 2 forced runs).
    assert_eq!(a.json()["total"], 8);
    assert_eq!(a.json()["request"]["train"], json!(["ls"]));
    assert_eq!(a.json()["request"]["test"], json!(["hs"]));
    let done = wait_job(r, &format!("/api/v1/robust/{id}"), Duration::from_secs(120)).await;
    assert_eq!(done["status"], "finished", "{}", done["error"]);
    assert_eq!(done["done"], 8);
    let want = robustness(&RobustRequest {
        config: two_flows(1.0),
        subject: Subject::Forcing { f: 19.0, dc: 0.5 },
        evaluations: 2,
        seed: 3,
    })
    .unwrap();
    let got = &done["result"];
    assert_eq!(got["conditions"][0]["flow"], "ls");
    assert_eq!(got["conditions"][1]["flow"], "hs");
    assert_eq!(
        got["conditions"][1]["j"],
        as_read(&want.conditions[1].j),
        "the test condition's J, evaluation by evaluation"
    );
    assert_eq!(got["mean_j"], as_read(&want.mean_j));
    assert_eq!(*got, as_read(&want));

    // A law, as the library runs it.
    let law = "(* 0.0 S0)";
    let a = post_json(
        r,
        "/api/v1/robust",
        &json!({"law": law, "evaluations": 2, "t": 1.0, "goal": "max_k"}),
    )
    .await;
    assert_eq!(a.status, 202, "{}", a.text());
    let id = a.json()["id"].as_u64().unwrap();
    let done = wait_job(r, &format!("/api/v1/robust/{id}"), Duration::from_secs(120)).await;
    assert_eq!(done["status"], "finished", "{}", done["error"]);
    let mut cfg = two_flows(1.0);
    cfg.goal = campaign::Objective::MaxK;
    let want = robustness(&RobustRequest {
        config: cfg,
        subject: Subject::Law { lisp: law.into() },
        evaluations: 2,
        seed: 1,
    })
    .unwrap();
    assert_eq!(done["result"], as_read(&want));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_campaign_robust_job_tests_its_best_law_and_reference() {
    let dir = TempDir::new("robust-campaign");
    let mut cfg = presets::get("maxw-ls-200-small").unwrap();
    cfg.t = Some(1.0);
    cfg.gp.generations = 2;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 10, rest: 8 });
    let id = {
        let mut store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
        let id = campaign::create(&store, &cfg).unwrap();
        campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
        id
    };
    let t = test_app(&options(&dir));
    let r = &t.router;
    let a = post_json(
        r,
        "/api/v1/robust",
        &json!({"campaign": id, "test": "hs", "evaluations": 2, "seed": 4}),
    )
    .await;
    assert_eq!(a.status, 202, "{}", a.text());
    let job = a.json()["id"].as_u64().unwrap();
    // Best law and open-loop reference, each 2 conditions x (2 + 2) runs.
    assert_eq!(a.json()["total"], 16);
    let done = wait_job(
        r,
        &format!("/api/v1/robust/{job}"),
        Duration::from_secs(120),
    )
    .await;
    assert_eq!(done["status"], "finished", "{}", done["error"]);
    let store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
    let want = campaign_robustness(&store, id, &[FlowCondition::Hs], 2, 4).unwrap();
    assert_eq!(done["result"], as_read(&want));
    assert!(done["result"]["open_loop"]["conditions"][1]["j_mean"].is_number());
    // A campaign's conditions, station, goal and T are its own; an unknown one is 404.
    let a = post_json(r, "/api/v1/robust", &json!({"campaign": id, "x": 300})).await;
    assert_eq!(
        (a.status.as_u16(), a.json()["error"]["field"].clone()),
        (422, json!("x"))
    );
    let a = post_json(r, "/api/v1/robust", &json!({"campaign": 999})).await;
    assert_eq!(a.status, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_robust_bodies_name_their_field() {
    let dir = TempDir::new("robust-bad");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let f = json!({"f": 19.0, "dc": 0.5});
    for (body, field, code) in [
        (json!({}), json!("law"), "invalid_field"),
        (
            json!({"law": "S0", "forcing": f}),
            json!("law"),
            "invalid_field",
        ),
        (
            json!({"forcing": {"f": 19.0, "dc": 1.5}}),
            json!("forcing.dc"),
            "out_of_range",
        ),
        (
            json!({"forcing": {"f": -1.0, "dc": 0.5}}),
            json!("forcing.f"),
            "out_of_range",
        ),
        (
            json!({"forcing": f, "evaluations": 0}),
            json!("evaluations"),
            "out_of_range",
        ),
        (
            json!({"forcing": f, "evaluations": 5000}),
            json!("evaluations"),
            "out_of_range",
        ),
        (
            json!({"forcing": f, "train": "ls", "test": "ls"}),
            json!("test[0]"),
            "invalid_field",
        ),
        (
            json!({"forcing": f, "test": "xs"}),
            json!("test"),
            "invalid_field",
        ),
        (
            json!({"forcing": f, "test": ["hs", "zz"]}),
            json!("test[1]"),
            "invalid_field",
        ),
        (
            json!({"forcing": f, "test": {"custom": {"u1": 5.0, "u2": 9.0, "theta_mm": 0.5}}}),
            json!("test[0].custom.u2"),
            "out_of_range",
        ),
        (
            json!({"forcing": f, "goal": "plant_cost"}),
            json!("goal"),
            "invalid_field",
        ),
        (json!({"forcing": f, "x": -3}), json!("x"), "out_of_range"),
        (json!({"forcing": f, "t": 0}), json!("t"), "out_of_range"),
        (
            json!({"forcing": f, "color": 1}),
            json!("color"),
            "invalid_field",
        ),
    ] {
        let a = post_json(r, "/api/v1/robust", &body).await;
        assert_eq!(a.status, 422, "{body}: {}", a.text());
        assert_eq!(a.error_code(), code, "{body}");
        assert_eq!(a.json()["error"]["field"], field, "{body}: {}", a.text());
    }
    // A law that does not parse: the column of the fault.
    let a = post_json(r, "/api/v1/robust", &json!({"law": "(+ S0 (* 2 S1)"})).await;
    assert_eq!(a.status, 422);
    assert_eq!(a.error_code(), "bad_lisp");
    assert!(
        a.json()["error"]["column"].as_u64().is_some(),
        "{}",
        a.text()
    );
    let a = post_json(r, "/api/v1/robust", &json!({"law": "(+ S0 S99)"})).await;
    assert_eq!(a.error_code(), "bad_lisp", "{}", a.text());
    // Nothing was started by any of them.
    let a = get(r, "/api/v1/robust/1").await;
    assert_eq!(a.status, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_openapi_document_lists_the_science_routes() {
    let dir = TempDir::new("science-openapi");
    let t = test_app(&options(&dir));
    let doc = get(&t.router, "/api/v1/openapi.json").await.json();
    for p in [
        "/api/v1/sysid",
        "/api/v1/sysid/{id}",
        "/api/v1/sysid/{id}/events",
        "/api/v1/robust",
        "/api/v1/robust/{id}",
        "/api/v1/robust/{id}/events",
    ] {
        assert!(doc["paths"][p].is_object(), "{p} missing");
    }
    assert!(doc["paths"]["/api/v1/sysid/{id}"]["delete"].is_object());
    assert!(doc["components"]["schemas"]["JobStatus"].is_object());
    assert!(doc["components"]["schemas"]["SysidJobRequest"]["properties"]["repeats"].is_object());
}
