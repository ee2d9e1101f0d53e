//! Slurm's command-line tools (`sbatch`, `squeue`, `scontrol`, `sacct`, `scancel`, `sinfo`) as a
//! small client: submit a job array, read the state of its tasks, cancel. Every command goes
//! through [`Commands`], so the unit tests script the tools' answers (pending, running,
//! cancelled, records that are gone) instead of needing a cluster.
//!
//! What a task's state says is advice only: the result files are the ground truth, and a task
//! cancelled while still pending leaves no record anywhere. This module never decides what a
//! missing result means; the evaluator does.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use thiserror::Error;

/// What a command printed and how it ended.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Output {
    pub success: bool,
    /// Exit code (`None` when killed by a signal).
    pub code: Option<i32>,
    pub stdout: String,
    pub stderr: String,
}

/// Runs a program with arguments. [`System`] runs the real tools.
pub trait Commands: Send + Sync {
    fn run(&self, program: &str, args: &[String]) -> std::io::Result<Output>;
}

/// The real Slurm tools, found on `PATH`.
#[derive(Clone, Copy, Debug, Default)]
pub struct System;

impl Commands for System {
    fn run(&self, program: &str, args: &[String]) -> std::io::Result<Output> {
        let out = std::process::Command::new(program)
            .args(args)
            .stdin(std::process::Stdio::null())
            .output()?;
        Ok(Output {
            success: out.status.success(),
            code: out.status.code(),
            stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        })
    }
}

#[derive(Debug, Error)]
pub enum SlurmError {
    #[error("`{program}` could not be started: {source} (is Slurm installed here, on PATH?)")]
    Spawn {
        program: String,
        source: std::io::Error,
    },
    #[error("`{command}` failed (exit {code}): {stderr}")]
    Failed {
        command: String,
        code: String,
        stderr: String,
    },
    #[error("`{command}` answered {output:?}; expected {expected}")]
    Parse {
        command: String,
        output: String,
        expected: &'static str,
    },
}

/// One job array to submit.
#[derive(Clone, Debug, Default)]
pub struct Submission {
    pub job_name: String,
    /// The batch script (its `#SBATCH` lines are overridden by the options below).
    pub script: PathBuf,
    /// The array indices to run (a resubmission lists only the lost ones).
    pub indices: Vec<u32>,
    /// At most this many tasks at once (`%limit`).
    pub limit: Option<u32>,
    pub partition: Option<String>,
    pub account: Option<String>,
    /// `--time`, in Slurm's format (`MM`, `HH:MM:SS`, `D-HH:MM`).
    pub time_limit: Option<String>,
    /// Further `sbatch` options, each one argument (`--mem=2G`, `--qos=short`).
    pub extra: Vec<String>,
    /// `--output` pattern of each task's log (`%A` job, `%a` index).
    pub output: PathBuf,
    /// The directory the tasks start in.
    pub chdir: PathBuf,
}

/// What Slurm says of one array task.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TaskState {
    /// Waiting, with Slurm's reason (`Priority`, `Resources`, `JobArrayTaskLimit`...).
    Pending { reason: String },
    /// Running (or completing) on `node`.
    Running { node: String },
    /// Ended: Slurm's state word (`COMPLETED`, `FAILED`, `CANCELLED`, `TIMEOUT`, `NODE_FAIL`,
    /// `OUT_OF_MEMORY`...), the node and the exit code as `code:signal` when known.
    Ended {
        state: String,
        node: String,
        exit: String,
    },
}

impl TaskState {
    fn from_words(state: &str, node: &str, reason: &str, exit: &str) -> TaskState {
        // `sacct` writes `CANCELLED by 0`; the first word is the state.
        let word = state.split_whitespace().next().unwrap_or("").to_string();
        let node = if node == "None assigned" || node == "(null)" {
            String::new()
        } else {
            node.to_string()
        };
        match word.as_str() {
            "PENDING" | "REQUEUED" | "RESIZING" | "SUSPENDED" | "REQUEUE_HOLD" | "REQUEUE_FED" => {
                TaskState::Pending {
                    reason: reason.to_string(),
                }
            }
            "RUNNING" | "COMPLETING" | "CONFIGURING" | "STAGE_OUT" | "SIGNALING" => {
                TaskState::Running { node }
            }
            _ => TaskState::Ended {
                state: word,
                node,
                exit: exit.to_string(),
            },
        }
    }
}

/// Where the task states came from (what the cluster offers).
#[derive(Clone, Debug, PartialEq, Eq)]
enum Source {
    /// `sacct` works (slurmdbd): it keeps every task's record.
    Accounting,
    /// No accounting: `squeue -t all` (records kept `MinJobAge`) and, when the cluster writes
    /// one we can read, the jobcomp file.
    Queue { jobcomp: Option<PathBuf> },
}

/// The client. It learns at its first query whether the cluster has accounting.
pub struct Client {
    cmds: Box<dyn Commands>,
    source: Mutex<Option<Source>>,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client").finish_non_exhaustive()
    }
}

impl Default for Client {
    fn default() -> Self {
        Client::new(Box::new(System))
    }
}

impl Client {
    pub fn new(cmds: Box<dyn Commands>) -> Client {
        Client {
            cmds,
            source: Mutex::new(None),
        }
    }

    fn call(&self, program: &str, args: &[String]) -> Result<Output, SlurmError> {
        self.cmds
            .run(program, args)
            .map_err(|source| SlurmError::Spawn {
                program: program.to_string(),
                source,
            })
    }

    fn checked(&self, program: &str, args: &[String]) -> Result<String, SlurmError> {
        let out = self.call(program, args)?;
        if !out.success {
            return Err(failed(program, args, &out));
        }
        Ok(out.stdout)
    }

    /// True when the controller answers (`sinfo`).
    pub fn available(&self) -> bool {
        self.call("sinfo", &["-h".into(), "-o".into(), "%P".into()])
            .is_ok_and(|o| o.success)
    }

    /// Submit `s`; returns the array's job id.
    pub fn submit(&self, s: &Submission) -> Result<String, SlurmError> {
        let args = sbatch_args(s);
        let out = self.checked("sbatch", &args)?;
        // `--parsable` prints `jobid` or `jobid;cluster`.
        let id = out
            .trim()
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_string();
        if id.is_empty() || !id.bytes().all(|b| b.is_ascii_digit()) {
            return Err(SlurmError::Parse {
                command: command_line("sbatch", &args),
                output: out,
                expected: "a job id",
            });
        }
        Ok(id)
    }

    /// Cancel whole jobs (every task of each array). A job Slurm no longer knows is not an
    /// error: it has ended already.
    pub fn cancel(&self, jobs: &[String]) -> Result<(), SlurmError> {
        if jobs.is_empty() {
            return Ok(());
        }
        let out = self.call("scancel", jobs)?;
        if !out.success && !out.stderr.contains("Invalid job id") {
            return Err(failed("scancel", jobs, &out));
        }
        Ok(())
    }

    /// The state of every task of array `job` that Slurm still has a record of. An index that
    /// is absent has no record (never started and cancelled, or its record has expired).
    pub fn tasks(&self, job: &str) -> Result<BTreeMap<u32, TaskState>, SlurmError> {
        let source = self.source()?;
        match source {
            Source::Accounting => {
                let args: Vec<String> = ["-n", "-P", "-X", "-j", job, "-o"]
                    .iter()
                    .map(|s| s.to_string())
                    .chain(["JobID,State,NodeList,Reason,ExitCode".to_string()])
                    .collect();
                let out = self.checked("sacct", &args)?;
                Ok(parse_sacct(job, &out))
            }
            Source::Queue { jobcomp } => {
                let mut states = match &jobcomp {
                    Some(path) => read_jobcomp(path, job),
                    None => BTreeMap::new(),
                };
                // The queue's records are newer than the jobcomp file's (a resubmission under
                // the same id does not happen, but a requeued task would show here first).
                states.extend(self.squeue(job)?);
                Ok(states)
            }
        }
    }

    fn squeue(&self, job: &str) -> Result<BTreeMap<u32, TaskState>, SlurmError> {
        let args: Vec<String> = ["-h", "-r", "-t", "all", "-j", job, "-o", "%i|%T|%N|%r"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let out = self.call("squeue", &args)?;
        if !out.success {
            // Every record of the job has expired.
            if out.stderr.contains("Invalid job id") {
                return Ok(BTreeMap::new());
            }
            return Err(failed("squeue", &args, &out));
        }
        Ok(parse_squeue(job, &out.stdout))
    }

    /// Whether `sacct` works, found once: without slurmdbd it fails ("accounting storage is
    /// disabled") and the queue and the jobcomp file are what there is.
    fn source(&self) -> Result<Source, SlurmError> {
        let mut known = self.source.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(s) = known.as_ref() {
            return Ok(s.clone());
        }
        let probe: Vec<String> = ["-n", "-X", "-j", "1", "-o", "JobID"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let accounting = self.call("sacct", &probe).is_ok_and(|o| o.success);
        let s = if accounting {
            Source::Accounting
        } else {
            let config = self.checked("scontrol", &["show".into(), "config".into()])?;
            Source::Queue {
                jobcomp: jobcomp_file(&config),
            }
        };
        tracing::debug!(source = ?s, "slurm task states");
        *known = Some(s.clone());
        Ok(s)
    }
}

fn command_line(program: &str, args: &[String]) -> String {
    std::iter::once(program.to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ")
}

fn failed(program: &str, args: &[String], out: &Output) -> SlurmError {
    SlurmError::Failed {
        command: command_line(program, args),
        code: out.code.map_or("by a signal".into(), |c| c.to_string()),
        stderr: out.stderr.trim().to_string(),
    }
}

/// `sbatch`'s arguments for `s`.
pub fn sbatch_args(s: &Submission) -> Vec<String> {
    let mut spec = array_spec(&s.indices);
    if let Some(l) = s.limit {
        spec.push_str(&format!("%{l}"));
    }
    let mut a = vec![
        "--parsable".to_string(),
        format!("--job-name={}", s.job_name),
        format!("--array={spec}"),
        format!("--output={}", s.output.display()),
        format!("--chdir={}", s.chdir.display()),
    ];
    if let Some(p) = &s.partition {
        a.push(format!("--partition={p}"));
    }
    if let Some(acc) = &s.account {
        a.push(format!("--account={acc}"));
    }
    if let Some(t) = &s.time_limit {
        a.push(format!("--time={t}"));
    }
    a.extend(s.extra.iter().cloned());
    a.push(s.script.display().to_string());
    a
}

/// Sorted indices as Slurm's array list: `0-3,7,9-10`.
pub fn array_spec(indices: &[u32]) -> String {
    let mut v = indices.to_vec();
    v.sort_unstable();
    v.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            v[i].to_string()
        } else {
            format!("{}-{}", v[i], v[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// Indices of a Slurm array list (`1,3-5%2` or `[1,3-5%2]`); `None` when it is not one.
fn parse_array_list(s: &str) -> Option<Vec<u32>> {
    let s = s.trim().trim_start_matches('[').trim_end_matches(']');
    let s = s.split('%').next()?;
    let mut out = Vec::new();
    for part in s.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u32, u32) = (a.parse().ok()?, b.parse().ok()?);
                if b < a || b - a > 1_000_000 {
                    return None;
                }
                out.extend(a..=b);
            }
            None => out.push(part.parse().ok()?),
        }
    }
    Some(out)
}

/// Indices named by a task id `JOB_I` or `JOB_[list]` of array `job`.
fn indices_of(job: &str, id: &str) -> Option<Vec<u32>> {
    let rest = id.strip_prefix(job)?.strip_prefix('_')?;
    parse_array_list(rest)
}

/// `squeue -h -r -o %i|%T|%N|%r` lines: `5_1|RUNNING|vm|None`.
fn parse_squeue(job: &str, out: &str) -> BTreeMap<u32, TaskState> {
    parse_table(job, out, 4, |f| TaskState::from_words(f[1], f[2], f[3], ""))
}

/// `sacct -n -P -X -o JobID,State,NodeList,Reason,ExitCode` lines: `5_1|CANCELLED by 0|vm|None|0:15`,
/// `5_[2-5%2]|PENDING|None assigned|JobArrayTaskLimit|0:0`.
fn parse_sacct(job: &str, out: &str) -> BTreeMap<u32, TaskState> {
    parse_table(job, out, 5, |f| {
        TaskState::from_words(f[1], f[2], f[3], f[4])
    })
}

/// `|`-separated lines whose first field is a task id of `job`, each line's state for every
/// index it names; lines with fewer than `fields` fields are skipped.
fn parse_table(
    job: &str,
    out: &str,
    fields: usize,
    state: impl Fn(&[&str]) -> TaskState,
) -> BTreeMap<u32, TaskState> {
    let mut m = BTreeMap::new();
    for line in out.lines() {
        let f: Vec<&str> = line.trim().split('|').collect();
        if f.len() < fields {
            continue;
        }
        if let Some(ix) = indices_of(job, f[0]) {
            let st = state(&f);
            for i in ix {
                m.insert(i, st.clone());
            }
        }
    }
    m
}

/// The jobcomp file named by `scontrol show config`, when the cluster writes one as text.
fn jobcomp_file(config: &str) -> Option<PathBuf> {
    let value = |key: &str| {
        config.lines().find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    if value("JobCompType").as_deref() != Some("jobcomp/filetxt") {
        return None;
    }
    value("JobCompLoc").map(PathBuf::from)
}

/// The ended tasks of `job` in a jobcomp text file (one line per finished task: `key=value`
/// pairs). An unreadable file gives nothing: the result files are the ground truth.
fn read_jobcomp(path: &Path, job: &str) -> BTreeMap<u32, TaskState> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return BTreeMap::new();
    };
    parse_jobcomp(&text, job)
}

fn parse_jobcomp(text: &str, job: &str) -> BTreeMap<u32, TaskState> {
    let mut m = BTreeMap::new();
    let needle = format!("ArrayJobId={job} ");
    for line in text.lines().filter(|l| l.contains(&needle)) {
        let field = |key: &str| {
            line.split_whitespace()
                .find_map(|kv| kv.strip_prefix(key)?.strip_prefix('='))
                .unwrap_or("")
        };
        if let Ok(i) = field("ArrayTaskId").parse::<u32>() {
            m.insert(
                i,
                TaskState::from_words(field("JobState"), field("NodeList"), "", field("ExitCode")),
            );
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::VecDeque;
    use std::sync::Arc;

    /// Answers scripted per program, in order; records every call.
    #[derive(Clone, Default)]
    struct Script {
        answers: Arc<Mutex<BTreeMap<String, VecDeque<Output>>>>,
        calls: Arc<Mutex<Vec<String>>>,
    }

    impl Script {
        fn answer(&self, program: &str, success: bool, stdout: &str, stderr: &str) {
            self.answers
                .lock()
                .unwrap()
                .entry(program.into())
                .or_default()
                .push_back(Output {
                    success,
                    code: Some(if success { 0 } else { 1 }),
                    stdout: stdout.into(),
                    stderr: stderr.into(),
                });
        }
        fn calls(&self) -> Vec<String> {
            self.calls.lock().unwrap().clone()
        }
    }

    impl Commands for Script {
        fn run(&self, program: &str, args: &[String]) -> std::io::Result<Output> {
            self.calls.lock().unwrap().push(command_line(program, args));
            self.answers
                .lock()
                .unwrap()
                .get_mut(program)
                .and_then(|q| q.pop_front())
                .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no answer"))
        }
    }

    const NO_ACCOUNTING: &str = "sacct: error: Slurm accounting storage is disabled";

    #[test]
    fn array_lists_round_trip() {
        assert_eq!(array_spec(&[3, 0, 1, 2, 7, 9, 10, 7]), "0-3,7,9-10");
        assert_eq!(array_spec(&[5]), "5");
        assert_eq!(
            parse_array_list("[0-3,7,9-10%2]").unwrap(),
            vec![0, 1, 2, 3, 7, 9, 10]
        );
        assert_eq!(parse_array_list("x"), None);
        assert_eq!(parse_array_list("5-2"), None);
    }

    #[test]
    fn submit_passes_the_config_and_reads_the_job_id() {
        let s = Script::default();
        s.answer("sbatch", true, "4242;cluster\n", "");
        let c = Client::new(Box::new(s.clone()));
        let sub = Submission {
            job_name: "mlc-1-g2".into(),
            script: "/shared/w/task.sh".into(),
            indices: vec![0, 1, 2, 5],
            limit: Some(8),
            partition: Some("short".into()),
            account: Some("proj42".into()),
            time_limit: Some("00:10:00".into()),
            extra: vec!["--mem=2G".into()],
            output: "/shared/w/log/%A_%a.out".into(),
            chdir: "/shared/w".into(),
        };
        assert_eq!(c.submit(&sub).unwrap(), "4242");
        assert_eq!(
            s.calls(),
            vec![
                "sbatch --parsable --job-name=mlc-1-g2 --array=0-2,5%8 \
                 --output=/shared/w/log/%A_%a.out --chdir=/shared/w --partition=short \
                 --account=proj42 --time=00:10:00 --mem=2G /shared/w/task.sh"
            ]
        );
        // A refusal is an error with Slurm's own words.
        s.answer(
            "sbatch",
            false,
            "",
            "sbatch: error: invalid partition specified: nope",
        );
        let e = c.submit(&sub).unwrap_err().to_string();
        assert!(e.contains("invalid partition specified: nope"), "{e}");
        s.answer("sbatch", true, "Submitted batch job 5\n", "");
        assert!(matches!(c.submit(&sub), Err(SlurmError::Parse { .. })));
    }

    #[test]
    fn without_accounting_the_queue_and_jobcomp_give_pending_running_and_ended() {
        let dir = std::env::temp_dir().join(format!("mlc-slurm-client-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let jobcomp = dir.join("jobcomp.log");
        // Task 0 finished and its queue record has expired; another job's line is ignored.
        std::fs::write(
            &jobcomp,
            "JobId=11 UserId=u(1) JobState=COMPLETED NodeList=n1 ArrayJobId=9 ArrayTaskId=0 ExitCode=0:0 \n\
             JobId=12 UserId=u(1) JobState=FAILED NodeList=n1 ArrayJobId=90 ArrayTaskId=1 ExitCode=1:0 \n",
        )
        .unwrap();
        let s = Script::default();
        s.answer("sacct", false, "", NO_ACCOUNTING);
        s.answer(
            "scontrol",
            true,
            &format!(
                "JobCompHost             = localhost\nJobCompLoc              = {}\nJobCompType             = jobcomp/filetxt\n",
                jobcomp.display()
            ),
            "",
        );
        s.answer(
            "squeue",
            true,
            "9_[4-5%2]|PENDING||JobArrayTaskLimit\n9_1|RUNNING|n2|None\n9_2|CANCELLED|n1|None\n9_3|TIMEOUT|n1|TimeLimit\n",
            "",
        );
        let c = Client::new(Box::new(s.clone()));
        let t = c.tasks("9").unwrap();
        assert_eq!(
            t[&0],
            TaskState::Ended {
                state: "COMPLETED".into(),
                node: "n1".into(),
                exit: "0:0".into()
            }
        );
        assert_eq!(t[&1], TaskState::Running { node: "n2".into() });
        assert!(matches!(&t[&2], TaskState::Ended { state, .. } if state == "CANCELLED"));
        assert!(matches!(&t[&3], TaskState::Ended { state, .. } if state == "TIMEOUT"));
        assert_eq!(
            t[&4],
            TaskState::Pending {
                reason: "JobArrayTaskLimit".into()
            }
        );
        assert!(t.contains_key(&5));
        // Index 6 was cancelled while pending: no record anywhere.
        assert!(!t.contains_key(&6));
        // Later polls ask the queue only; the probe is not repeated. Every record expired:
        // squeue says "Invalid job id", which is an empty queue, and jobcomp still answers.
        s.answer(
            "squeue",
            false,
            "",
            "slurm_load_jobs error: Invalid job id specified",
        );
        let t = c.tasks("9").unwrap();
        assert_eq!(t.len(), 1);
        assert!(t.contains_key(&0));
        let calls = s.calls();
        assert_eq!(calls.iter().filter(|c| c.starts_with("sacct")).count(), 1);
        assert_eq!(
            calls.iter().filter(|c| c.starts_with("scontrol")).count(),
            1
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn with_accounting_sacct_is_read() {
        let s = Script::default();
        s.answer("sacct", true, "", "");
        s.answer(
            "sacct",
            true,
            "7_0|COMPLETED|n1|None|0:0\n7_1|CANCELLED by 0|n1|None|0:15\n7_2|OUT_OF_MEMORY|n3|None|0:125\n7_[3-4]|PENDING|None assigned|Priority|0:0\n",
            "",
        );
        let c = Client::new(Box::new(s.clone()));
        let t = c.tasks("7").unwrap();
        assert_eq!(t.len(), 5);
        assert!(
            matches!(&t[&1], TaskState::Ended { state, exit, .. } if state == "CANCELLED" && exit == "0:15")
        );
        assert!(matches!(&t[&2], TaskState::Ended { state, .. } if state == "OUT_OF_MEMORY"));
        assert_eq!(
            t[&4],
            TaskState::Pending {
                reason: "Priority".into()
            }
        );
        assert!(!s.calls().iter().any(|c| c.starts_with("squeue")));
    }

    #[test]
    fn a_queue_without_jobcomp_and_failures_that_are_errors() {
        let s = Script::default();
        s.answer("sacct", false, "", NO_ACCOUNTING);
        s.answer(
            "scontrol",
            true,
            "JobCompType             = jobcomp/none\n",
            "",
        );
        s.answer(
            "squeue",
            false,
            "",
            "slurm_load_jobs error: Unable to contact slurm controller",
        );
        let c = Client::new(Box::new(s.clone()));
        let e = c.tasks("3").unwrap_err().to_string();
        assert!(e.contains("Unable to contact slurm controller"), "{e}");
        // scancel of a job that ended is fine; other refusals are errors.
        s.answer("scancel", false, "", "scancel: error: Invalid job id 3");
        c.cancel(&["3".into()]).unwrap();
        s.answer(
            "scancel",
            false,
            "",
            "scancel: error: Access/permission denied",
        );
        assert!(c.cancel(&["3".into(), "4".into()]).is_err());
        assert!(s.calls().contains(&"scancel 3 4".to_string()));
        // No tool at all.
        assert!(!Client::new(Box::new(Script::default())).available());
    }
}
