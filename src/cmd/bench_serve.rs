//! `mlc bench serve`: what serving costs a campaign. In one process and one server on
//! 127.0.0.1, the same campaign runs twice: alone, then while N SSE clients follow every event
//! and R requests per second hit the list, series and individuals routes. Prints the campaign's
//! slowdown ratio and the routes' latency percentiles. A figure to read, never an assertion.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use mlc::campaign::CampaignConfig;
use mlc::web::{ServeOptions, Server};

#[derive(Args, Debug)]
pub struct ServeBenchArgs {
    /// The campaign (a preset name); the standard experiment by default.
    #[arg(long, default_value = "maxw-ls-200")]
    pub preset: String,
    /// Overrides as PATH=JSON (repeatable), e.g. --set gp.generations=5.
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// SSE clients following the second run.
    #[arg(long, default_value_t = 50)]
    pub clients: usize,
    /// API requests per second during the second run (list, series, individuals in turn).
    #[arg(long, default_value_t = 100)]
    pub rate: u32,
    /// Print the figures as JSON.
    #[arg(long)]
    pub json: bool,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// One request on a fresh connection; the time to the whole answer, in ms.
async fn timed_get(addr: SocketAddr, path: &str) -> Option<(u16, f64)> {
    let t0 = Instant::now();
    let mut s = tokio::net::TcpStream::connect(addr).await.ok()?;
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.ok()?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.ok()?;
    let status = std::str::from_utf8(&buf[..buf.len().min(16)])
        .ok()?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some((status, t0.elapsed().as_secs_f64() * 1e3))
}

/// An SSE follower: counts the events of every campaign until told to stop.
async fn follow(addr: SocketAddr, events: Arc<AtomicU64>, stop: Arc<AtomicBool>) {
    let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else {
        return;
    };
    let req =
        format!("GET /api/v1/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n");
    if s.write_all(req.as_bytes()).await.is_err() {
        return;
    }
    let mut buf = vec![0u8; 64 * 1024];
    while !stop.load(Ordering::Relaxed) {
        match tokio::time::timeout(Duration::from_millis(200), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return,
            Ok(Ok(n)) => {
                let k = buf[..n].windows(7).filter(|w| w == b"\nevent:").count();
                events.fetch_add(k as u64, Ordering::Relaxed);
            }
            Err(_) => {}
        }
    }
}

async fn submit(addr: SocketAddr, body: &Value) -> Result<i64> {
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    let b = body.to_string();
    let req = format!(
        "POST /api/v1/campaigns HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{b}",
        b.len()
    );
    s.write_all(req.as_bytes()).await?;
    let mut out = String::new();
    s.read_to_string(&mut out).await?;
    let body = out.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    let v: Value = serde_json::from_str(body).with_context(|| format!("create answered {out}"))?;
    v["id"]
        .as_i64()
        .with_context(|| format!("create answered {v}"))
}

/// Submit and wait for the end; the campaign's wall time.
async fn run_once(
    server_addr: SocketAddr,
    app: &Arc<mlc::web::App>,
    body: &Value,
) -> Result<(i64, f64)> {
    let t0 = Instant::now();
    let id = submit(server_addr, body).await?;
    let a = app.clone();
    tokio::task::spawn_blocking(move || a.manager.wait(id, None)).await?;
    Ok((id, t0.elapsed().as_secs_f64()))
}

/// `mlc bench serve --json` (a non-finite time is `null`).
#[derive(Serialize)]
struct ServeReport<'a> {
    preset: &'a str,
    set: &'a [String],
    alone_s: f64,
    loaded_s: f64,
    slowdown: f64,
    clients: usize,
    rate: u32,
    sse_events_received: u64,
    requests: usize,
    p50_ms: f64,
    p99_ms: f64,
    routes: &'a [RouteRow],
}

/// One route's latencies under load.
#[derive(Serialize)]
struct RouteRow {
    route: &'static str,
    requests: usize,
    errors: usize,
    p50_ms: f64,
    p99_ms: f64,
    max_ms: f64,
}

pub fn run(args: ServeBenchArgs) -> Result<()> {
    let mut set = serde_json::Map::new();
    for s in &args.set {
        let (k, v) = mlc::campaign::overrides::parse_set_argument(s)
            .map_err(|e| anyhow::anyhow!("--set {s}: {e}"))?;
        set.insert(k, v);
    }
    let request = json!({"preset": args.preset, "set": Value::Object(set)});
    let cfg = CampaignConfig::from_preset_request(&request)
        .map_err(|e| anyhow::anyhow!("the campaign: {e}"))?;
    let dir = std::env::temp_dir().join(format!("mlc-bench-serve-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let db = dir.join("bench.db");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    let result = rt.block_on(async {
        let server = Server::bind(ServeOptions {
            addr: "127.0.0.1:0".parse()?,
            db: db.clone(),
            ..ServeOptions::default()
        })
        .await?;
        let addr = server.local_addr()?;
        let app = server.app.clone();
        let stop_server = server.shutdown_handle();
        let served = tokio::spawn(server.run(std::future::pending()));

        eprintln!(
            "bench serve: {} ({} evaluations expected), alone ...",
            args.preset,
            mlc::campaign::expected_evaluations(&cfg)
        );
        let (_, alone) = run_once(addr, &app, &request).await?;

        eprintln!(
            "bench serve: again with {} SSE clients and {} requests/s ...",
            args.clients, args.rate
        );
        let stop = Arc::new(AtomicBool::new(false));
        let events = Arc::new(AtomicU64::new(0));
        let followers: Vec<_> = (0..args.clients)
            .map(|_| tokio::spawn(follow(addr, events.clone(), stop.clone())))
            .collect();
        tokio::time::sleep(Duration::from_millis(200)).await;
        let latencies: Arc<std::sync::Mutex<Vec<(usize, f64, u16)>>> = Default::default();
        let load = {
            let stop = stop.clone();
            let lat = latencies.clone();
            let rate = args.rate.max(1);
            tokio::spawn(async move {
                let mut tick =
                    tokio::time::interval(Duration::from_secs_f64(1.0 / f64::from(rate)));
                tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
                let mut k = 0usize;
                // The first campaign (finished) is always there; the running one is the second.
                while !stop.load(Ordering::Relaxed) {
                    tick.tick().await;
                    let route = k % 3;
                    let path = match route {
                        0 => "/api/v1/campaigns".to_string(),
                        1 => "/api/v1/campaigns/2/series?max_points=2000".to_string(),
                        _ => "/api/v1/campaigns/1/generations/2/individuals?limit=100".to_string(),
                    };
                    k += 1;
                    let lat = lat.clone();
                    tokio::spawn(async move {
                        if let Some((status, ms)) = timed_get(addr, &path).await
                            && let Ok(mut v) = lat.lock()
                        {
                            v.push((route, ms, status));
                        }
                    });
                }
            })
        };
        let (_, loaded) = run_once(addr, &app, &request).await?;
        stop.store(true, Ordering::Relaxed);
        let _ = load.await;
        for f in followers {
            let _ = f.await;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let _ = stop_server.send(true);
        let _ = served.await;
        let lat = latencies.lock().map(|v| v.clone()).unwrap_or_default();
        anyhow::Ok((alone, loaded, lat, events.load(Ordering::Relaxed)))
    });
    let _ = std::fs::remove_dir_all(&dir);
    let (alone, loaded, lat, events) = result?;
    if lat.is_empty() {
        bail!("no request was answered");
    }
    let names = ["list", "series", "individuals"];
    let mut rows = Vec::new();
    let mut all: Vec<f64> = lat.iter().map(|x| x.1).collect();
    all.sort_by(f64::total_cmp);
    for (r, name) in names.iter().enumerate() {
        let mut v: Vec<f64> = lat.iter().filter(|x| x.0 == r).map(|x| x.1).collect();
        v.sort_by(f64::total_cmp);
        let errors = lat.iter().filter(|x| x.0 == r && x.2 != 200).count();
        rows.push(RouteRow {
            route: name,
            requests: v.len(),
            errors,
            p50_ms: percentile(&v, 0.5),
            p99_ms: percentile(&v, 0.99),
            max_ms: v.last().copied().unwrap_or(f64::NAN),
        });
    }
    if args.json {
        let report = ServeReport {
            preset: &args.preset,
            set: &args.set,
            alone_s: alone,
            loaded_s: loaded,
            slowdown: loaded / alone,
            clients: args.clients,
            rate: args.rate,
            sse_events_received: events,
            requests: lat.len(),
            p50_ms: percentile(&all, 0.5),
            p99_ms: percentile(&all, 0.99),
            routes: &rows,
        };
        println!("{}", super::to_json(&report)?);
        return Ok(());
    }
    println!(
        "campaign {}: alone {alone:.2} s, with {} SSE clients + {} req/s {loaded:.2} s: slowdown x{:.3} (goal <= 1.10)",
        args.preset,
        args.clients,
        args.rate,
        loaded / alone
    );
    println!("SSE events received by all clients: {events}");
    println!(
        "{:<12} {:>8} {:>7} {:>9} {:>9} {:>9}",
        "route", "requests", "errors", "p50 ms", "p99 ms", "max ms"
    );
    for r in &rows {
        println!(
            "{:<12} {:>8} {:>7} {:>9.2} {:>9.2} {:>9.2}",
            r.route, r.requests, r.errors, r.p50_ms, r.p99_ms, r.max_ms
        );
    }
    println!(
        "all routes: p50 {:.2} ms, p99 {:.2} ms (goal p99 <= 20 ms)",
        percentile(&all, 0.5),
        percentile(&all, 0.99)
    );
    Ok(())
}
