//! A real server on 127.0.0.1:0: campaigns created, steered and followed over HTTP and SSE — a
//! script's session end to end, a client that connects mid-campaign, a reconnect with
//! `Last-Event-ID` (no gap, no duplicate), 50 clients that all see every generation, a slow
//! reader that is told `lagged`, and the steering routes (stop, resume, delete's 409).

#[path = "web/support.rs"]
mod support;

use std::time::Duration;

use serde_json::{Value, json};

use mlc::store::{Durability, Store};
use support::*;

const T: Duration = Duration::from_secs(60);

async fn create(addr: std::net::SocketAddr, body: &Value) -> i64 {
    let (status, text) = http(addr, "POST", "/api/v1/campaigns", Some(body)).await;
    assert_eq!(status, 201, "{text}");
    serde_json::from_str::<Value>(&text).unwrap()["id"]
        .as_i64()
        .unwrap()
}

fn seqs(events: &[Sse]) -> Vec<u64> {
    events
        .iter()
        .filter_map(|e| e.id.as_ref().map(|i| i.parse().unwrap()))
        .collect()
}

fn generations(events: &[Sse]) -> Vec<u64> {
    events
        .iter()
        .filter(|e| e.event == "generation")
        .map(|e| e.json()["generation"].as_u64().unwrap())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_script_creates_follows_and_exports_a_campaign() {
    let dir = TempDir::new("script");
    let s = serve(options(&dir)).await;
    // The all-campaigns stream, connected before the campaign exists.
    let mut global = SseClient::connect(s.addr, "/api/v1/events", &[]).await;
    assert_eq!(global.status, 200);
    let id = create(s.addr, &tiny_request(3, 30, 15, 21)).await;
    // From the first event on (?last_event_id=0 replays what was published before we came).
    let mut c = SseClient::connect(
        s.addr,
        &format!("/api/v1/campaigns/{id}/events?last_event_id=0"),
        &[],
    )
    .await;
    assert_eq!(c.status, 200);
    let events = c.until_end(T).await;
    let names: Vec<&str> = events.iter().map(|e| e.event.as_str()).collect();
    assert_eq!(names.first(), Some(&"started"), "{names:?}");
    assert_eq!(names.last(), Some(&"ended"), "{names:?}");
    assert_eq!(generations(&events), [1, 2, 3]);
    assert!(names.contains(&"progress") && names.contains(&"references"));
    let s_ = seqs(&events);
    assert_eq!(
        s_,
        (1..=s_.len() as u64).collect::<Vec<_>>(),
        "ids are 1, 2, 3, ..."
    );
    let end = events.last().unwrap().json();
    assert_eq!(end["reason"]["kind"], "finished");
    assert_eq!(end["campaign_id"], id);
    // Progress events are coalesced: far fewer than the evaluations.
    let progress: Vec<Value> = events
        .iter()
        .filter(|e| e.event == "progress")
        .map(Sse::json)
        .collect();
    let coalesced: u64 = progress
        .iter()
        .map(|p| p["coalesced"].as_u64().unwrap())
        .sum();
    let store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
    assert_eq!(coalesced, store.evaluation_count(id).unwrap());
    assert!(progress.last().unwrap()["expected"].as_u64().unwrap() > 0);

    // The best law, then the CSV export row by row against the store.
    let (st, best) = http(s.addr, "GET", &format!("/api/v1/campaigns/{id}/best"), None).await;
    assert_eq!(st, 200);
    let best: Value = serde_json::from_str(&best).unwrap();
    let summary = mlc::campaign::summary(&store, id, Duration::ZERO).unwrap();
    assert_eq!(best["lisp"], summary.best.lisp);
    let (st, csv) = http(
        s.addr,
        "GET",
        &format!("/api/v1/campaigns/{id}/export?format=csv"),
        None,
    )
    .await;
    assert_eq!(st, 200);
    let csv = dechunk(&csv);
    let rows: Vec<&str> = csv.lines().collect();
    let evals = store.evaluations(id).unwrap();
    assert_eq!(
        rows.len(),
        evals.len() + 1,
        "header + one row per evaluation"
    );
    for (row, e) in rows[1..].iter().zip(&evals) {
        let f: Vec<&str> = row.split(',').collect();
        assert_eq!(f[0].parse::<u32>().unwrap(), e.generation);
        assert_eq!(f[1].parse::<u32>().unwrap(), e.slot);
        assert_eq!(f[2].parse::<u32>().unwrap(), e.repetition);
        assert_eq!(u64::from_str_radix(f[3], 16).unwrap(), e.individual);
        assert_eq!(f[6].parse::<f64>().unwrap().to_bits(), e.j.to_bits());
        assert_eq!(f[12], if e.bad { "1" } else { "0" });
    }
    // The global stream saw the same events, with ids "{campaign}:{seq}".
    let mut seen = Vec::new();
    while let Some(e) = tokio::time::timeout(T, global.next()).await.unwrap() {
        let ended = e.event == "ended";
        seen.push(e);
        if ended {
            break;
        }
    }
    let ids: Vec<String> = seen.iter().filter_map(|e| e.id.clone()).collect();
    let want: Vec<String> = s_.iter().map(|n| format!("{id}:{n}")).collect();
    assert_eq!(ids, want);
    // Shutdown ends every stream, the global one too.
    let _ = s.stop.send(true);
    let rest = global.until_end(Duration::from_secs(10)).await;
    assert!(rest.is_empty());
    tokio::time::timeout(Duration::from_secs(10), s.task)
        .await
        .unwrap()
        .unwrap();
}

/// Undo HTTP/1.1 chunked transfer coding of a body read raw.
fn dechunk(raw: &str) -> String {
    let mut out = String::new();
    let mut rest = raw;
    loop {
        let Some((size, tail)) = rest.split_once("\r\n") else {
            return raw.to_string();
        };
        let Ok(n) = usize::from_str_radix(size.trim(), 16) else {
            return raw.to_string();
        };
        if n == 0 {
            return out;
        }
        out.push_str(&tail[..n]);
        rest = &tail[n + 2..];
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reconnects_replay_without_gap_or_duplicate_and_50_clients_see_everything() {
    let dir = TempDir::new("replay");
    let s = serve(options(&dir)).await;
    let id = create(s.addr, &tiny_request(6, 60, 40, 33)).await;
    let path = format!("/api/v1/campaigns/{id}/events");

    // 50 clients that follow from the start.
    let mut followers = Vec::new();
    for _ in 0..50 {
        let addr = s.addr;
        let p = format!("{path}?last_event_id=0");
        followers.push(tokio::spawn(async move {
            let mut c = SseClient::connect(addr, &p, &[]).await;
            c.until_end(T).await
        }));
    }

    // One that reads up to the second generation, drops the connection, and comes back.
    let mut a = SseClient::connect(s.addr, &format!("{path}?last_event_id=0"), &[]).await;
    let mut first = Vec::new();
    while let Some(e) = a.next().await {
        let g2 = e.event == "generation" && e.json()["generation"] == 2;
        first.push(e);
        if g2 {
            break;
        }
    }
    drop(a);
    let last_id = first.last().unwrap().id.clone().unwrap();
    // One that connects now, mid-campaign, without an id: live events only.
    let mut mid = SseClient::connect(s.addr, &path, &[]).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    let mut b = SseClient::connect(s.addr, &path, &[("Last-Event-ID", &last_id)]).await;
    let second = b.until_end(T).await;
    let mut all = seqs(&first);
    all.extend(seqs(&second));
    let n = all.len() as u64;
    assert_eq!(all, (1..=n).collect::<Vec<_>>(), "no gap, no duplicate");
    let mut gens = generations(&first);
    gens.extend(generations(&second));
    assert_eq!(gens, [1, 2, 3, 4, 5, 6]);

    let late = mid.until_end(T).await;
    let g = generations(&late);
    assert!(!g.is_empty() && *g.last().unwrap() == 6, "{g:?}");
    assert!(g.windows(2).all(|w| w[1] == w[0] + 1));
    assert_eq!(late.last().unwrap().event, "ended");

    for f in followers {
        let ev = f.await.unwrap();
        assert_eq!(generations(&ev), [1, 2, 3, 4, 5, 6]);
        assert_eq!(seqs(&ev), (1..=n).collect::<Vec<_>>());
    }
    // A reconnect with an id far past the buffer's end is told to resync.
    let mut r = SseClient::connect(s.addr, &path, &[("Last-Event-ID", "999999")]).await;
    let e = r.next().await.unwrap();
    assert_eq!(e.event, "resync");
    let _ = s.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_reader_is_told_it_lagged() {
    let dir = TempDir::new("lagged");
    let mut opts = options(&dir);
    opts.replay_buffer = 64;
    opts.broadcast_buffer = 64;
    let store = Store::open(dir.path("mlc.db"), Durability::Normal).unwrap();
    let id = mlc::campaign::create(&store, &tiny(1, 20, 10, 1)).unwrap();
    drop(store);
    opts.resume_interrupted = false;
    let s = serve(opts).await;
    let mut c = SseClient::connect(s.addr, &format!("/api/v1/campaigns/{id}/events"), &[]).await;
    assert_eq!(c.status, 200);
    tokio::time::sleep(Duration::from_millis(100)).await;
    // Far more than the socket buffers hold, published while the client reads nothing (the
    // way a campaign thread publishes: it never waits).
    let law = "(+ S0 S1)".repeat(2000);
    for g in 1..=3000u32 {
        s.app.hub.publish_value(
            id,
            json!({"event": "generation", "campaign_id": id, "generation": g, "best_lisp": law}),
        );
    }
    let mut saw_lagged = false;
    let mut gens = 0;
    let r = tokio::time::timeout(T, async {
        while let Some(e) = c.next().await {
            match e.event.as_str() {
                "lagged" => {
                    assert!(e.json()["missed"].as_u64().unwrap() > 0);
                    saw_lagged = true;
                }
                "generation" => {
                    gens += 1;
                    if e.json()["generation"] == 3000 {
                        break;
                    }
                }
                _ => {}
            }
        }
    })
    .await;
    assert!(r.is_ok(), "the stream stalled");
    assert!(saw_lagged, "a reader that fell behind was not told");
    assert!(gens < 3000, "it cannot have seen every event");
    // The server still answers.
    let (st, _) = http(s.addr, "GET", "/healthz", None).await;
    assert_eq!(st, 200);
    let _ = s.stop.send(true);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stop_resume_delete_and_live_fields() {
    let dir = TempDir::new("steer");
    let t = test_app(&options(&dir));
    let r = &t.router;
    // A campaign long enough to be caught running.
    let a = post_json(r, "/api/v1/campaigns", &tiny_request(40, 200, 200, 8)).await;
    assert_eq!(a.status, 201, "{}", a.text());
    let id = a.json()["id"].as_i64().unwrap();
    assert_eq!(
        a.headers["location"].to_str().unwrap(),
        format!("/api/v1/campaigns/{id}")
    );
    wait_for("evaluations", T, || async {
        let v = get(r, &format!("/api/v1/campaigns/{id}")).await.json();
        v["status"] == "running" && v["evaluations"].as_u64().unwrap_or(0) > 0
    })
    .await;
    // A second one waits in the queue (one at a time).
    let q = post_json(r, "/api/v1/campaigns", &tiny_request(2, 20, 10, 9)).await;
    let qid = q.json()["id"].as_i64().unwrap();
    let row = get(r, &format!("/api/v1/campaigns/{qid}")).await.json();
    assert_eq!(row["status"], "queued");
    assert_eq!(row["queue_position"], 0);
    // Deleting a running or queued campaign is a conflict.
    let d = axum_delete(r, id).await;
    assert_eq!(d.status, 409);
    assert_eq!(d.error_code(), "conflict");
    assert_eq!(axum_delete(r, qid).await.status, 409);
    let live = get(r, "/api/v1/campaigns").await.json();
    let mine = live
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["id"] == id)
        .unwrap();
    assert_eq!(mine["status"], "running");
    assert!(mine["expected"].as_u64().unwrap() >= 8000);
    // Stop: 202, then stopped with everything committed.
    let st = post_json(r, &format!("/api/v1/campaigns/{id}/stop"), &json!({})).await;
    assert_eq!(st.status, 202);
    assert_eq!(st.json()["id"], id);
    wait_status(r, id, "stopped", T).await;
    let before = get(r, &format!("/api/v1/campaigns/{id}")).await.json()["evaluations"]
        .as_u64()
        .unwrap();
    assert!(before > 0);
    // The queued one ran meanwhile; it finishes and can be deleted.
    wait_status(r, qid, "finished", T).await;
    assert_eq!(axum_delete(r, qid).await.status, 204);
    assert_eq!(
        get(r, &format!("/api/v1/campaigns/{qid}")).await.status,
        404
    );
    // Resume: it goes on from where it stopped; stop it again and delete it.
    let re = post_json(r, &format!("/api/v1/campaigns/{id}/resume"), &json!({})).await;
    assert_eq!(re.status, 202, "{}", re.text());
    wait_for("more evaluations", T, || async {
        let v = get(r, &format!("/api/v1/campaigns/{id}")).await.json();
        v["evaluations"].as_u64().unwrap_or(0) > before
    })
    .await;
    let again = post_json(r, &format!("/api/v1/campaigns/{id}/resume"), &json!({})).await;
    assert_eq!(again.status, 409, "resuming a running campaign");
    post_json(r, &format!("/api/v1/campaigns/{id}/stop"), &json!({})).await;
    wait_status(r, id, "stopped", T).await;
    assert_eq!(axum_delete(r, id).await.status, 204);
    assert_eq!(
        post_json(r, "/api/v1/campaigns/424242/stop", &json!({}))
            .await
            .status,
        404
    );
    t.app.manager.shutdown(Duration::from_secs(5));
}

async fn axum_delete(r: &axum::Router, id: i64) -> Answer {
    call(
        r,
        axum::http::Method::DELETE,
        &format!("/api/v1/campaigns/{id}"),
        None,
        &[],
    )
    .await
}
