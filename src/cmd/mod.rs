//! Subcommand implementations: parse arguments into library calls, print tables or JSON.

pub mod bench;
pub mod calibrate;
pub mod campaign;
pub mod eval;
pub mod map;
