//! Background jobs of the science routes (`/sysid`, `/robust`): a request becomes a job on its
//! own thread (one running job per kind: each uses every core), its progress is a `watch`
//! channel that the worker threads update and any number of clients read (a status to poll and
//! an SSE stream of snapshots), and a stop flag the job checks between runs. A job that fails or
//! panics is recorded as failed with its error; the async runtime never waits on one. Jobs live
//! in memory only; the last few are kept.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::Json;
use axum::http::{StatusCode, header};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use serde_json::{Value, json};
use tokio::sync::watch;
use utoipa::ToSchema;

use super::events::KEEP_ALIVE;
use crate::web::error::ApiError;

/// Finished jobs kept per kind for polling.
const KEEP_JOBS: usize = 16;
/// Shortest time between two progress events of one stream (10 per second).
const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);

/// Where a job is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Running,
    Finished,
    Failed,
    /// Stopped on request (`DELETE`) or by the server's shutdown.
    Cancelled,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Phase::Running => "running",
            Phase::Finished => "finished",
            Phase::Failed => "failed",
            Phase::Cancelled => "cancelled",
        }
    }
}

/// What the watchers of a job see.
#[derive(Clone, Debug)]
struct State {
    phase: Phase,
    done: usize,
    total: usize,
    result: Option<Arc<Value>>,
    error: Option<String>,
    elapsed_s: Option<f64>,
}

/// One job.
pub struct Job {
    pub id: u64,
    kind: &'static str,
    request: Value,
    started: Instant,
    started_ms: i64,
    stop: AtomicBool,
    state: watch::Sender<State>,
}

/// The status of a job: what `POST` answers, `GET` polls and the stream's snapshots carry.
#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct JobStatus {
    pub id: u64,
    /// `sysid` or `robust`.
    pub kind: String,
    pub status: Phase,
    /// The stop flag is set and the job has not ended yet.
    pub stopping: bool,
    /// Runs done and runs in all (simulations of the plant, in the order the job does them).
    pub done: usize,
    pub total: usize,
    /// `done / total` (0 before the first run).
    pub fraction: f64,
    /// The request as the job runs it (defaults filled in).
    #[schema(value_type = Object)]
    pub request: Value,
    /// The library's report once finished; null before.
    #[schema(value_type = Object)]
    pub result: Value,
    pub error: Option<String>,
    pub started_ms: i64,
    pub elapsed_s: f64,
    /// From the rate of the runs so far.
    pub eta_s: Option<f64>,
}

impl Job {
    /// Report `done` of `total` runs (called from worker threads; out-of-order calls never move
    /// the count back).
    pub fn progress(&self, done: usize, total: usize) {
        self.state.send_modify(|s| {
            s.done = s.done.max(done);
            s.total = total;
        });
    }

    /// Set by `DELETE` and on shutdown; the job checks it between runs.
    pub fn stop_flag(&self) -> &AtomicBool {
        &self.stop
    }

    fn status(&self, with_result: bool) -> JobStatus {
        let s = self.state.borrow();
        let elapsed_s = s
            .elapsed_s
            .unwrap_or_else(|| self.started.elapsed().as_secs_f64());
        let fraction = if s.total > 0 {
            s.done as f64 / s.total as f64
        } else {
            0.0
        };
        let eta_s = (s.phase == Phase::Running && s.done > 0 && s.total >= s.done)
            .then(|| elapsed_s / s.done as f64 * (s.total - s.done) as f64);
        JobStatus {
            id: self.id,
            kind: self.kind.to_string(),
            status: s.phase,
            stopping: s.phase == Phase::Running && self.stop.load(Ordering::Relaxed),
            done: s.done,
            total: s.total,
            fraction,
            request: self.request.clone(),
            result: match (&s.result, with_result) {
                (Some(v), true) => (**v).clone(),
                _ => Value::Null,
            },
            error: s.error.clone(),
            started_ms: self.started_ms,
            elapsed_s,
            eta_s,
        }
    }
}

/// The jobs of one kind.
#[derive(Default)]
pub struct Jobs {
    inner: Mutex<(u64, BTreeMap<u64, Arc<Job>>)>,
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a job panicked".into())
}

impl Jobs {
    fn lock(&self) -> std::sync::MutexGuard<'_, (u64, BTreeMap<u64, Arc<Job>>)> {
        // A poisoned lock still holds consistent data (inserts and removals only).
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Start `run` on its own thread as job `kind`; `Conflict` while another job of the kind
    /// runs. `run` returns the result or the error text; a panic is a failure too.
    pub fn start<F>(
        &self,
        kind: &'static str,
        request: Value,
        total: usize,
        run: F,
    ) -> Result<Arc<Job>, ApiError>
    where
        F: FnOnce(&Job) -> Result<Value, String> + Send + 'static,
    {
        let job = {
            let mut g = self.lock();
            if let Some(j) =
                g.1.values()
                    .find(|j| j.state.borrow().phase == Phase::Running)
            {
                return Err(ApiError::Conflict(format!(
                    "{kind} job {} is still running (one at a time: it uses every core); \
                     wait for it or cancel it with DELETE /api/v1/{kind}/{}",
                    j.id, j.id
                )));
            }
            g.0 += 1;
            let (state, _) = watch::channel(State {
                phase: Phase::Running,
                done: 0,
                total,
                result: None,
                error: None,
                elapsed_s: None,
            });
            let job = Arc::new(Job {
                id: g.0,
                kind,
                request,
                started: Instant::now(),
                started_ms: now_ms(),
                stop: AtomicBool::new(false),
                state,
            });
            g.1.insert(job.id, job.clone());
            while g.1.len() > KEEP_JOBS {
                let Some(oldest) =
                    g.1.iter()
                        .find(|(_, j)| j.state.borrow().phase != Phase::Running)
                        .map(|(k, _)| *k)
                else {
                    break;
                };
                g.1.remove(&oldest);
            }
            job
        };
        let j = job.clone();
        std::thread::Builder::new()
            .name(format!("{kind}-{}", job.id))
            .spawn(move || {
                let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&j)))
                    .unwrap_or_else(|p| Err(format!("the job panicked: {}", panic_text(&*p))));
                let elapsed = j.started.elapsed().as_secs_f64();
                let stopped = j.stop.load(Ordering::Relaxed);
                j.state.send_modify(|s| {
                    s.elapsed_s = Some(elapsed);
                    match out {
                        Ok(v) => {
                            s.phase = Phase::Finished;
                            s.result = Some(Arc::new(v));
                        }
                        Err(e) => {
                            s.phase = if stopped {
                                Phase::Cancelled
                            } else {
                                Phase::Failed
                            };
                            s.error = Some(e);
                        }
                    }
                });
            })
            .map_err(|e| {
                self.lock().1.remove(&job.id);
                ApiError::Internal(format!("starting the {kind} thread: {e}"))
            })?;
        Ok(job)
    }

    fn find(&self, kind: &str, id: u64) -> Result<Arc<Job>, ApiError> {
        self.lock()
            .1
            .get(&id)
            .cloned()
            .ok_or_else(|| ApiError::not_found(format!("no {kind} job {id}")))
    }

    /// Ask every running job to stop (the server is shutting down).
    pub fn stop_all(&self) {
        for j in self.lock().1.values() {
            j.stop.store(true, Ordering::Relaxed);
        }
    }
}

/// The read, stop and event-stream handlers of one kind of job, the same for every kind but for
/// the registry (`app.$jobs`), the kind's name and the paths of its OpenAPI entries (which must
/// be literals, hence a macro rather than a generic function).
macro_rules! job_handlers {
    ($jobs:ident, $kind:expr, $path:tt, $events_path:tt, $result:tt) => {
        #[utoipa::path(get, path = $path, params(("id" = u64, Path)),
            responses((status = 200, body = crate::web::routes::jobs::JobStatus, description = $result),
                      (status = 404, body = crate::web::error::ErrorResponse)))]
        pub async fn get(
            axum::extract::State(app): axum::extract::State<std::sync::Arc<crate::web::App>>,
            crate::web::extract::ApiPath(id): crate::web::extract::ApiPath<u64>,
        ) -> Result<axum::Json<crate::web::routes::jobs::JobStatus>, crate::web::error::ApiError> {
            crate::web::routes::jobs::get(&app.$jobs, $kind, id)
        }

        #[utoipa::path(delete, path = $path, params(("id" = u64, Path)),
            responses((status = 202, body = crate::web::routes::jobs::JobStatus, description = "a running job is stopping"),
                      (status = 204, description = "an ended job is forgotten"),
                      (status = 404, body = crate::web::error::ErrorResponse)))]
        pub async fn delete(
            axum::extract::State(app): axum::extract::State<std::sync::Arc<crate::web::App>>,
            crate::web::extract::ApiPath(id): crate::web::extract::ApiPath<u64>,
        ) -> Result<axum::response::Response, crate::web::error::ApiError> {
            crate::web::routes::jobs::delete(&app.$jobs, $kind, id)
        }

        #[utoipa::path(get, path = $events_path, params(("id" = u64, Path)),
            responses((status = 200, description = "text/event-stream of progress snapshots, then finished, failed or cancelled"),
                      (status = 404, body = crate::web::error::ErrorResponse)))]
        pub async fn events(
            axum::extract::State(app): axum::extract::State<std::sync::Arc<crate::web::App>>,
            crate::web::extract::ApiPath(id): crate::web::extract::ApiPath<u64>,
        ) -> Result<axum::response::Response, crate::web::error::ApiError> {
            crate::web::routes::jobs::events(&app.$jobs, $kind, id, app.shutdown.clone())
        }
    };
}
pub(crate) use job_handlers;

/// `202 Accepted` with the new job's status and its `Location`.
pub fn accepted(job: &Job) -> Response {
    (
        StatusCode::ACCEPTED,
        [(header::LOCATION, format!("/api/v1/{}/{}", job.kind, job.id))],
        Json(job.status(false)),
    )
        .into_response()
}

/// `GET .../{id}`: the status, with the result once finished.
pub fn get(jobs: &Jobs, kind: &str, id: u64) -> Result<Json<JobStatus>, ApiError> {
    Ok(Json(jobs.find(kind, id)?.status(true)))
}

/// `DELETE .../{id}`: a running job is asked to stop (202, it ends `cancelled`); an ended one
/// is forgotten (204).
pub fn delete(jobs: &Jobs, kind: &str, id: u64) -> Result<Response, ApiError> {
    let job = jobs.find(kind, id)?;
    if job.state.borrow().phase == Phase::Running {
        job.stop.store(true, Ordering::Relaxed);
        return Ok((StatusCode::ACCEPTED, Json(job.status(false))).into_response());
    }
    jobs.lock().1.remove(&id);
    Ok(StatusCode::NO_CONTENT.into_response())
}

fn snapshot(job: &Job) -> (SseEvent, Option<SseEvent>) {
    let s = job.status(false);
    let mut v = serde_json::to_value(&s).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        // The request is in the status answer; a stream carries the moving parts.
        o.remove("request");
        o.remove("result");
    }
    let progress = SseEvent::default().event("progress").data(v.to_string());
    let end = (s.status != Phase::Running).then(|| {
        SseEvent::default().event(s.status.name()).data(
            json!({"id": s.id, "kind": s.kind, "status": s.status, "error": s.error,
                   "elapsed_s": s.elapsed_s})
            .to_string(),
        )
    });
    (progress, end)
}

/// `GET .../{id}/events`: snapshots of the job as `progress` events (at most 10 per second;
/// each is the whole state, so a client that reconnects misses nothing), then one
/// `finished`, `failed` or `cancelled` event, and the stream ends.
pub fn events(
    jobs: &Jobs,
    kind: &str,
    id: u64,
    shutdown: watch::Receiver<bool>,
) -> Result<Response, ApiError> {
    struct Follow {
        job: Arc<Job>,
        rx: watch::Receiver<State>,
        shutdown: watch::Receiver<bool>,
        sent: bool,
        end: Option<SseEvent>,
        over: bool,
    }
    let job = jobs.find(kind, id)?;
    let start = Follow {
        rx: job.state.subscribe(),
        job,
        shutdown,
        sent: false,
        end: None,
        over: false,
    };
    let stream = futures_util::stream::unfold(start, |mut f| async move {
        if let Some(end) = f.end.take() {
            f.over = true;
            return Some((Ok::<_, Infallible>(end), f));
        }
        if f.over {
            return None;
        }
        if f.sent {
            // Coalesce: wait out the interval, then for the next change.
            tokio::time::sleep(PROGRESS_INTERVAL).await;
            tokio::select! {
                r = f.rx.changed() => {
                    if r.is_err() {
                        return None;
                    }
                }
                _ = f.shutdown.changed() => return None,
            }
        }
        f.rx.borrow_and_update();
        f.sent = true;
        let (progress, end) = snapshot(&f.job);
        // The terminal event follows the last snapshot; then the stream ends.
        f.end = end;
        Some((Ok(progress), f))
    });
    Ok(Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE))
        .into_response())
}
