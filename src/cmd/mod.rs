//! Subcommand implementations: parse arguments into library calls, print tables or JSON.

pub mod bench;
pub mod campaign;
pub mod eval;
