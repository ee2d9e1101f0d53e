//! The `mlc` command line: a thin layer over the library. Each subcommand lives in `cmd/`.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(
    name = "mlc",
    version,
    about = "Machine learning control: GP-evolved control laws, JIT-compiled"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the REST API, live event streams and the dashboard (127.0.0.1:8080 by default).
    Serve(cmd::serve::ServeArgs),
    /// Run (or resume) a campaign: the MLC loop on a plant, persisted in SQLite.
    Run(cmd::campaign::RunArgs),
    /// Export a stored campaign as JSON or CSV.
    Export(cmd::campaign::ExportArgs),
    /// List the named campaign configs (the paper's experiments).
    Presets(cmd::campaign::PresetsArgs),
    /// Evaluate one LISP law with the JIT and the interpreter side by side.
    Eval(cmd::eval::EvalArgs),
    /// Measure JIT vs interpreter call time and compile time (`bench gp`: GP breeding time).
    Bench(cmd::bench::BenchArgs),
    /// Run one law on the simulated mixing layer for settle + T: J_K, J_W, K, W, C_mu, duty cycle.
    Law(cmd::law::LawArgs),
    /// Run one law in the control loop (simulated plant or UDP rig) and print timing and costs.
    Loop(cmd::loop_cmd::LoopArgs),
    /// Serve a simulated plant over the UDP rig protocol in real time.
    RigSim(cmd::rig_sim::RigSimArgs),
    /// Open-loop map of the simulated mixing layer: J_K, J_W, C_mu over frequency x duty cycle.
    Map(cmd::map::MapArgs),
    /// Rerun the calibration search of the mixing-layer constants (LS, x = 200 mm) and report.
    Calibrate(cmd::calibrate::CalibrateArgs),
    /// Check the mixing-layer model's scalings against a 2-D vortex-blob mixing layer.
    BlobCheck(cmd::blob_check::BlobCheckArgs),
    /// Robustness: a law, a forcing or a campaign's best law in a training and a test flow.
    Robust(cmd::robust::RobustArgs),
    /// ERA/OKID system identification of the simulated mixing layer (the paper's appendix).
    Sysid(cmd::sysid::SysidArgs),
    /// Can feedback work on the simulated mixing layer? Phase coherence, relay laws, bursts.
    FeedbackCheck(cmd::feedback_check::FeedbackCheckArgs),
    /// One Slurm array task of a campaign: evaluate its chunk of a manifest, write the results.
    Worker(cmd::worker::WorkerArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    // Errors are messages for the user, with their causes; never a backtrace.
    match dispatch(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Serve(a) => cmd::serve::run(a),
        Command::Run(a) => cmd::campaign::run(a),
        Command::Export(a) => cmd::campaign::export(a),
        Command::Presets(a) => cmd::campaign::presets(a),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::Law(args) => cmd::law::run(args),
        Command::Loop(args) => cmd::loop_cmd::run(args),
        Command::RigSim(args) => cmd::rig_sim::run(args),
        Command::Map(a) => cmd::map::run(a),
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::BlobCheck(a) => cmd::blob_check::run(a),
        Command::Robust(a) => cmd::robust::run(a),
        Command::Sysid(a) => cmd::sysid::run(a),
        Command::FeedbackCheck(a) => cmd::feedback_check::run(a),
        Command::Worker(a) => cmd::worker::run(a),
    }
}
