//! Every route and every error kind of the REST API through `tower::ServiceExt::oneshot`, over
//! a tiny mean-field campaign run to its end in a temporary database.

#[path = "web/support.rs"]
mod support;

use std::time::Duration;

use axum::http::{Method, StatusCode};
use serde_json::{Value, json};

use mlc::campaign::{self, RunOptions};
use mlc::store::{Durability, Store};
use support::*;

/// A finished tiny campaign in `dir`'s database; returns its id.
fn finished_campaign(dir: &TempDir) -> i64 {
    let mut store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
    let id = campaign::create(&store, &tiny(3, 24, 12, 5)).unwrap();
    campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn read_routes_over_a_finished_campaign() {
    let dir = TempDir::new("read");
    let id = finished_campaign(&dir);
    let t = test_app(&options(&dir));
    let r = &t.router;
    let store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
    let n_evals = store.evaluation_count(id).unwrap();

    let h = get(r, "/healthz").await;
    assert_eq!(h.status, 200);
    assert_eq!(h.json()["ok"], true);
    assert_eq!(h.json()["version"], env!("CARGO_PKG_VERSION"));

    // The list and one campaign.
    let list = get(r, "/api/v1/campaigns").await.json();
    let row = &list.as_array().unwrap()[0];
    assert_eq!(row["id"], id);
    assert_eq!(row["status"], "finished");
    assert_eq!(row["goal"], "plant_cost");
    assert_eq!(row["plant"], "gmfm");
    assert_eq!(row["generation"], 3);
    assert_eq!(row["generations"], 3);
    assert_eq!(row["evaluations"], n_evals);
    assert!(row["expected"].as_u64().unwrap() >= n_evals);
    assert!(row["best_j"].as_f64().is_some());
    let one = get(r, &format!("/api/v1/campaigns/{id}")).await.json();
    assert_eq!(one["config"]["gp"]["generations"], 3);
    assert!(one["summary"]["best"]["lisp"].is_string());
    assert_eq!(one["references"]["generation"], 3);

    // Generations, incrementally.
    let g = get(r, &format!("/api/v1/campaigns/{id}/generations"))
        .await
        .json();
    assert_eq!(g.as_array().unwrap().len(), 3);
    assert!(g[0]["best_lisp"].is_string() && g[0]["complete"] == true);
    assert!(g[0]["statistics"]["j"]["median"].is_number());
    let g = get(r, &format!("/api/v1/campaigns/{id}/generations?after=2"))
        .await
        .json();
    assert_eq!(g.as_array().unwrap().len(), 1);
    assert_eq!(g[0]["generation"], 3);
    let g = get(r, &format!("/api/v1/campaigns/{id}/generations?after=3"))
        .await
        .json();
    assert_eq!(g, json!([]));

    // Series: every point, then downsampled keeping the extremes.
    let s = get(r, &format!("/api/v1/campaigns/{id}/series"))
        .await
        .json();
    assert_eq!(s["generation"], json!([1, 2, 3]));
    assert_eq!(s["best"].as_array().unwrap().len(), 3);
    assert_eq!(s["total_points"], n_evals);
    assert_eq!(s["downsampled"], false);
    assert_eq!(s["points"]["j"].as_array().unwrap().len() as u64, n_evals);
    let js = |v: &Value| -> Vec<f64> {
        v["points"]["j"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(Value::as_f64)
            .collect()
    };
    let all = js(&s);
    let d = get(r, &format!("/api/v1/campaigns/{id}/series?max_points=12"))
        .await
        .json();
    assert_eq!(d["downsampled"], true);
    let few = js(&d);
    assert!(few.len() < all.len() && few.len() <= 18, "{}", few.len());
    let max = all.iter().cloned().fold(f64::MIN, f64::max);
    let min = all.iter().cloned().fold(f64::MAX, f64::min);
    assert!(few.contains(&max) && few.contains(&min), "extremes kept");

    // Individuals of generation 1, sorted and paged.
    let p = get(
        r,
        &format!("/api/v1/campaigns/{id}/generations/1/individuals?sort=j&order=asc&limit=5"),
    )
    .await
    .json();
    assert_eq!(p["total"], 24);
    let rows = p["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 5);
    let j: Vec<f64> = rows.iter().filter_map(|x| x["j"].as_f64()).collect();
    assert!(j.windows(2).all(|w| w[0] <= w[1]), "{j:?}");
    let p2 = get(
        r,
        &format!("/api/v1/campaigns/{id}/generations/1/individuals?sort=size&order=desc&offset=20"),
    )
    .await
    .json();
    assert_eq!(p2["rows"].as_array().unwrap().len(), 4);

    // The best, and that individual in full.
    let best = get(r, &format!("/api/v1/campaigns/{id}/best")).await.json();
    let summary = campaign::summary(&store, id, Duration::ZERO).unwrap();
    assert_eq!(best["lisp"], summary.best.lisp);
    assert_eq!(best["evaluations"], summary.best.evaluations);
    let hash = best["individual"].as_str().unwrap();
    let ind = get(r, &format!("/api/v1/campaigns/{id}/individuals/{hash}"))
        .await
        .json();
    assert_eq!(ind["lisp"], summary.best.lisp);
    assert!(ind["tree"].is_object());
    assert_eq!(
        ind["evaluations"].as_array().unwrap().len(),
        summary.best.evaluations
    );
    assert_eq!(ind["ancestry"][0]["individual"], hash);
    // The genealogy reaches generation 1.
    assert!(
        ind["ancestry"]
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["first_generation"] == 1)
    );

    // Export: the CSV is the store's, byte for byte; the JSON has the store's content.
    let csv = get(r, &format!("/api/v1/campaigns/{id}/export?format=csv")).await;
    assert_eq!(csv.status, 200);
    assert!(
        csv.headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let mut want = Vec::new();
    store.export_csv(id, &mut want).unwrap();
    assert_eq!(csv.body, want);
    let ej = get(r, &format!("/api/v1/campaigns/{id}/export"))
        .await
        .json();
    // Both through the same text parser (serde_json's default float parsing is not exact).
    let want: Value =
        serde_json::from_str(&serde_json::to_string(&store.export_json(id).unwrap()).unwrap())
            .unwrap();
    assert!(ej == want, "the JSON export differs from the store's");

    // The stored map (none on the mean-field model), presets, defaults.
    let m = get(r, &format!("/api/v1/campaigns/{id}/map")).await.json();
    assert_eq!(m["points"], json!([]));
    let presets = get(r, "/api/v1/presets").await.json();
    let names: Vec<&str> = presets
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"maxw-ls-200") && names.contains(&"gmfm"));
    assert!(presets[0]["evaluations"].as_u64().unwrap() >= 1000 + 24 * 100);
    assert!(presets[0]["config"]["gp"].is_object());
    let d = get(r, "/api/v1/config/default").await.json();
    assert_eq!(d["goal"], "max_w");
    assert!(d["limits"]["gp.generations"]["max"].is_number());

    // Figures re-simulated from the stored (law, plant, seed): the same numbers, cached.
    let f = get(
        r,
        &format!("/api/v1/campaigns/{id}/evaluations/1/0/0/figures"),
    )
    .await;
    assert_eq!(f.status, 200, "{}", f.text());
    assert!(
        f.headers["cache-control"]
            .to_str()
            .unwrap()
            .contains("immutable")
    );
    let fv = f.json();
    assert_eq!(
        fv["identical"], true,
        "re-simulation differs from the stored row"
    );
    assert!(fv["figures"].is_object());
    let again = get(
        r,
        &format!("/api/v1/campaigns/{id}/evaluations/1/0/0/figures"),
    )
    .await;
    assert_eq!(again.body, f.body);
    let missing = get(
        r,
        &format!("/api/v1/campaigns/{id}/evaluations/9/0/0/figures"),
    )
    .await;
    assert_eq!(missing.status, 404, "{}", missing.text());
    let rf = get(r, &format!("/api/v1/campaigns/{id}/references/1/figures")).await;
    assert_eq!(rf.status, 200, "{}", rf.text());
    // One law on the campaign's plant.
    let lr = post_json(
        r,
        "/api/v1/laws/run",
        &json!({"lisp": "(* -0.5 S0)", "campaign": id, "seed": 3, "figures": true}),
    )
    .await;
    assert_eq!(lr.status, 200, "{}", lr.text());
    let lv = lr.json();
    assert!(lv["j"].is_number() && lv["figures"].is_object());
    let interp = post_json(
        r,
        "/api/v1/laws/run",
        &json!({"lisp": "(* -0.5 S0)", "campaign": id, "seed": 3, "interpreter": true}),
    )
    .await
    .json();
    assert_eq!(interp["j"], lv["j"], "JIT and interpreter runs agree");
    let bad = post_json(
        r,
        "/api/v1/laws/run",
        &json!({"lisp": "(* S0", "campaign": id}),
    )
    .await;
    assert_eq!(bad.status, 422);
    assert_eq!(bad.error_code(), "bad_lisp");

    // OpenAPI lists the routes.
    let o = get(r, "/api/v1/openapi.json").await.json();
    for p in [
        "/api/v1/campaigns",
        "/api/v1/campaigns/{id}/series",
        "/api/v1/laws/parse",
        "/api/v1/events",
        "/healthz",
    ] {
        assert!(o["paths"][p].is_object(), "openapi lacks {p}");
    }
}

#[tokio::test]
async fn laws_parse_and_evaluate() {
    let dir = TempDir::new("laws");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let p = post_json(
        r,
        "/api/v1/laws/parse",
        &json!({"lisp": "(+ (* 0.5 S0) (sin S1))"}),
    )
    .await;
    assert_eq!(p.status, 200);
    let v = p.json();
    assert_eq!(v["infix"], "0.5 * S0 + sin(S1)");
    assert_eq!(v["size"], 6);
    assert_eq!(v["depth"], 3);
    assert_eq!(v["tree"]["op"], "+");
    assert_eq!(v["inputs"]["sensors"], 2);
    let e = post_json(
        r,
        "/api/v1/laws/evaluate",
        &json!({"lisp": "(+ (* 0.5 S0) (log S1))", "inputs": [2.0, 0.0]}),
    )
    .await
    .json();
    assert_eq!(e["equal"], true);
    assert_eq!(e["jit"], e["interpreter"]);
    let want = 0.5 * 2.0 + (1e-3f64).ln();
    assert_eq!(e["jit"][0].as_f64().unwrap(), want);
    let e = post_json(
        r,
        "/api/v1/laws/evaluate",
        &json!({"lisp": "(* S0 2)", "inputs": ["nan"]}),
    )
    .await
    .json();
    assert_eq!(e["jit"][0], "NaN");
    assert_eq!(e["equal"], true);
    let bad = post_json(
        r,
        "/api/v1/laws/evaluate",
        &json!({"lisp": "(* S0 S1)", "inputs": [1]}),
    )
    .await;
    assert_eq!(bad.status, 422);
    assert_eq!(bad.error_code(), "invalid_field");
    assert_eq!(bad.json()["error"]["field"], "inputs");
}

#[tokio::test]
async fn every_error_kind_has_the_error_shape() {
    let dir = TempDir::new("errors");
    let t = test_app(&options(&dir));
    let r = &t.router;

    // 400: malformed, truncated, trailing text.
    for body in [&b"{\"lisp\": "[..], b"{lisp}", b"{\"lisp\": \"S0\"} x", b""] {
        let a = call(
            r,
            Method::POST,
            "/api/v1/laws/parse",
            Some(("application/json", body)),
            &[],
        )
        .await;
        assert_eq!(a.status, 400, "{:?}", String::from_utf8_lossy(body));
        assert_eq!(a.error_code(), "malformed_json");
    }
    // 422: wrong type and unknown field, with the field path.
    let a = post_json(r, "/api/v1/laws/parse", &json!({"lisp": 5})).await;
    assert_eq!(
        (a.status, a.error_code().as_str()),
        (StatusCode::UNPROCESSABLE_ENTITY, "invalid_field")
    );
    assert_eq!(a.json()["error"]["field"], "lisp");
    let a = post_json(r, "/api/v1/laws/parse", &json!({"lisp": "S0", "lips": 1})).await;
    assert_eq!(a.status, 422);
    assert!(
        a.json()["error"]["message"]
            .as_str()
            .unwrap()
            .contains("lips")
    );
    // 422 bad_lisp with its column.
    let a = post_json(r, "/api/v1/laws/parse", &json!({"lisp": "(+ S0 (foo S1))"})).await;
    assert_eq!(a.status, 422);
    assert_eq!(a.error_code(), "bad_lisp");
    assert_eq!(a.json()["error"]["column"], 8);
    // 422 out_of_range on a config value, naming the field.
    let a = post_json(
        r,
        "/api/v1/campaigns",
        &json!({"plant": "gmfm", "goal": "plant_cost", "references": {"open_loop": "none"},
                "gp": {"generations": 0}}),
    )
    .await;
    assert_eq!(a.status, 422, "{}", a.text());
    assert_eq!(a.error_code(), "out_of_range");
    assert_eq!(a.json()["error"]["field"], "gp.generations");
    // 404: unknown ids, unknown routes, a hash that is not one.
    for uri in [
        "/api/v1/campaigns/999",
        "/api/v1/campaigns/999/series",
        "/api/v1/campaigns/abc",
        "/api/v1/campaigns/1/individuals/zz",
        "/api/v1/nothing-here",
        "/api/v1/maps/77",
        "/missing.js",
    ] {
        let a = get(r, uri).await;
        assert_eq!(a.status, 404, "{uri}");
        assert_eq!(a.error_code(), "not_found", "{uri}");
    }
    // 413 over 1 MiB.
    let big = format!("{{\"lisp\": \"{}\"}}", "S0 ".repeat(400_000));
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse",
        Some(("application/json", big.as_bytes())),
        &[],
    )
    .await;
    assert_eq!(a.status, 413);
    assert_eq!(a.error_code(), "payload_too_large");
    // 415 without a JSON content type.
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse",
        Some(("text/plain", b"{\"lisp\": \"S0\"}")),
        &[],
    )
    .await;
    assert_eq!(a.status, 415);
    assert_eq!(a.error_code(), "unsupported_media_type");
    // 403: a cross-site POST, even a well-formed one.
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse",
        Some(("application/json", b"{\"lisp\": \"S0\"}")),
        &[
            ("origin", "http://evil.example"),
            ("host", "127.0.0.1:8080"),
        ],
    )
    .await;
    assert_eq!(a.status, 403);
    assert_eq!(a.error_code(), "forbidden_origin");
    // The same from the server's own origin passes.
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse",
        Some(("application/json", b"{\"lisp\": \"S0\"}")),
        &[
            ("origin", "http://127.0.0.1:8080"),
            ("host", "127.0.0.1:8080"),
        ],
    )
    .await;
    assert_eq!(a.status, 200);
    // 405.
    let a = call(r, Method::PUT, "/api/v1/campaigns", None, &[]).await;
    assert_eq!(a.status, 405);
    assert_eq!(a.error_code(), "method_not_allowed");
    // 422 on a bad query parameter.
    let a = get(r, "/api/v1/campaigns/1/series?max_points=many").await;
    assert_eq!(a.status, 422);
    assert_eq!(a.error_code(), "invalid_field");
}

#[tokio::test]
async fn token_mode() {
    let dir = TempDir::new("token");
    let mut opts = options(&dir);
    opts.token = Some("s3cret-token".into());
    let t = test_app(&opts);
    let r = &t.router;
    let a = get(r, "/api/v1/campaigns").await;
    assert_eq!(a.status, 401);
    assert_eq!(a.error_code(), "unauthorized");
    assert!(!a.text().contains("s3cret"));
    let a = call(
        r,
        Method::GET,
        "/api/v1/campaigns",
        None,
        &[("authorization", "Bearer wrong")],
    )
    .await;
    assert_eq!(a.status, 401);
    let a = call(
        r,
        Method::GET,
        "/api/v1/campaigns",
        None,
        &[("authorization", "Bearer s3cret-token")],
    )
    .await;
    assert_eq!(a.status, 200);
    // GET (and so EventSource) may carry it in the query; a POST may not.
    assert_eq!(
        get(r, "/api/v1/campaigns?token=s3cret-token").await.status,
        200
    );
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse?token=s3cret-token",
        Some(("application/json", b"{\"lisp\": \"S0\"}")),
        &[],
    )
    .await;
    assert_eq!(a.status, 401);
    // A cross-site POST is refused even with the right token.
    let a = call(
        r,
        Method::POST,
        "/api/v1/laws/parse",
        Some(("application/json", b"{\"lisp\": \"S0\"}")),
        &[
            ("authorization", "Bearer s3cret-token"),
            ("origin", "https://evil.example"),
            ("host", "10.0.0.1:8080"),
        ],
    )
    .await;
    assert_eq!(a.status, 403);
    // Health and the page need no token.
    assert_eq!(get(r, "/healthz").await.status, 200);
    assert_eq!(get(r, "/").await.status, 200);

    // Any other address than loopback refuses to start without a token.
    let mut open = options(&dir);
    open.addr = "0.0.0.0:0".parse().unwrap();
    let e = mlc::web::build_app(&open).err().expect("refused");
    assert!(e.to_string().contains("token"), "{e}");
    open.token = Some("t".into());
    assert!(mlc::web::build_app(&open).is_ok());
}

#[tokio::test]
async fn the_dashboard_is_served_with_client_routing() {
    let dir = TempDir::new("static");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let a = get(r, "/").await;
    assert_eq!(a.status, 200);
    assert!(
        a.headers["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    assert_eq!(a.headers["cache-control"], "no-cache");
    let b = get(r, "/campaigns/3/generation/2").await;
    assert_eq!(b.status, 200);
    assert_eq!(b.body, a.body, "an unknown page path is index.html");
    // No path escapes the embedded directory.
    for p in [
        "/../Cargo.toml",
        "/static/../../Cargo.toml",
        "/%2e%2e/Cargo.toml",
    ] {
        let x = get(r, p).await;
        assert!(!x.text().contains("[package]"), "{p}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_open_loop_map_runs_in_the_background() {
    let dir = TempDir::new("maps");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let body = json!({
        "config": {"preset": "maxw-ls-200", "set": {"t": 0.5, "settle": 0.5, "trace_seconds": 0.5}},
        "seed": 4,
        "grid": {"f_min": 20.0, "f_max": 80.0, "frequencies": 2, "duty_cycles": [0.5]}
    });
    let a = post_json(r, "/api/v1/maps", &body).await;
    assert_eq!(a.status, 202, "{}", a.text());
    let id = a.json()["id"].as_u64().unwrap();
    assert_eq!(a.headers["location"], format!("/api/v1/maps/{id}").as_str());
    wait_for("the map", Duration::from_secs(120), || async {
        get(r, &format!("/api/v1/maps/{id}")).await.json()["status"] != "running"
    })
    .await;
    let m = get(r, &format!("/api/v1/maps/{id}")).await.json();
    assert_eq!(m["status"], "finished", "{m}");
    let points = m["result"]["points"].as_array().unwrap();
    assert_eq!(points.len(), 2);
    assert!(
        points
            .iter()
            .all(|p| p["j_w"].as_f64().is_some_and(|x| x > 0.0))
    );
    assert!(m["result"]["best"].is_object());
    // A verification plant has no open-loop map; a bad grid is named.
    let bad = post_json(r, "/api/v1/maps", &json!({"config": {"preset": "gmfm"}})).await;
    assert_eq!(bad.status, 422);
    let bad = post_json(
        r,
        "/api/v1/maps",
        &json!({"config": {"preset": "maxw-ls-200"}, "grid": {"frequencies": 0}}),
    )
    .await;
    assert_eq!(bad.status, 422);
    assert_eq!(bad.json()["error"]["field"], "grid.frequencies");
}
