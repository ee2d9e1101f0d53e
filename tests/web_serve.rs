//! The `mlc serve` binary: SIGTERM during a campaign exits 0 within 5 s with everything
//! committed, a restart resumes the campaign and it ends with the same content hash as an
//! uninterrupted run; a non-loopback address without a token refuses to start.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use mlc::campaign::{self, CampaignConfig, RunOptions};
use mlc::store::{Durability, Store};

mod common;
use common::TempDir;

struct Server {
    child: Child,
    addr: SocketAddr,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Start `mlc serve` on a free port; the address is read from what it prints.
fn start(db: &Path) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(db)
        .env_remove("MLC_TOKEN")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut addr = None;
    let mut line = String::new();
    for _ in 0..10 {
        line.clear();
        if out.read_line(&mut line).unwrap() == 0 {
            break;
        }
        if let Some(rest) = line.trim().strip_prefix("open http://") {
            addr = rest.trim_end_matches('/').parse().ok();
            break;
        }
    }
    // Keep draining stdout so the child never blocks on a full pipe.
    std::thread::spawn(move || {
        let mut sink = Vec::new();
        let _ = out.read_to_end(&mut sink);
    });
    Server {
        child,
        addr: addr.expect("mlc serve printed where to open the page"),
    }
}

fn http(addr: SocketAddr, method: &str, path: &str, body: Option<&Value>) -> (u16, Value) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let body = body.map(|b| b.to_string()).unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let status = text.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    (status, serde_json::from_str(body).unwrap_or(Value::Null))
}

fn sigterm_and_wait(server: &mut Server) -> (i32, Duration) {
    let t0 = Instant::now();
    // SAFETY: sending a signal to our own child process by its pid.
    unsafe {
        libc::kill(server.child.id() as i32, libc::SIGTERM);
    }
    loop {
        if let Some(st) = server.child.try_wait().unwrap() {
            return (st.code().unwrap_or(-1), t0.elapsed());
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "mlc serve did not exit on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn campaign_request() -> Value {
    json!({
        "preset": "gmfm",
        "set": {"gp.generations": 12, "gp.population": {"first": 400, "rest": 300},
                "seed": 77, "parallelism": 2, "name": "sigterm"}
    })
}

#[test]
fn sigterm_commits_and_a_restart_finishes_with_the_same_hash() {
    let dir = TempDir::new("sigterm");
    let db = dir.0.join("a.db");
    let mut s = start(&db);
    let (st, created) = http(
        s.addr,
        "POST",
        "/api/v1/campaigns",
        Some(&campaign_request()),
    );
    assert_eq!(st, 201, "{created}");
    let id = created["id"].as_i64().unwrap();
    let t0 = Instant::now();
    loop {
        let (_, c) = http(s.addr, "GET", &format!("/api/v1/campaigns/{id}"), None);
        if c["status"] == "running" && c["generation"].as_u64().unwrap_or(0) >= 1 {
            break;
        }
        assert_ne!(
            c["status"], "finished",
            "the campaign ended before it could be interrupted"
        );
        assert!(t0.elapsed() < Duration::from_secs(60), "never running: {c}");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, took) = sigterm_and_wait(&mut s);
    assert_eq!(code, 0, "exit status after SIGTERM");
    assert!(took < Duration::from_secs(5), "took {took:?}");
    {
        let store = Store::open(&db, Durability::Normal).unwrap();
        let row = store.campaign(id).unwrap().unwrap();
        assert_eq!(
            row.status.as_str(),
            "running",
            "shutdown keeps it resumable"
        );
        let cfg: CampaignConfig = serde_json::from_str(&row.config_json).unwrap();
        let n = store.evaluation_count(id).unwrap();
        assert!(
            n > 0 && n < campaign::expected_evaluations(&cfg),
            "{n} evaluations"
        );
    }

    // The next start resumes it by itself.
    let mut s2 = start(&db);
    let t0 = Instant::now();
    loop {
        let (_, c) = http(s2.addr, "GET", &format!("/api/v1/campaigns/{id}"), None);
        if c["status"] == "finished" {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "not finished: {c}");
        std::thread::sleep(Duration::from_millis(50));
    }
    let (code, _) = sigterm_and_wait(&mut s2);
    assert_eq!(code, 0);

    // An uninterrupted run of the same stored config.
    let store = Store::open(&db, Durability::Normal).unwrap();
    let cfg: CampaignConfig =
        serde_json::from_str(&store.campaign(id).unwrap().unwrap().config_json).unwrap();
    let mut fresh = Store::open(dir.0.join("b.db"), Durability::Normal).unwrap();
    let fid = campaign::create(&fresh, &cfg).unwrap();
    campaign::run(&mut fresh, fid, &RunOptions::default(), &mut |_| {}).unwrap();
    assert_eq!(
        store.content_hash(id).unwrap(),
        fresh.content_hash(fid).unwrap(),
        "the interrupted and resumed campaign differs from an uninterrupted one"
    );
}

#[test]
fn a_public_address_needs_a_token() {
    let dir = TempDir::new("public");
    let out = Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(["serve", "--addr", "0.0.0.0:0", "--db"])
        .arg(dir.0.join("x.db"))
        .env_remove("MLC_TOKEN")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("token"), "{err}");
}
