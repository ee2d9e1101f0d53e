//! Subcommand implementations: parse arguments into library calls, print tables or JSON.

pub mod bench;
pub mod eval;
pub mod loop_cmd;
pub mod plant_args;
pub mod rig_sim;
