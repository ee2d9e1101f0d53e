//! 300 generated bad requests (seeded, deterministic): random and mutated configs, truncated
//! JSON, wrong types, huge numbers, deep nesting, bad LISP, bad ids and queries. Every answer
//! must be a 4xx with the error shape — never a 5xx, never a panic — and `/healthz` must still
//! answer afterwards.

#[path = "web/support.rs"]
mod support;

use axum::http::Method;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};

use mlc::campaign::CampaignConfig;
use support::*;

/// Replace one random leaf of `v` by a hostile value.
fn mutate(v: &mut Value, rng: &mut ChaCha8Rng) {
    let hostile = |rng: &mut ChaCha8Rng| -> Value {
        match rng.random_range(0..10) {
            0 => json!(1e308),
            1 => json!(-1e308),
            2 => json!(u64::MAX),
            3 => json!(-1),
            4 => json!("not a number"),
            5 => json!([1, 2, 3]),
            6 => json!({"x": 1}),
            7 => Value::Null,
            8 => json!(true),
            _ => json!(1_000_000_000),
        }
    };
    match v {
        Value::Object(m) if !m.is_empty() => {
            let keys: Vec<String> = m.keys().cloned().collect();
            let k = &keys[rng.random_range(0..keys.len())];
            if rng.random_range(0..4) == 0 {
                *m.get_mut(k).unwrap() = hostile(rng);
            } else {
                mutate(m.get_mut(k).unwrap(), rng);
            }
        }
        Value::Array(a) if !a.is_empty() => {
            let i = rng.random_range(0..a.len());
            mutate(&mut a[i], rng);
        }
        other => *other = hostile(rng),
    }
}

#[tokio::test]
async fn three_hundred_bad_requests_get_4xx_with_the_error_shape() {
    let dir = TempDir::new("fuzz");
    let t = test_app(&options(&dir));
    let r = &t.router;
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let base = serde_json::to_value(CampaignConfig::default()).unwrap();
    let mut counts = std::collections::BTreeMap::new();
    for i in 0..300 {
        let kind = i % 10;
        let (method, uri, body, ctype): (Method, String, Vec<u8>, &str) = match kind {
            // A mutated config: most mutations are invalid; the valid ones are re-mutated
            // until they are not (a valid one would start a campaign).
            0 | 1 => {
                let mut v = base.clone();
                loop {
                    mutate(&mut v, &mut rng);
                    let ok = serde_json::from_value::<CampaignConfig>(v.clone())
                        .map(|c| c.validate().is_ok())
                        .unwrap_or(false);
                    if !ok {
                        break;
                    }
                }
                (
                    Method::POST,
                    "/api/v1/campaigns".into(),
                    v.to_string().into_bytes(),
                    "application/json",
                )
            }
            // Truncated JSON.
            2 => {
                let text = base.to_string();
                let cut = rng.random_range(1..text.len() - 1);
                (
                    Method::POST,
                    "/api/v1/campaigns".into(),
                    text.as_bytes()[..cut].to_vec(),
                    "application/json",
                )
            }
            // Deep nesting.
            3 => {
                let d = rng.random_range(100..5000);
                let text = format!("{}{}", "[".repeat(d), "]".repeat(d));
                let uri = if rng.random_range(0..2) == 0 {
                    "/api/v1/campaigns"
                } else {
                    "/api/v1/laws/parse"
                };
                (
                    Method::POST,
                    uri.into(),
                    text.into_bytes(),
                    "application/json",
                )
            }
            // Preset requests with bad overrides.
            4 => {
                let key = [
                    "gp.generations",
                    "gp.population.first",
                    "t",
                    "gp.nope",
                    "seed",
                    "goal",
                ][rng.random_range(0..6)];
                let val = [
                    json!(0),
                    json!(1e12),
                    json!(-3),
                    json!("x"),
                    json!(null),
                    json!([1]),
                ][rng.random_range(0..6)]
                .clone();
                let preset = ["gmfm", "maxw-ls-200", "no-such-preset"][rng.random_range(0..3)];
                let mut body = json!({"preset": preset, "set": {key: val}});
                // Some overrides are valid (`"t": null` is the plant's default): keep only
                // bad requests, or this would start a campaign.
                if CampaignConfig::from_preset_request(&body).is_ok() {
                    body["set"]["gp.generations"] = json!(0);
                }
                (
                    Method::POST,
                    "/api/v1/campaigns".into(),
                    body.to_string().into_bytes(),
                    "application/json",
                )
            }
            // Bad LISP.
            5 => {
                let bad = [
                    "(+ S0",
                    "(foo S1)",
                    ")",
                    "(+ S0 S1 S2)",
                    "(root (root S0))",
                    "S999999999999",
                    "(* 1e999 S0)",
                    "",
                ][rng.random_range(0..8)];
                let body = json!({"lisp": bad});
                (
                    Method::POST,
                    "/api/v1/laws/parse".into(),
                    body.to_string().into_bytes(),
                    "application/json",
                )
            }
            // Wrong types on the law routes.
            6 => {
                let body = [
                    json!({"lisp": 5}),
                    json!({"lisp": "(+ S0 S1)", "inputs": "x"}),
                    json!({"lisp": "(+ S0 S1)", "inputs": [1, {"a": 1}]}),
                    json!([]),
                    json!({"lisp": "(+ S0 S1)", "inputs": [1]}),
                    json!("text"),
                ][rng.random_range(0..6)]
                .clone();
                (
                    Method::POST,
                    "/api/v1/laws/evaluate".into(),
                    body.to_string().into_bytes(),
                    "application/json",
                )
            }
            // Wrong content type or random bytes.
            7 => {
                let bytes: Vec<u8> = (0..rng.random_range(0..200))
                    .map(|_| rng.random::<u8>())
                    .collect();
                let ct = [
                    "text/plain",
                    "application/json",
                    "application/x-www-form-urlencoded",
                    "",
                ][rng.random_range(0..4)];
                (Method::POST, "/api/v1/campaigns".into(), bytes, ct)
            }
            // Unknown ids, bad hashes, bad queries.
            8 => {
                let uri = [
                    format!("/api/v1/campaigns/{}", rng.random_range(1000..1_000_000)),
                    format!(
                        "/api/v1/campaigns/{}/series?max_points=-{}",
                        1,
                        rng.random_range(1..9)
                    ),
                    "/api/v1/campaigns/1/individuals/xyz".to_string(),
                    format!(
                        "/api/v1/campaigns/{}/generations/{}/individuals?sort=bogus",
                        1, 1
                    ),
                    "/api/v1/campaigns/99999999999999999999999".to_string(),
                    format!(
                        "/api/v1/campaigns/{}/export?format=xml",
                        rng.random_range(1..5)
                    ),
                    "/api/v1/campaigns/1/events?last_event_id=abc".to_string(),
                    format!("/api/v1/maps/{}", rng.random_range(1..100)),
                ][rng.random_range(0..8)]
                .clone();
                (Method::GET, uri, Vec::new(), "")
            }
            // Steering calls on campaigns that do not exist, and a map of a bad config.
            _ => match rng.random_range(0..3) {
                0 => (
                    Method::POST,
                    format!("/api/v1/campaigns/{}/stop", rng.random_range(100..999)),
                    b"{}".to_vec(),
                    "application/json",
                ),
                1 => (
                    Method::DELETE,
                    format!("/api/v1/campaigns/{}", rng.random_range(100..999)),
                    Vec::new(),
                    "",
                ),
                _ => {
                    let mut v = base.clone();
                    mutate(&mut v, &mut rng);
                    v["plant"] = json!("lorenz");
                    let body = json!({"config": v, "seed": 1});
                    (
                        Method::POST,
                        "/api/v1/maps".into(),
                        body.to_string().into_bytes(),
                        "application/json",
                    )
                }
            },
        };
        let body_opt = if body.is_empty() && ctype.is_empty() {
            None
        } else {
            Some((ctype, body.as_slice()))
        };
        let a = if ctype.is_empty() && !body.is_empty() {
            // No content type at all.
            let req = axum::http::Request::builder()
                .method(method.clone())
                .uri(&uri)
                .body(axum::body::Body::from(body.clone()))
                .unwrap();
            use http_body_util::BodyExt;
            use tower::ServiceExt;
            let resp = r.clone().oneshot(req).await.unwrap();
            let status = resp.status();
            let headers = resp.headers().clone();
            let body = resp
                .into_body()
                .collect()
                .await
                .unwrap()
                .to_bytes()
                .to_vec();
            Answer {
                status,
                headers,
                body,
            }
        } else {
            call(r, method.clone(), &uri, body_opt, &[]).await
        };
        assert!(
            a.status.is_client_error(),
            "request {i} ({method} {uri}, {} bytes) answered {}: {}",
            body.len(),
            a.status,
            a.text()
        );
        let code = a.error_code();
        *counts
            .entry(format!("{} {code}", a.status.as_u16()))
            .or_insert(0) += 1;
    }
    // The mix covers the kinds of error the API has.
    for want in [
        "400 malformed_json",
        "422 invalid_field",
        "422 out_of_range",
        "422 bad_lisp",
        "404 not_found",
        "415 unsupported_media_type",
    ] {
        assert!(counts.contains_key(want), "no {want} among {counts:?}");
    }
    let h = get(r, "/healthz").await;
    assert_eq!(h.status, 200);
    assert_eq!(h.json()["ok"], true);
    // No campaign slipped through.
    assert_eq!(get(r, "/api/v1/campaigns").await.json(), json!([]));
}
