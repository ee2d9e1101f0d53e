//! Subcommand implementations: parse arguments into library calls, print tables or JSON.

pub mod bench;
pub mod bench_gp;
pub mod bench_serve;
pub mod bench_slurm;
pub mod blob_check;
pub mod calibrate;
pub mod campaign;
pub mod eval;
pub mod feedback_check;
pub mod law;
pub mod loop_cmd;
pub mod map;
pub mod plant_args;
pub mod rig_sim;
pub mod robust;
pub mod serve;
pub mod sysid;
pub mod worker;

/// `value` as pretty JSON with the keys of every object sorted. The CLI's JSON was first built as
/// `serde_json::Value`s, whose objects sort their keys; going through one keeps that order (and
/// the bytes scripts may compare) whatever order a struct declares its fields in.
pub fn to_json(value: &impl serde::Serialize) -> serde_json::Result<String> {
    serde_json::to_string_pretty(&serde_json::to_value(value)?)
}

/// The 1-minute load average, for the footers (figures on a busy machine say so).
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".to_string())
}
