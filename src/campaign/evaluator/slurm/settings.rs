//! `evaluator: {"kind": "slurm", ...}`: where the job arrays go and how they are followed, with
//! its validation (every violation named by its field path). It describes; it runs nothing.

use serde::{Deserialize, Serialize};

/// Upper bounds of validation.
pub const MAX_CHUNK: usize = 100_000;
pub const MAX_ARRAY_SIZE: usize = 1_000_000;
pub const MAX_CPUS_PER_TASK: usize = 256;
pub const MIN_POLL_MS: u64 = 50;
pub const MAX_POLL_MS: u64 = 600_000;

/// `sbatch` options the evaluator sets itself: not allowed in `sbatch_args`.
const RESERVED: &[&str] = &[
    "--array",
    "-a",
    "--output",
    "-o",
    "--error",
    "-e",
    "--chdir",
    "-D",
    "--parsable",
    "--job-name",
    "-J",
    "--wrap",
    "--wait",
    "-W",
    "--cpus-per-task",
    "-c",
    "--partition",
    "-p",
    "--account",
    "-A",
    "--time",
    "-t",
];

/// Settings of the Slurm evaluator. Retries of lost or failed tasks follow the campaign's
/// `retry.max_attempts`, like every evaluator's.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmSettings {
    /// A directory every compute node sees at the same path (manifests, task logs, result
    /// files); absolute.
    pub work_dir: String,
    /// `--partition`; `None`: the cluster's default.
    pub partition: Option<String>,
    /// `--account`; `None`: the user's default.
    pub account: Option<String>,
    /// `--time` of each array task, in Slurm's format (`30`, `10:00`, `1:00:00`, `1-12`,
    /// `2-00:00:00`); `None`: the partition's default. A task over it is lost and retried.
    pub time_limit: Option<String>,
    /// Further `sbatch` options, one argument each (`--mem=2G`, `--qos=short`,
    /// `--constraint=skylake`); not the ones the evaluator sets itself.
    pub sbatch_args: Vec<String>,
    /// Evaluations per array task: more than 1 when evaluations are short, so Slurm's start-up
    /// cost (about half a second per task) is shared.
    pub chunk: usize,
    /// Most tasks in one array (the cluster's `MaxArraySize` minus one); a batch with more
    /// chunks than this gets larger chunks.
    pub max_array_size: usize,
    /// At most this many tasks of an array run at once (`--array=...%N`).
    pub max_running: Option<u32>,
    /// `--cpus-per-task`: each task evaluates its chunk on this many threads.
    pub cpus_per_task: usize,
    /// How often the job's state and the result files are read, ms.
    pub poll_ms: u64,
    /// The `mlc` binary as the compute nodes see it; `None`: this process's own executable
    /// (right when the login node and the nodes share the file system).
    pub mlc: Option<String>,
    /// Keep each batch's directory (manifest, logs, results) after it completed; a batch with
    /// a lost task is always kept.
    pub keep_files: bool,
}

impl Default for SlurmSettings {
    fn default() -> Self {
        SlurmSettings {
            work_dir: String::new(),
            partition: None,
            account: None,
            time_limit: None,
            sbatch_args: Vec::new(),
            chunk: 1,
            max_array_size: 1000,
            max_running: None,
            cpus_per_task: 1,
            poll_ms: 2000,
            mlc: None,
            keep_files: false,
        }
    }
}

impl SlurmSettings {
    /// Every violation as (field path under `prefix`, what is allowed); the config's
    /// validation reports them with the rest.
    pub fn violations(&self, prefix: &str) -> Vec<(String, String)> {
        let mut v = Vec::new();
        let mut fail =
            |field: &str, message: String| v.push((format!("{prefix}.{field}"), message));
        if !std::path::Path::new(&self.work_dir).is_absolute() {
            fail(
                "work_dir",
                format!(
                    "must be an absolute path of a directory shared with the compute nodes, got {:?}",
                    self.work_dir
                ),
            );
        }
        for (field, value) in [("partition", &self.partition), ("account", &self.account)] {
            if let Some(s) = value
                && !is_name(s)
            {
                fail(
                    field,
                    format!("must be 1 to 128 letters, digits, '_', '-' or '.', got {s:?}"),
                );
            }
        }
        if let Some(t) = &self.time_limit
            && !is_time_limit(t)
        {
            fail(
                "time_limit",
                format!(
                    "must be Slurm's MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS or UNLIMITED, got {t:?}"
                ),
            );
        }
        for (i, a) in self.sbatch_args.iter().enumerate() {
            let name = a.split('=').next().unwrap_or("");
            if !a.starts_with('-') || a.len() > 1000 || a.chars().any(|c| c.is_control()) {
                fail(
                    &format!("sbatch_args[{i}]"),
                    format!("must be one sbatch option starting with '-', got {a:?}"),
                );
            } else if RESERVED.contains(&name) {
                fail(
                    &format!("sbatch_args[{i}]"),
                    format!(
                        "{name} is set by the evaluator (use partition, account, time_limit or \
                         cpus_per_task for those)"
                    ),
                );
            }
        }
        if !(1..=MAX_CHUNK).contains(&self.chunk) {
            fail(
                "chunk",
                format!("must be in [1, {MAX_CHUNK}], got {}", self.chunk),
            );
        }
        if !(1..=MAX_ARRAY_SIZE).contains(&self.max_array_size) {
            fail(
                "max_array_size",
                format!(
                    "must be in [1, {MAX_ARRAY_SIZE}], got {}",
                    self.max_array_size
                ),
            );
        }
        if self.max_running == Some(0) {
            fail(
                "max_running",
                "must be at least 1 (or null: no limit)".into(),
            );
        }
        if !(1..=MAX_CPUS_PER_TASK).contains(&self.cpus_per_task) {
            fail(
                "cpus_per_task",
                format!(
                    "must be in [1, {MAX_CPUS_PER_TASK}], got {}",
                    self.cpus_per_task
                ),
            );
        }
        if !(MIN_POLL_MS..=MAX_POLL_MS).contains(&self.poll_ms) {
            fail(
                "poll_ms",
                format!(
                    "must be in [{MIN_POLL_MS}, {MAX_POLL_MS}], got {}",
                    self.poll_ms
                ),
            );
        }
        if let Some(m) = &self.mlc
            && (m.is_empty() || m.chars().any(|c| c.is_control()))
        {
            fail(
                "mlc",
                format!("must be the path of the mlc binary, got {m:?}"),
            );
        }
        v
    }
}

fn is_name(s: &str) -> bool {
    (1..=128).contains(&s.len())
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'))
}

/// Slurm's time formats: `M`, `M:S`, `H:M:S`, `D-H`, `D-H:M`, `D-H:M:S`, or unlimited.
fn is_time_limit(t: &str) -> bool {
    if matches!(t, "UNLIMITED" | "INFINITE" | "unlimited" | "infinite") {
        return true;
    }
    let digits = |s: &str| (1..=6).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_digit());
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    if days.is_some_and(|d| !digits(d)) {
        return false;
    }
    let parts: Vec<&str> = rest.split(':').collect();
    (1..=3).contains(&parts.len()) && parts.iter().all(|p| digits(p))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_every_field() {
        let bad = SlurmSettings {
            work_dir: "relative/dir".into(),
            partition: Some("a b".into()),
            account: Some(String::new()),
            time_limit: Some("1:2:3:4".into()),
            sbatch_args: vec!["mem=2G".into(), "--array=0-3".into(), "--mem=2G".into()],
            chunk: 0,
            max_array_size: 0,
            max_running: Some(0),
            cpus_per_task: 0,
            poll_ms: 1,
            mlc: Some(String::new()),
            keep_files: false,
        };
        let fields: Vec<String> = bad
            .violations("evaluator")
            .into_iter()
            .map(|(field, _)| field)
            .collect();
        assert_eq!(
            fields,
            [
                "evaluator.work_dir",
                "evaluator.partition",
                "evaluator.account",
                "evaluator.time_limit",
                "evaluator.sbatch_args[0]",
                "evaluator.sbatch_args[1]",
                "evaluator.chunk",
                "evaluator.max_array_size",
                "evaluator.max_running",
                "evaluator.cpus_per_task",
                "evaluator.poll_ms",
                "evaluator.mlc",
            ]
        );
        let good = SlurmSettings {
            work_dir: "/shared/mlc".into(),
            partition: Some("short".into()),
            time_limit: Some("0-00:10:00".into()),
            sbatch_args: vec!["--mem=2G".into(), "--qos=short".into()],
            ..SlurmSettings::default()
        };
        assert_eq!(good.violations("evaluator"), vec![]);
        for t in [
            "30",
            "10:00",
            "1:00:00",
            "1-12",
            "1-12:30",
            "2-00:00:00",
            "UNLIMITED",
        ] {
            assert!(is_time_limit(t), "{t}");
        }
        for t in ["", "-1", "1-", "a", "1:2:3:4", "1--2"] {
            assert!(!is_time_limit(t), "{t}");
        }
    }
}
