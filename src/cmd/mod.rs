//! Subcommand implementations: parse arguments into library calls, print tables or JSON.

pub mod bench;
pub mod bench_gp;
pub mod eval;
