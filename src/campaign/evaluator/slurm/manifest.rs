//! The files between the campaign and its array tasks, and the task's side (`mlc worker`).
//!
//! A batch directory holds `manifest.json` (the campaign config that builds the plant, the
//! requests with their keys, seeds and LISP, the chunk size), `task.sh` (what `sbatch` runs),
//! `logs/` and `results/`. Task `i` evaluates requests `[i * chunk, (i + 1) * chunk)` with the
//! in-process evaluator (the same code as a campaign on one machine, so the numbers are the same
//! bits) and writes `results/<position>.json` for each, atomically (a temporary file renamed), so
//! a result file that exists is complete. Floats cross as their IEEE bits: JSON's decimal form
//! would not bring NaN back, and bit-exact results are the point. A worker never opens the store.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::campaign::Raw;
use crate::campaign::config::{CampaignConfig, EvaluatorConfig};
use crate::campaign::evaluator::{
    EvalOutcome, Evaluator, Failure, InProcess, Request, RequestKey, Sink,
};
use crate::campaign::{CampaignError, WorkerError};
use crate::gp::Expr;

/// Version of the manifest and result formats; a worker refuses another.
pub const FORMAT: u32 = 1;

pub const MANIFEST: &str = "manifest.json";
pub const RESULTS: &str = "results";
pub const LOGS: &str = "logs";
pub const SCRIPT: &str = "task.sh";

#[derive(Debug, Error)]
pub enum ManifestError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a manifest of this mlc: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("{path}: format {found}, this mlc reads format {FORMAT}")]
    Format { path: PathBuf, found: u32 },
    #[error("index {index} is past the manifest's {tasks} tasks (0 to {last})", last = tasks.saturating_sub(1))]
    Index { index: usize, tasks: usize },
    #[error("request at position {position}: {what}")]
    Request { position: usize, what: String },
    #[error("evaluation: {0}")]
    Campaign(#[from] CampaignError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> ManifestError + '_ {
    move |source| ManifestError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// One request as it crosses to a task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ManifestRequest {
    pub key: RequestKey,
    pub lisp: String,
    pub seed: u64,
    pub attempt: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: u32,
    /// The campaign's config (its evaluator set to in-process: a task evaluates here).
    pub config: CampaignConfig,
    /// Requests per array task.
    pub chunk: usize,
    pub requests: Vec<ManifestRequest>,
}

impl Manifest {
    pub fn new(cfg: &CampaignConfig, chunk: usize, batch: &[Request]) -> Manifest {
        let mut config = cfg.clone();
        config.evaluator = EvaluatorConfig::InProcess;
        Manifest {
            format: FORMAT,
            config,
            chunk: chunk.max(1),
            requests: batch
                .iter()
                .map(|r| ManifestRequest {
                    key: r.key,
                    lisp: r.lisp.clone(),
                    seed: r.seed,
                    attempt: r.attempt,
                })
                .collect(),
        }
    }

    /// Array tasks this manifest needs.
    pub fn tasks(&self) -> usize {
        self.requests.len().div_ceil(self.chunk.max(1))
    }

    /// Positions of task `index`'s requests.
    pub fn positions(&self, index: usize) -> std::ops::Range<usize> {
        let c = self.chunk.max(1);
        let start = (index * c).min(self.requests.len());
        start..((index + 1) * c).min(self.requests.len())
    }

    pub fn read(path: &Path) -> Result<Manifest, ManifestError> {
        let text = std::fs::read_to_string(path).map_err(io(path))?;
        let m: Manifest = serde_json::from_str(&text).map_err(|source| ManifestError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        if m.format != FORMAT {
            return Err(ManifestError::Format {
                path: path.to_path_buf(),
                found: m.format,
            });
        }
        Ok(m)
    }

    pub fn write(&self, path: &Path) -> Result<(), ManifestError> {
        let text = serde_json::to_string(self).map_err(|source| ManifestError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        write_atomically(path, text.as_bytes())
    }
}

/// One condition's [`Raw`] as bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RawBits {
    pub k: u64,
    pub w: u64,
    pub own: u64,
    pub c_mu: u64,
    pub duty: u64,
    pub dominant_hz: u64,
    pub bad: bool,
}

impl From<&Raw> for RawBits {
    fn from(r: &Raw) -> RawBits {
        RawBits {
            k: r.k.to_bits(),
            w: r.w.to_bits(),
            own: r.own.to_bits(),
            c_mu: r.c_mu.to_bits(),
            duty: r.duty.to_bits(),
            dominant_hz: r.dominant_hz.to_bits(),
            bad: r.bad,
        }
    }
}

impl From<&RawBits> for Raw {
    fn from(r: &RawBits) -> Raw {
        Raw {
            k: f64::from_bits(r.k),
            w: f64::from_bits(r.w),
            own: f64::from_bits(r.own),
            c_mu: f64::from_bits(r.c_mu),
            duty: f64::from_bits(r.duty),
            dominant_hz: f64::from_bits(r.dominant_hz),
            bad: r.bad,
        }
    }
}

/// What a task writes for one request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultFile {
    pub format: u32,
    pub key: RequestKey,
    pub attempt: u32,
    pub wall_ns: u64,
    /// The node that measured it (`hostname`).
    pub node: String,
    /// One entry per flow condition, or the failure.
    pub result: Result<Vec<RawBits>, Failure>,
}

impl ResultFile {
    pub fn outcome(&self) -> EvalOutcome {
        EvalOutcome {
            key: self.key,
            attempt: self.attempt,
            wall_ns: self.wall_ns,
            result: self
                .result
                .as_ref()
                .map(|v| v.iter().map(Raw::from).collect())
                .map_err(Clone::clone),
        }
    }
}

/// The result file of the request at `position`.
pub fn result_path(batch_dir: &Path, position: usize) -> PathBuf {
    batch_dir.join(RESULTS).join(format!("{position}.json"))
}

/// Write `bytes` to `path` so that a reader sees all or nothing: a temporary file in the same
/// directory, flushed, then renamed over `path`.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), ManifestError> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map_or_else(|| "file".into(), |n| n.to_string_lossy().into_owned());
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// What [`run_task`] did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskReport {
    pub evaluated: usize,
    pub failed: usize,
}

/// The array task `index` of the manifest at `manifest_path`: evaluate its chunk with the
/// in-process evaluator on `threads` threads and write each result file. A request whose law
/// does not parse gets a failure result (a bug, not bad luck: not retried).
pub fn run_task(
    manifest_path: &Path,
    index: usize,
    threads: usize,
) -> Result<TaskReport, ManifestError> {
    let m = Manifest::read(manifest_path)?;
    if index >= m.tasks() {
        return Err(ManifestError::Index {
            index,
            tasks: m.tasks(),
        });
    }
    m.config.validate().map_err(CampaignError::from)?;
    let dir = manifest_path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir.join(RESULTS)).map_err(io(&dir.join(RESULTS)))?;
    let node = hostname();
    let layout = m.config.gp_config().inputs;
    let mut sink = FileSink {
        dir: dir.to_path_buf(),
        node: node.clone(),
        positions: Vec::new(),
        written: 0,
        failed: 0,
    };
    let mut batch = Vec::new();
    for p in m.positions(index) {
        let r = &m.requests[p];
        match Expr::parse_with_layout(&r.lisp, &layout) {
            Ok(expr) => {
                let mut req = Request::new(r.key, expr, r.seed);
                req.attempt = r.attempt;
                if req.lisp != r.lisp {
                    return Err(ManifestError::Request {
                        position: p,
                        what: format!("{:?} does not print back as itself", r.lisp),
                    });
                }
                batch.push(req);
                sink.positions.push((r.key, p));
            }
            Err(e) => {
                sink.positions.push((r.key, p));
                sink.outcome(EvalOutcome {
                    key: r.key,
                    attempt: r.attempt,
                    wall_ns: 0,
                    result: Err(Failure {
                        reason: format!("the law does not parse: {e}"),
                        retryable: false,
                    }),
                })?;
            }
        }
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(CampaignError::from)?,
    );
    let mut ev = InProcess::new(&m.config, pool)?;
    let stop = AtomicBool::new(false);
    ev.evaluate(&batch, &stop, &mut sink)?;
    Ok(TaskReport {
        evaluated: sink.written,
        failed: sink.failed,
    })
}

/// Writes each outcome to its result file.
struct FileSink {
    dir: PathBuf,
    node: String,
    /// (key, position in the manifest) of the chunk's requests.
    positions: Vec<(RequestKey, usize)>,
    written: usize,
    failed: usize,
}

impl Sink for FileSink {
    fn outcome(&mut self, o: EvalOutcome) -> Result<(), CampaignError> {
        let Some(&(_, p)) = self.positions.iter().find(|(k, _)| *k == o.key) else {
            return Err(CampaignError::Internal(
                "an outcome for a request not asked",
            ));
        };
        if o.result.is_err() {
            self.failed += 1;
        }
        let file = ResultFile {
            format: FORMAT,
            key: o.key,
            attempt: o.attempt,
            wall_ns: o.wall_ns,
            node: self.node.clone(),
            result: o
                .result
                .as_ref()
                .map(|v| v.iter().map(RawBits::from).collect())
                .map_err(Clone::clone),
        };
        let text = serde_json::to_vec(&file).map_err(CampaignError::Json)?;
        if let Err(e) = write_atomically(&result_path(&self.dir, p), &text) {
            return Err(WorkerError::ResultFile(Box::new(e)).into());
        }
        self.written += 1;
        Ok(())
    }

    fn idle(&mut self) -> Result<(), CampaignError> {
        Ok(())
    }

    fn poll_interval(&self) -> Duration {
        Duration::from_secs(1)
    }
}

/// This machine's name, for the result files and the dashboard.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

/// Quote `s` for a POSIX shell.
pub fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The batch script: run `mlc worker` on this task's index.
pub fn task_script(mlc: &str, manifest: &Path, cpus: usize) -> String {
    format!(
        "#!/bin/sh\n# Written by mlc: one array task of a campaign's batch.\nexec {} worker --manifest {} --index \"$SLURM_ARRAY_TASK_ID\" --threads {cpus}\n",
        shell_quote(mlc),
        shell_quote(&manifest.display().to_string()),
    )
}
