//! `mlc rig-sim`: serve a simulated plant over the rig protocol (docs/rig-protocol.md) in real
//! time, so the experiment path (loop + UDP rig) runs end to end on one machine. It binds the
//! address given (127.0.0.1 unless told otherwise), prints `listening on ADDR` once bound, and
//! serves until killed or until --seconds have passed, then prints its frame counters.

use std::io::Write;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Result;
use clap::Args;

use mlc::rt::rig::RigServerConfig;
use mlc::rt::timing::request_realtime;
use mlc::rt::{RigServer, RtRequest};

use super::plant_args::SimArgs;

#[derive(Args, Debug)]
pub struct RigSimArgs {
    #[command(flatten)]
    pub sim: SimArgs,
    /// Address to serve on (port 0 picks a free port; the bound address is printed).
    #[arg(long, default_value = "127.0.0.1:7700")]
    pub listen: SocketAddr,
    /// Stop after this many seconds (default: serve until killed).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Periods without an actuation frame before the rig applies its safe command.
    #[arg(long, default_value_t = 20)]
    pub watchdog_periods: u32,
    /// Spin before each deadline (µs).
    #[arg(long, default_value_t = 300)]
    pub spin_us: u64,
    /// Step as soon as the controller answered instead of once per period (a fast simulated
    /// rig for trying a `plant: "rig"` campaign; see RigServerConfig::lockstep).
    #[arg(long)]
    pub lockstep: bool,
    /// Ask for SCHED_FIFO, mlockall and 1 ns timer slack.
    #[arg(long)]
    pub realtime: bool,
    /// Print the final counters as JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: RigSimArgs) -> Result<()> {
    let plant = args.sim.plant()?;
    let cfg = RigServerConfig {
        watchdog_periods: args.watchdog_periods.max(1),
        spin_ns: args.spin_us * 1000,
        lockstep: args.lockstep,
        ..Default::default()
    };
    let mut server = RigServer::bind(args.listen, plant, cfg)?;
    let addr = server.local_addr()?;
    if args.realtime {
        let g = request_realtime(&RtRequest::default());
        eprintln!(
            "rig-sim: SCHED_FIFO {} mlockall {} timer slack {}",
            g.sched_fifo, g.mlockall, g.timer_slack
        );
        for n in g.notes {
            eprintln!("rig-sim: {n}");
        }
    }
    println!("listening on {addr}");
    std::io::stdout().flush()?;
    let stop = Arc::new(AtomicBool::new(false));
    if let Some(s) = args.seconds {
        let stop = stop.clone();
        let d = Duration::from_secs_f64(s.max(0.0));
        std::thread::spawn(move || {
            std::thread::sleep(d);
            stop.store(true, Ordering::Relaxed);
        });
    }
    let stats = server.serve(&stop);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&stats)?);
    } else {
        println!("{stats:?}");
    }
    Ok(())
}
