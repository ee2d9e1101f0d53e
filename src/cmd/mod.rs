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
