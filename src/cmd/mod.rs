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

/// The 1-minute load average, for the footers (figures on a busy machine say so).
pub fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".to_string())
}
