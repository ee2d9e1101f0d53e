//! The evaluation seam: a campaign hands a batch of requests (a law, a seed, a key) to an
//! [`Evaluator`] and gets back one [`EvalOutcome`] per request, in any order. An evaluator
//! measures; it never normalises, never touches the store or the GP engine: it returns each flow
//! condition's raw numbers ([`Raw`]) and the campaign turns them into J and a cost with the
//! generation's references (`evaluate::combine`), so every evaluator computes the same numbers by
//! construction and results, keyed by (generation, slot, repetition), cannot depend on arrival
//! order, the machine or retries.
//!
//! [`InProcess`] (rayon on this machine's cores, the JIT, one plant per thread) is the default and
//! the first implementation. A failure an evaluator can describe (a crashed or timed-out plant
//! program, a malformed result) is a [`Failure`]: retried up to the [`RetryPolicy`] when the
//! evaluator says it may be, then stored as a bad value with its reason. Only what makes every
//! further evaluation impossible (a plant that cannot be built, a store error in the sink) is an
//! `Err` that stops the campaign.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::gp::Expr;
use crate::jit::{CompiledLaw, Compiler};
use crate::law::InputLayout;

use super::command::CommandPlant;
use super::config::{CampaignConfig, EvaluatorConfig, PlantKind, RetryPolicy};
use super::evaluate::{Raw, Worker};
use super::event::EvaluationState;
use super::{CampaignError, PlantError, WorkerError};

pub mod slurm;

pub use super::request::{Failure, Request, RequestKey};

/// What one request gave: each flow condition's raw numbers, or a failure.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalOutcome {
    pub key: RequestKey,
    /// The attempt this outcome is from (1-based).
    pub attempt: u32,
    /// Wall time of the measurement (not part of any result).
    pub wall_ns: u64,
    /// One entry per flow condition, in the config's order.
    pub result: Result<Vec<Raw>, Failure>,
}

/// Where the caller's side of a batch goes: outcomes as they arrive, and a chance to commit when
/// nothing arrived for a while. Called on the thread that called [`Evaluator::evaluate`].
pub trait Sink {
    /// One request's outcome. An error stops the batch (and the campaign).
    fn outcome(&mut self, o: EvalOutcome) -> Result<(), CampaignError>;
    /// Nothing arrived for [`Sink::poll_interval`]: commit what is pending.
    fn idle(&mut self) -> Result<(), CampaignError>;
    /// The longest an evaluator waits between calls to `outcome` or `idle`.
    fn poll_interval(&self) -> Duration;
    /// Where a request is, when the evaluator knows (a cluster's queue, the node it runs on,
    /// a lost task): for the dashboard only, never part of a result.
    fn state(&mut self, _key: RequestKey, _attempt: u32, _state: &EvaluationState) {}
}

/// Measures batches of requests. One per campaign run, built from the config
/// ([`build`]); it may keep plants, a thread pool, a cluster connection across batches.
pub trait Evaluator: Send {
    /// A short name for logs ("in_process").
    fn name(&self) -> &'static str;

    /// Measure every request of `batch` and hand each outcome to `sink` exactly once, in any
    /// order. When `stop` becomes true, finish or abandon what is in flight and return `Ok`
    /// (requests without an outcome are evaluated again after a resume, with the same seeds).
    /// `Err` only for what stops the campaign; a request that failed is an outcome.
    fn evaluate(
        &mut self,
        batch: &[Request],
        stop: &AtomicBool,
        sink: &mut dyn Sink,
    ) -> Result<(), CampaignError>;
}

/// The evaluator `cfg` asks for, running on `pool` (shared with the campaign's own parallel
/// work: references, the open-loop map).
pub fn build(
    cfg: &CampaignConfig,
    pool: Arc<rayon::ThreadPool>,
) -> Result<Box<dyn Evaluator>, CampaignError> {
    match &cfg.evaluator {
        EvaluatorConfig::InProcess => Ok(Box::new(InProcess::new(cfg, pool)?)),
        EvaluatorConfig::Slurm(s) => Ok(Box::new(slurm::Slurm::new(
            cfg,
            s,
            slurm::client::Client::default(),
        )?)),
    }
}

/// Evaluate `batch` with `evaluator`, trying retryable failures again (with `attempt` counted up)
/// up to `policy.max_attempts`; every request's last outcome goes to `sink`.
pub fn evaluate_with_retry(
    evaluator: &mut dyn Evaluator,
    policy: RetryPolicy,
    batch: &[Request],
    stop: &AtomicBool,
    sink: &mut dyn Sink,
) -> Result<(), CampaignError> {
    struct Retrying<'a> {
        sink: &'a mut dyn Sink,
        max_attempts: u32,
        again: Vec<(RequestKey, u32)>,
    }
    impl Sink for Retrying<'_> {
        fn outcome(&mut self, o: EvalOutcome) -> Result<(), CampaignError> {
            match &o.result {
                Err(f) if f.retryable && o.attempt < self.max_attempts => {
                    tracing::info!(key = %o.key, attempt = o.attempt, reason = %f.reason, "retrying");
                    self.again.push((o.key, o.attempt));
                    Ok(())
                }
                _ => self.sink.outcome(o),
            }
        }
        fn idle(&mut self) -> Result<(), CampaignError> {
            self.sink.idle()
        }
        fn state(&mut self, key: RequestKey, attempt: u32, state: &EvaluationState) {
            self.sink.state(key, attempt, state);
        }
        fn poll_interval(&self) -> Duration {
            self.sink.poll_interval()
        }
    }
    let mut retrying = Retrying {
        sink,
        max_attempts: policy.max_attempts.max(1),
        again: Vec::new(),
    };
    let mut current: Vec<Request> = Vec::new();
    let mut first = true;
    loop {
        let this: &[Request] = if first { batch } else { &current };
        evaluator.evaluate(this, stop, &mut retrying)?;
        first = false;
        if retrying.again.is_empty() || stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        let again = std::mem::take(&mut retrying.again);
        current = again
            .into_iter()
            .filter_map(|(key, attempt)| {
                batch.iter().find(|r| r.key == key).map(|r| Request {
                    attempt: attempt + 1,
                    ..r.clone()
                })
            })
            .collect();
    }
}

/// Workers are built once per thread and lent out per rayon task.
struct Workers {
    cfg: CampaignConfig,
    idle: Mutex<Vec<Worker>>,
}

struct Lease<'w> {
    pool: &'w Workers,
    worker: Option<Result<Worker, Arc<CampaignError>>>,
}

impl Workers {
    fn lease(&self) -> Lease<'_> {
        let idle = self.idle.lock().ok().and_then(|mut v| v.pop());
        Lease {
            pool: self,
            worker: Some(idle.map_or_else(|| Worker::new(&self.cfg, false).map_err(Arc::new), Ok)),
        }
    }
}

impl Drop for Lease<'_> {
    fn drop(&mut self) {
        if let Some(Ok(w)) = self.worker.take()
            && let Ok(mut v) = self.pool.idle.lock()
        {
            v.push(w);
        }
    }
}

/// A sink that keeps every outcome in arrival order, for a caller that needs them all before it
/// acts on any (a generation's reference runs); `.1` is its poll interval.
pub(crate) struct Collect(pub Vec<EvalOutcome>, pub Duration);

impl Sink for Collect {
    fn outcome(&mut self, o: EvalOutcome) -> Result<(), CampaignError> {
        self.0.push(o);
        Ok(())
    }
    fn idle(&mut self) -> Result<(), CampaignError> {
        Ok(())
    }
    fn poll_interval(&self) -> Duration {
        self.1
    }
}

/// One request's measurement, a failure, or what stops the campaign.
type Measured = Result<Result<Vec<Raw>, Failure>, CampaignError>;

/// The job name of an evaluation run by this process (a command plant's program).
const LOCAL_JOB: &str = "local";

/// This machine's name, for the `running on` of a command plant's evaluations.
fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "localhost".to_string())
}

/// The default evaluator: the batch JIT-compiled, then one task per request on a rayon pool,
/// each on a plant of its thread's worker.
pub struct InProcess {
    pool: Arc<rayon::ThreadPool>,
    /// With `plant: "command"`: the user's program, run per request instead of a law and plant
    /// of this process.
    command: Option<CommandPlant>,
    compiler: Compiler,
    layout: InputLayout,
    workers: Workers,
}

impl InProcess {
    pub fn new(
        cfg: &CampaignConfig,
        pool: Arc<rayon::ThreadPool>,
    ) -> Result<InProcess, CampaignError> {
        let command = match cfg.plant {
            PlantKind::Command => Some(
                CommandPlant::new(cfg)
                    .map_err(|e| CampaignError::Plant(PlantError::CommandSetup(e)))?,
            ),
            _ => None,
        };
        Ok(InProcess {
            pool,
            command,
            compiler: Compiler::new()?,
            layout: cfg.gp_config().inputs,
            workers: Workers {
                cfg: cfg.clone(),
                idle: Mutex::new(Vec::new()),
            },
        })
    }

    /// Compile a batch of laws: one module per worker thread's share, in parallel (a large first
    /// generation would otherwise compile on one core while the other waits).
    fn compile(&self, exprs: &[&Expr]) -> Result<Vec<CompiledLaw>, CampaignError> {
        let threads = self.pool.current_num_threads().max(1);
        let owned: Vec<Expr> = exprs.iter().map(|e| (*e).clone()).collect();
        if owned.len() < 64 || threads == 1 {
            return Ok(self.compiler.compile_batch(&owned, &self.layout)?);
        }
        let chunk = owned.len().div_ceil(threads);
        let (compiler, layout) = (&self.compiler, &self.layout);
        let parts: Vec<Result<Vec<_>, _>> = self.pool.install(|| {
            owned
                .par_chunks(chunk)
                .map(|c| compiler.compile_batch(c, layout))
                .collect()
        });
        let mut laws = Vec::with_capacity(owned.len());
        for p in parts {
            laws.extend(p?);
        }
        Ok(laws)
    }
}

impl Evaluator for InProcess {
    fn name(&self) -> &'static str {
        "in_process"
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
        let t0 = Instant::now();
        let laws = match self.command {
            Some(_) => Vec::new(),
            None => {
                let exprs: Vec<&Expr> = batch.iter().map(|r| &r.expr).collect();
                self.compile(&exprs)?
            }
        };
        let compile = t0.elapsed();
        let abort = AtomicBool::new(false);
        // (request, None) when a command run starts; (request, Some((wall, result))) when done.
        let (tx, rx) = mpsc::channel::<(usize, Option<(u64, Measured)>)>();
        if self.command.is_some() {
            // The user's program may run for minutes: say where each request is.
            for r in batch {
                sink.state(
                    r.key,
                    r.attempt,
                    &EvaluationState::Queued {
                        job: LOCAL_JOB.to_string(),
                        reason: "waiting for a thread".to_string(),
                    },
                );
            }
        }
        let interval = sink.poll_interval();
        let (pool, workers, laws, abort_ref) = (&self.pool, &self.workers, &laws, &abort);
        let command = self.command.as_ref();
        std::thread::scope(|s| -> Result<(), CampaignError> {
            s.spawn(move || {
                pool.install(|| {
                    (0..batch.len()).into_par_iter().for_each_init(
                        || workers.lease(),
                        |lease, i| {
                            if stop.load(Ordering::Relaxed) || abort_ref.load(Ordering::Relaxed) {
                                return;
                            }
                            let start = Instant::now();
                            if command.is_some() {
                                let _ = tx.send((i, None));
                            }
                            let out = match (command, lease.worker.as_mut()) {
                                (Some(c), _) => Ok(c.run(&batch[i])),
                                (None, Some(Ok(w))) => w.measure(&laws[i], batch[i].seed).map(Ok),
                                (None, Some(Err(e))) => Err(WorkerError::Setup(e.clone()).into()),
                                (None, None) => Err(CampaignError::Internal("empty lease")),
                            };
                            let wall = start.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
                            // The receiver only goes away on abort.
                            let _ = tx.send((i, Some((wall, out))));
                        },
                    );
                });
            });
            let outcome = (|| -> Result<(), CampaignError> {
                loop {
                    match rx.recv_timeout(interval) {
                        Ok((i, None)) => {
                            let r = &batch[i];
                            let node = hostname();
                            sink.state(
                                r.key,
                                r.attempt,
                                &EvaluationState::Running {
                                    job: LOCAL_JOB.to_string(),
                                    node,
                                },
                            );
                        }
                        Ok((i, Some((wall_ns, out)))) => {
                            let r = &batch[i];
                            sink.outcome(EvalOutcome {
                                key: r.key,
                                attempt: r.attempt,
                                wall_ns,
                                result: out?,
                            })?;
                        }
                        Err(mpsc::RecvTimeoutError::Timeout) => sink.idle()?,
                        Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
                    }
                }
            })();
            if outcome.is_err() {
                abort_ref.store(true, Ordering::Relaxed);
            }
            outcome
        })?;
        tracing::debug!(
            laws = batch.len(),
            compile_ms = compile.as_secs_f64() * 1e3,
            total_ms = t0.elapsed().as_secs_f64() * 1e3,
            "evaluated a batch"
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::RequestId;

    /// Fails each request's first `fail_first` attempts (retryable unless the seed is odd).
    struct Flaky {
        fail_first: u32,
        calls: Vec<usize>,
    }

    impl Evaluator for Flaky {
        fn name(&self) -> &'static str {
            "flaky"
        }
        fn evaluate(
            &mut self,
            batch: &[Request],
            _stop: &AtomicBool,
            sink: &mut dyn Sink,
        ) -> Result<(), CampaignError> {
            self.calls.push(batch.len());
            // Backwards: arrival order is not request order.
            for r in batch.iter().rev() {
                let result = if r.attempt <= self.fail_first {
                    Err(Failure {
                        reason: format!("attempt {}", r.attempt),
                        retryable: r.seed % 2 == 0,
                    })
                } else {
                    Ok(Vec::new())
                };
                sink.outcome(EvalOutcome {
                    key: r.key,
                    attempt: r.attempt,
                    wall_ns: 0,
                    result,
                })?;
            }
            Ok(())
        }
    }

    fn batch(seeds: &[u64]) -> Vec<Request> {
        let expr = Expr::parse("(+ S0 1)").unwrap();
        seeds
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let key = RequestKey::Law(RequestId {
                    generation: 1,
                    slot: i as u32,
                    repetition: 0,
                });
                Request::new(key, expr.clone(), s)
            })
            .collect()
    }

    #[test]
    fn retryable_failures_are_tried_again_up_to_the_limit_and_others_are_not() {
        let stop = AtomicBool::new(false);
        let b = batch(&[2, 3, 4]);
        // One failure each, two attempts allowed: the even seeds succeed on the second try,
        // the odd one (not retryable) comes back failed at once.
        let mut ev = Flaky {
            fail_first: 1,
            calls: Vec::new(),
        };
        let mut sink = Collect(Vec::new(), Duration::from_millis(10));
        let policy = RetryPolicy { max_attempts: 2 };
        evaluate_with_retry(&mut ev, policy, &b, &stop, &mut sink).unwrap();
        assert_eq!(ev.calls, vec![3, 2]);
        assert_eq!(sink.0.len(), 3);
        let mut got: Vec<(u64, u32, bool)> = sink
            .0
            .iter()
            .map(|o| {
                let r = b.iter().find(|r| r.key == o.key).unwrap();
                (r.seed, o.attempt, o.result.is_ok())
            })
            .collect();
        got.sort();
        assert_eq!(got, vec![(2, 2, true), (3, 1, false), (4, 2, true)]);

        // Failing more often than allowed: the last failure is the outcome, with its reason.
        let mut ev = Flaky {
            fail_first: 5,
            calls: Vec::new(),
        };
        let mut sink = Collect(Vec::new(), Duration::from_millis(10));
        let policy = RetryPolicy { max_attempts: 3 };
        evaluate_with_retry(&mut ev, policy, &b[..1], &stop, &mut sink).unwrap();
        assert_eq!(ev.calls, vec![1, 1, 1]);
        assert_eq!(sink.0.len(), 1);
        assert_eq!(sink.0[0].attempt, 3);
        assert_eq!(sink.0[0].result.as_ref().unwrap_err().reason, "attempt 3");
    }

    #[test]
    fn the_evaluator_config_reads_its_kind_and_defaults_in_process() {
        let c: EvaluatorConfig = serde_json::from_str(r#"{"kind": "in_process"}"#).unwrap();
        assert!(c.is_default());
        let c: EvaluatorConfig = serde_json::from_str(r#"{"kind": "slurm"}"#).unwrap();
        assert!(matches!(c, EvaluatorConfig::Slurm(_)));
        assert!(serde_json::from_str::<EvaluatorConfig>(r#"{"kind": "mpi"}"#).is_err());
        // The default is left out of a stored config, so older campaigns keep their hash.
        let json = serde_json::to_value(CampaignConfig::default()).unwrap();
        assert!(json.get("evaluator").is_none() && json.get("retry").is_none());
        let mut cfg = CampaignConfig::default();
        cfg.retry.max_attempts = 0;
        let v = cfg.validate().unwrap_err();
        assert!(v.fields().contains(&"retry.max_attempts"), "{v}");
    }
}
