//! The Slurm evaluator: each batch of requests becomes a manifest and one job array on the
//! shared `work_dir`; the campaign's thread polls the result files (the ground truth) and the
//! tasks' states (advice: which are queued, where each runs), hands every result to the sink as
//! it appears, and turns a task that ended, or vanished, without its results into retryable
//! failures of its requests, with the reason Slurm gives and the tail of the task's log. The
//! campaign's retry policy then submits those requests again as a new array; what is still
//! failing after the last attempt is stored as a bad value with its reason.
//!
//! It never writes the database (the sink does, on this thread) and never measures anything
//! itself; every job it submitted is cancelled on stop and when it is dropped.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::campaign::config::{CampaignConfig, Violation, Violations};
use crate::campaign::evaluator::{EvalOutcome, Evaluator, Failure, Request, Sink};
use crate::campaign::event::EvaluationState;
use crate::campaign::{CampaignError, WorkerError};

use super::client::{Client, Submission, TaskState};
use super::manifest::{self, LOGS, MANIFEST, Manifest, RESULTS, ResultFile, SCRIPT};
use super::settings::SlurmSettings;

/// Polls in a row that must find a task ended (or without any record) and its results still
/// missing before they count as lost: a result renamed into place just as the task ended, or
/// seen late through a network file system's attribute cache, gets one more look.
const LOST_AFTER_POLLS: u32 = 2;
/// Consecutive failed state queries (a busy controller) that stop the campaign.
const MAX_QUERY_FAILURES: u32 = 10;

pub struct Slurm {
    cfg: CampaignConfig,
    settings: SlurmSettings,
    client: Client,
    /// `work_dir/<run tag>`: this run's batches.
    run_dir: PathBuf,
    mlc: String,
    batches: u32,
    /// Jobs submitted and not yet finished: cancelled on stop and on drop.
    active: Vec<String>,
}

impl std::fmt::Debug for Slurm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slurm")
            .field("run_dir", &self.run_dir)
            .field("active", &self.active)
            .finish_non_exhaustive()
    }
}

fn worker_error(what: impl std::fmt::Display) -> CampaignError {
    WorkerError::Slurm(what.to_string()).into()
}

impl Slurm {
    /// The evaluator for `cfg` with `settings`, talking to Slurm through `client`.
    pub fn new(
        cfg: &CampaignConfig,
        settings: &SlurmSettings,
        client: Client,
    ) -> Result<Slurm, CampaignError> {
        let violations = settings.violations("evaluator");
        if !violations.is_empty() {
            return Err(CampaignError::Config(Violations(
                violations
                    .into_iter()
                    .map(|(field, message)| Violation { field, message })
                    .collect(),
            )));
        }
        let mlc = match &settings.mlc {
            Some(m) => m.clone(),
            None => std::env::current_exe()
                .map_err(|e| worker_error(format!("this executable's path: {e}")))?
                .display()
                .to_string(),
        };
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis());
        let tag: String = cfg
            .name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .take(40)
            .collect();
        let run_dir = Path::new(&settings.work_dir).join(format!(
            "mlc-{}-s{}-{}-{stamp}",
            if tag.is_empty() { "campaign" } else { &tag },
            cfg.seed,
            std::process::id()
        ));
        std::fs::create_dir_all(&run_dir)
            .map_err(|e| worker_error(format!("{}: {e}", run_dir.display())))?;
        Ok(Slurm {
            cfg: cfg.clone(),
            settings: settings.clone(),
            client,
            run_dir,
            mlc,
            batches: 0,
            active: Vec::new(),
        })
    }

    /// Chunk size for `n` requests: the configured one, larger when the array would exceed
    /// `max_array_size` tasks.
    fn chunk(&self, n: usize) -> usize {
        self.settings
            .chunk
            .max(n.div_ceil(self.settings.max_array_size.max(1)))
            .max(1)
    }

    /// Write the batch's files and submit its array; returns (batch dir, manifest, job id).
    fn submit(&mut self, batch: &[Request]) -> Result<(PathBuf, Manifest, String), CampaignError> {
        self.batches += 1;
        let dir = self.run_dir.join(format!("batch-{:05}", self.batches));
        for d in [dir.join(RESULTS), dir.join(LOGS)] {
            std::fs::create_dir_all(&d)
                .map_err(|e| worker_error(format!("{}: {e}", d.display())))?;
        }
        let m = Manifest::new(&self.cfg, self.chunk(batch.len()), batch);
        let manifest_path = dir.join(MANIFEST);
        m.write(&manifest_path).map_err(worker_error)?;
        let script = dir.join(SCRIPT);
        manifest::write_atomically(
            &script,
            manifest::task_script(&self.mlc, &manifest_path, self.settings.cpus_per_task)
                .as_bytes(),
        )
        .map_err(worker_error)?;
        let s = &self.settings;
        let mut extra = vec![format!("--cpus-per-task={}", s.cpus_per_task)];
        extra.extend(s.sbatch_args.iter().cloned());
        let sub = Submission {
            job_name: format!("mlc-s{}-b{}", self.cfg.seed, self.batches),
            script,
            indices: (0..m.tasks() as u32).collect(),
            limit: s.max_running,
            partition: s.partition.clone(),
            account: s.account.clone(),
            time_limit: s.time_limit.clone(),
            extra,
            output: dir.join(LOGS).join("%A_%a.out"),
            chdir: dir.clone(),
        };
        let job = self.client.submit(&sub).map_err(worker_error)?;
        tracing::info!(job = %job, tasks = m.tasks(), requests = batch.len(), dir = %dir.display(), "submitted a job array");
        self.active.push(job.clone());
        Ok((dir, m, job))
    }

    fn cancel(&mut self, job: &str) {
        if let Err(e) = self.client.cancel(&[job.to_string()]) {
            tracing::warn!(job, error = %e, "scancel");
        }
        self.active.retain(|j| j != job);
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        if !self.active.is_empty()
            && let Err(e) = self.client.cancel(&self.active)
        {
            tracing::warn!(jobs = ?self.active, error = %e, "scancel on drop");
        }
        // Only when empty: a kept batch stays.
        let _ = std::fs::remove_dir(&self.run_dir);
    }
}

/// What the poll loop knows of one array task.
struct Task {
    positions: std::ops::Range<usize>,
    /// Polls in a row that found it ended or without a record, results still missing.
    dead_polls: u32,
    last: Option<EvaluationState>,
}

/// Why task `index` of `job` is lost, for the bad value's reason.
fn lost_reason(job: &str, index: usize, state: Option<&TaskState>, log: &Path) -> String {
    let what = match state {
        Some(TaskState::Ended { state, node, exit }) => {
            let on = if node.is_empty() {
                String::new()
            } else {
                format!(" on {node}")
            };
            let exit = if exit.is_empty() {
                String::new()
            } else {
                format!(" (exit {exit})")
            };
            format!("ended {state}{on}{exit}")
        }
        _ => "left no record in Slurm (cancelled before it started, or its record expired)"
            .to_string(),
    };
    let tail = std::fs::read_to_string(log)
        .ok()
        .map(|t| {
            let t = t.trim_end();
            let start = t.char_indices().rev().nth(300).map_or(0, |(i, _)| i);
            t[start..].replace('\n', " | ")
        })
        .filter(|t| !t.is_empty());
    match tail {
        Some(t) => format!("array task {job}_{index} {what} without its result; log: {t}"),
        None => format!("array task {job}_{index} {what} without its result"),
    }
}

impl Evaluator for Slurm {
    fn name(&self) -> &'static str {
        "slurm"
    }

    fn evaluate(
        &mut self,
        batch: &[Request],
        stop: &AtomicBool,
        sink: &mut dyn Sink,
    ) -> Result<(), CampaignError> {
        if batch.is_empty() {
            return Ok(());
        }
        let (dir, m, job) = self.submit(batch)?;
        let mut tasks: BTreeMap<usize, Task> = (0..m.tasks())
            .map(|i| {
                (
                    i,
                    Task {
                        positions: m.positions(i),
                        dead_polls: 0,
                        last: None,
                    },
                )
            })
            .collect();
        let mut delivered = vec![false; batch.len()];
        let mut lost_any = false;
        let mut query_failures = 0;
        let poll = Duration::from_millis(self.settings.poll_ms);
        loop {
            // Results first: they are what counts.
            for t in tasks.values() {
                for p in t.positions.clone() {
                    if delivered[p] {
                        continue;
                    }
                    let path = manifest::result_path(&dir, p);
                    let Ok(bytes) = std::fs::read(&path) else {
                        continue;
                    };
                    let outcome = match serde_json::from_slice::<ResultFile>(&bytes) {
                        Ok(f) if f.key == batch[p].key && f.attempt == batch[p].attempt => {
                            f.outcome()
                        }
                        Ok(_) => EvalOutcome {
                            key: batch[p].key,
                            attempt: batch[p].attempt,
                            wall_ns: 0,
                            result: Err(Failure {
                                reason: format!("{} is another request's result", path.display()),
                                retryable: false,
                            }),
                        },
                        Err(e) => EvalOutcome {
                            key: batch[p].key,
                            attempt: batch[p].attempt,
                            wall_ns: 0,
                            result: Err(Failure {
                                reason: format!("{} does not parse: {e}", path.display()),
                                retryable: false,
                            }),
                        },
                    };
                    delivered[p] = true;
                    sink.outcome(outcome)?;
                }
            }
            tasks.retain(|_, t| t.positions.clone().any(|p| !delivered[p]));
            if tasks.is_empty() {
                break;
            }
            if stop.load(Ordering::Relaxed) {
                // What has no result is evaluated again after a resume, with the same seeds.
                self.cancel(&job);
                return Ok(());
            }
            let states = match self.client.tasks(&job) {
                Ok(s) => {
                    query_failures = 0;
                    Some(s)
                }
                Err(e) => {
                    query_failures += 1;
                    tracing::warn!(job = %job, error = %e, "reading the job's state");
                    if query_failures >= MAX_QUERY_FAILURES {
                        self.cancel(&job);
                        return Err(worker_error(e));
                    }
                    None
                }
            };
            if let Some(states) = states {
                let mut lost = Vec::new();
                for (&i, t) in tasks.iter_mut() {
                    let st = states.get(&(i as u32));
                    let now = match st {
                        Some(TaskState::Pending { reason }) => Some(EvaluationState::Queued {
                            job: format!("{job}_{i}"),
                            reason: reason.clone(),
                        }),
                        Some(TaskState::Running { node }) => Some(EvaluationState::Running {
                            job: format!("{job}_{i}"),
                            node: node.clone(),
                        }),
                        Some(TaskState::Ended { .. }) | None => None,
                    };
                    match now {
                        Some(s) => {
                            t.dead_polls = 0;
                            if t.last.as_ref() != Some(&s) {
                                for p in t.positions.clone().filter(|&p| !delivered[p]) {
                                    sink.state(batch[p].key, batch[p].attempt, &s);
                                }
                                t.last = Some(s);
                            }
                        }
                        None => {
                            t.dead_polls += 1;
                            if t.dead_polls > LOST_AFTER_POLLS {
                                let log = dir.join(LOGS).join(format!("{job}_{i}.out"));
                                lost.push((i, lost_reason(&job, i, st, &log)));
                            }
                        }
                    }
                }
                for (i, reason) in lost {
                    lost_any = true;
                    let Some(t) = tasks.remove(&i) else { continue };
                    tracing::info!(job = %job, task = i, %reason, "array task lost");
                    let missing: Vec<usize> = t.positions.filter(|&p| !delivered[p]).collect();
                    for p in missing {
                        delivered[p] = true;
                        let s = EvaluationState::Lost {
                            job: format!("{job}_{i}"),
                            reason: reason.clone(),
                        };
                        sink.state(batch[p].key, batch[p].attempt, &s);
                        sink.outcome(EvalOutcome {
                            key: batch[p].key,
                            attempt: batch[p].attempt,
                            wall_ns: 0,
                            result: Err(Failure {
                                reason: reason.clone(),
                                retryable: true,
                            }),
                        })?;
                    }
                }
                if tasks.is_empty() {
                    break;
                }
            }
            // Sleep until the next poll, in steps the sink allows between its calls.
            let until = Instant::now() + poll;
            while Instant::now() < until && !stop.load(Ordering::Relaxed) {
                sink.idle()?;
                std::thread::sleep(
                    sink.poll_interval()
                        .min(until.saturating_duration_since(Instant::now()))
                        .max(Duration::from_millis(1)),
                );
            }
        }
        self.active.retain(|j| *j != job);
        if !lost_any
            && !self.settings.keep_files
            && let Err(e) = std::fs::remove_dir_all(&dir)
        {
            tracing::warn!(dir = %dir.display(), error = %e, "removing a batch directory");
        }
        Ok(())
    }
}
