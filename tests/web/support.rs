//! Shared by the web tests: a temporary database, a tiny campaign config, the app built for
//! `oneshot` calls, and a real server on 127.0.0.1:0 with a raw SSE reader.
#![allow(dead_code)] // each test binary uses a subset

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderMap, Method, Request, StatusCode};
use http_body_util::BodyExt;
use serde_json::Value;
use tower::ServiceExt;

use mlc::campaign::{CampaignConfig, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::web::{App, ServeOptions};

/// A fresh directory, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("mlc-web-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A mean-field campaign of a few generations: a fraction of a second.
pub fn tiny(generations: usize, first: usize, rest: usize, seed: u64) -> CampaignConfig {
    let mut c = presets::get("gmfm").unwrap();
    c.name = format!("tiny-{seed}");
    c.gp.generations = generations;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first, rest });
    c.seed = seed;
    c.parallelism = 2;
    c
}

/// The preset request form of [`tiny`].
pub fn tiny_request(generations: usize, first: usize, rest: usize, seed: u64) -> Value {
    serde_json::json!({
        "preset": "gmfm",
        "set": {
            "gp.generations": generations,
            "gp.population": {"first": first, "rest": rest},
            "seed": seed,
            "parallelism": 2,
            "name": format!("tiny-{seed}"),
        }
    })
}

pub fn options(dir: &TempDir) -> ServeOptions {
    ServeOptions {
        addr: "127.0.0.1:0".parse().unwrap(),
        db: dir.path("mlc.db"),
        ..ServeOptions::default()
    }
}

/// The app and its router (the shutdown sender must live as long as the app).
pub struct TestApp {
    pub app: Arc<App>,
    pub router: Router,
    pub shutdown: tokio::sync::watch::Sender<bool>,
}

pub fn test_app(opts: &ServeOptions) -> TestApp {
    let (app, shutdown) = mlc::web::build_app(opts).unwrap();
    TestApp {
        router: mlc::web::router(app.clone()),
        app,
        shutdown,
    }
}

pub struct Answer {
    pub status: StatusCode,
    pub headers: HeaderMap,
    pub body: Vec<u8>,
}

impl Answer {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "not JSON ({e}): {:?}",
                String::from_utf8_lossy(&self.body[..self.body.len().min(400)])
            )
        })
    }
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
    /// The error shape, checked: its code.
    pub fn error_code(&self) -> String {
        let v = self.json();
        let e = &v["error"];
        assert!(
            e["message"].as_str().is_some_and(|m| !m.is_empty()),
            "error without a message: {v}"
        );
        e["code"].as_str().expect("error.code").to_string()
    }
}

pub async fn call(
    router: &Router,
    method: Method,
    uri: &str,
    body: Option<(&str, &[u8])>,
    headers: &[(&str, &str)],
) -> Answer {
    let mut b = Request::builder().method(method).uri(uri);
    for (k, v) in headers {
        b = b.header(*k, *v);
    }
    let req = match body {
        Some((ct, bytes)) => b
            .header("content-type", ct)
            .body(Body::from(bytes.to_vec()))
            .unwrap(),
        None => b.body(Body::empty()).unwrap(),
    };
    let resp = router.clone().oneshot(req).await.unwrap();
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
}

pub async fn get(router: &Router, uri: &str) -> Answer {
    call(router, Method::GET, uri, None, &[]).await
}

pub async fn post_json(router: &Router, uri: &str, body: &Value) -> Answer {
    call(
        router,
        Method::POST,
        uri,
        Some(("application/json", body.to_string().as_bytes())),
        &[],
    )
    .await
}

/// Poll until `f` says yes or the time is up.
pub async fn wait_for<F, Fut>(what: &str, timeout: Duration, mut f: F)
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let t0 = Instant::now();
    while !f().await {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Wait until campaign `id` has the given status in the list.
pub async fn wait_status(router: &Router, id: i64, status: &str, timeout: Duration) {
    wait_for(&format!("campaign {id} {status}"), timeout, || async {
        let a = get(router, &format!("/api/v1/campaigns/{id}")).await;
        a.status == StatusCode::OK && a.json()["status"] == status
    })
    .await;
}

// ------------------------------------------------------------------ a raw SSE client

/// One server-sent event.
#[derive(Clone, Debug, PartialEq)]
pub struct Sse {
    pub event: String,
    pub id: Option<String>,
    pub data: String,
}

impl Sse {
    pub fn json(&self) -> Value {
        serde_json::from_str(&self.data).unwrap()
    }
}

/// A minimal HTTP/1.1 SSE reader over a TCP stream (chunked encoding decoded).
pub struct SseClient {
    stream: tokio::io::BufReader<tokio::net::TcpStream>,
    pending: String,
    chunked: bool,
    pub status: u16,
    done: bool,
}

impl SseClient {
    pub async fn connect(
        addr: std::net::SocketAddr,
        path: &str,
        headers: &[(&str, &str)],
    ) -> SseClient {
        use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
        let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
        let mut req =
            format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n");
        for (k, v) in headers {
            req.push_str(&format!("{k}: {v}\r\n"));
        }
        req.push_str("\r\n");
        s.write_all(req.as_bytes()).await.unwrap();
        let mut r = tokio::io::BufReader::new(s);
        let mut line = String::new();
        r.read_line(&mut line).await.unwrap();
        let status: u16 = line
            .split_whitespace()
            .nth(1)
            .unwrap_or("0")
            .parse()
            .unwrap();
        let mut chunked = false;
        loop {
            line.clear();
            r.read_line(&mut line).await.unwrap();
            if line == "\r\n" || line.is_empty() {
                break;
            }
            if line
                .to_ascii_lowercase()
                .starts_with("transfer-encoding: chunked")
            {
                chunked = true;
            }
        }
        SseClient {
            stream: r,
            pending: String::new(),
            chunked,
            status,
            done: false,
        }
    }

    async fn more(&mut self) -> bool {
        use tokio::io::{AsyncBufReadExt, AsyncReadExt};
        if self.done {
            return false;
        }
        if self.chunked {
            let mut size = String::new();
            if self.stream.read_line(&mut size).await.unwrap_or(0) == 0 {
                self.done = true;
                return false;
            }
            let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 {
                self.done = true;
                return false;
            }
            let mut buf = vec![0u8; n + 2];
            if self.stream.read_exact(&mut buf).await.is_err() {
                self.done = true;
                return false;
            }
            self.pending.push_str(&String::from_utf8_lossy(&buf[..n]));
        } else {
            let mut buf = vec![0u8; 8192];
            let n = self.stream.read(&mut buf).await.unwrap_or(0);
            if n == 0 {
                self.done = true;
                return false;
            }
            self.pending.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
        true
    }

    /// The next event (comments such as keep-alives skipped); `None` when the stream ended.
    pub async fn next(&mut self) -> Option<Sse> {
        loop {
            while let Some(end) = self.pending.find("\n\n") {
                let block: String = self.pending[..end].to_string();
                self.pending.drain(..end + 2);
                let mut ev = Sse {
                    event: "message".into(),
                    id: None,
                    data: String::new(),
                };
                let mut any = false;
                for l in block.lines() {
                    if let Some(v) = l.strip_prefix("event:") {
                        ev.event = v.trim_start().to_string();
                        any = true;
                    } else if let Some(v) = l.strip_prefix("id:") {
                        ev.id = Some(v.trim_start().to_string());
                    } else if let Some(v) = l.strip_prefix("data:") {
                        if !ev.data.is_empty() {
                            ev.data.push('\n');
                        }
                        ev.data.push_str(v.strip_prefix(' ').unwrap_or(v));
                        any = true;
                    }
                }
                if any {
                    return Some(ev);
                }
            }
            if !self.more().await {
                return None;
            }
        }
    }

    /// Every event until the stream ends (or the timeout).
    pub async fn until_end(&mut self, timeout: Duration) -> Vec<Sse> {
        let mut v = Vec::new();
        let r = tokio::time::timeout(timeout, async {
            while let Some(e) = self.next().await {
                v.push(e);
            }
        })
        .await;
        assert!(
            r.is_ok(),
            "the stream did not end within {timeout:?}; got {} events",
            v.len()
        );
        v
    }
}

/// A served app on 127.0.0.1:0; the server task ends on drop of the shutdown sender.
pub struct Running {
    pub addr: std::net::SocketAddr,
    pub app: Arc<App>,
    pub stop: tokio::sync::watch::Sender<bool>,
    pub task: tokio::task::JoinHandle<()>,
}

pub async fn serve(opts: ServeOptions) -> Running {
    let server = mlc::web::Server::bind(opts).await.unwrap();
    let addr = server.local_addr().unwrap();
    let app = server.app.clone();
    let stop = server.shutdown_handle();
    let task = tokio::spawn(async move {
        server.run(std::future::pending()).await.unwrap();
    });
    Running {
        addr,
        app,
        stop,
        task,
    }
}

/// A plain HTTP request to a running server, via a fresh connection.
pub async fn http(
    addr: std::net::SocketAddr,
    method: &str,
    path: &str,
    body: Option<&Value>,
) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).await.unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).await.unwrap();
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .unwrap_or("0")
        .parse()
        .unwrap_or(0);
    let body = text
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}
