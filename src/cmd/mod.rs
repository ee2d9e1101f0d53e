//! Subcommand implementations: parse arguments into library calls, print tables or JSON.
pub mod campaign;
