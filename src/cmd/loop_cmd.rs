//! `mlc loop`: run one law in the control loop against a simulated plant or a rig over UDP, as
//! fast as possible or paced by the wall clock, and print the timing statistics (period error,
//! law call time, overruns), the real-time privileges granted and the costs. It reports what it
//! measured and what it was refused; it never hides an overrun.

use std::net::SocketAddr;
use std::time::Duration;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use mlc::plant::Plant;
use mlc::rt::timing::{PeriodErrorUs, drop_realtime, request_realtime};
use mlc::rt::{
    Counters, EpisodeConfig, EpisodeRunner, EpisodeStatus, Granted, Pacing, RigConfig, RigPlant,
    RigStats, RtRequest,
};

use super::plant_args::{InputArgs, SimArgs, build_law};

/// `mlc loop --json` (non-finite numbers are `null`).
#[derive(Serialize)]
struct LoopJson<'a> {
    ticks: u64,
    period_error_us: PeriodErrorUs,
    lateness_us: Option<PeriodErrorUs>,
    law_call_ns: LawCallJson,
    overruns: u64,
    wall_s: f64,
    paced: bool,
    granted: GrantedJson<'a>,
    costs: CostsJson<'a>,
    counters: Counters,
    valid: bool,
    status: EpisodeStatus,
    rig: Option<RigStats>,
    notes: &'a [String],
}

#[derive(Serialize)]
struct LawCallJson {
    p50: u64,
    p99: u64,
    max: u64,
    clock_read_ns: u64,
}

/// The real-time privileges: whether they were asked for, and what was granted.
#[derive(Serialize)]
struct GrantedJson<'a> {
    requested: bool,
    #[serde(flatten)]
    granted: &'a Granted,
}

#[derive(Serialize)]
struct CostsJson<'a> {
    k: Option<f64>,
    w: Option<f64>,
    own_cost: Option<f64>,
    duty_cycle: &'a [f64],
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PlantKind {
    /// A simulated plant (see --model).
    Sim,
    /// A rig over UDP (see --rig); the rig's frames pace the loop.
    Rig,
}

#[derive(Args, Debug)]
pub struct LoopArgs {
    /// The law in OpenMLC LISP, e.g. '(- S0 (* 0.5 S1))'.
    pub law: String,
    #[arg(long, value_enum, default_value = "sim")]
    pub plant: PlantKind,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Address of the rig (`mlc rig-sim --listen ...`).
    #[arg(long, default_value = "127.0.0.1:7700")]
    pub rig: SocketAddr,
    /// Rig watchdog: how long a step waits for the rig's next frame (ms).
    #[arg(long, default_value_t = 50)]
    pub rig_timeout_ms: u64,
    /// Wall-clock tick rate (Hz) when --paced (the plant's own rate by default).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Run length in plant seconds, settle included (default 10 s; for a plant with its own
    /// cost, the length its cost is defined over).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Settle time before scoring (s); default 2 s, or none for runs of 4 s or less.
    #[arg(long)]
    pub settle: Option<f64>,
    /// Pace by the wall clock (sleep to --spin-us before each deadline, then spin).
    #[arg(long)]
    pub paced: bool,
    /// Spin time before each deadline (µs).
    #[arg(long, default_value_t = 300)]
    pub spin_us: u64,
    /// Do not ask for SCHED_FIFO, mlockall and 1 ns timer slack (asked when paced or on a rig).
    #[arg(long)]
    pub no_rt: bool,
    /// Plant noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run the reference interpreter instead of the JIT.
    #[arg(long)]
    pub interp: bool,
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: LoopArgs) -> Result<()> {
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--seconds = {s} must be finite and > 0");
    }
    let (mut sim, mut rig) = match args.plant {
        PlantKind::Sim => (Some(args.sim.plant()?), None),
        PlantKind::Rig => (
            None,
            Some(RigPlant::connect(
                args.rig,
                RigConfig {
                    timeout: Duration::from_millis(args.rig_timeout_ms.max(1)),
                    ..Default::default()
                },
            )?),
        ),
    };
    let plant: &mut dyn Plant = match (&mut sim, &mut rig) {
        (Some(p), _) => p.as_mut(),
        (_, Some(r)) => r,
        _ => unreachable!("one plant is built above"),
    };
    let dt = plant.dt();
    let mut notes: Vec<String> = Vec::new();
    let rate = args.rate.unwrap_or(1.0 / dt);
    if !(rate.is_finite() && rate > 0.0 && rate <= 100_000.0) {
        bail!("--rate = {rate} must be in (0, 100000] Hz");
    }
    let pacing = match (args.plant, args.paced) {
        (PlantKind::Rig, paced) => {
            if paced || args.rate.is_some() {
                notes.push(format!(
                    "the rig paces the loop at its own rate ({:.0} Hz); --paced/--rate ignored",
                    1.0 / dt
                ));
            }
            Pacing::ByPlant {
                period_ns: (dt * 1e9).round() as u64,
            }
        }
        (PlantKind::Sim, false) => Pacing::AsFastAsPossible,
        (PlantKind::Sim, true) => {
            if (rate * dt - 1.0).abs() > 1e-9 {
                notes.push(format!(
                    "plant time runs at {:.3}x wall time (plant dt {dt} s, rate {rate} Hz)",
                    rate * dt
                ));
            }
            Pacing::WallClock {
                period_ns: (1e9 / rate).round() as u64,
                spin_ns: args.spin_us * 1000,
            }
        }
    };
    let own = EpisodeConfig::for_plant(&*plant);
    let seconds = match (args.seconds, plant.own_cost_steps()) {
        (Some(s), _) => s,
        (None, Some(_)) => own.settle + own.duration,
        (None, None) => 10.0,
    };
    let settle = args.settle.unwrap_or(if plant.own_cost_steps().is_some() {
        0.0
    } else if seconds > 4.0 {
        2.0
    } else {
        0.0
    });
    if !(settle >= 0.0 && settle < seconds) {
        bail!("--settle = {settle} must be in [0, --seconds)");
    }
    let cfg = EpisodeConfig {
        settle,
        duration: seconds - settle,
        inputs: args
            .inputs
            .config(args.plant == PlantKind::Sim && args.sim.reads_states()),
        pacing,
        probe_costs: !plant.cost_probes().is_empty() && plant.own_cost_steps().is_none(),
        traces: false,
        // `mlc loop` is the timing diagnostic: every tick is timed, paced or not
        timing_stride: 1,
    };
    let mut runner = EpisodeRunner::new(&*plant, cfg)?;
    let law = build_law(&args.law, &runner.layout(), args.interp)?;

    // a rig-paced loop waits in ppoll (no spin), so it gets the privileges too
    let rt_requested = !args.no_rt && (args.paced || args.plant == PlantKind::Rig);
    let granted = if rt_requested {
        request_realtime(&RtRequest::default())
    } else {
        Granted {
            notes: vec![
                "real-time privileges not requested (an unpaced sim run, or --no-rt)".into(),
            ],
            ..Default::default()
        }
    };
    let ep = runner.run(law.as_ref(), plant, args.seed);
    if granted.sched_fifo {
        drop_realtime();
    }
    let rig_stats = rig.as_mut().map(|r| {
        r.bye();
        *r.stats()
    });
    let ep = ep?;
    let t = &ep.timing;
    if args.json {
        let out = LoopJson {
            ticks: ep.ticks,
            period_error_us: t.period_error_us,
            lateness_us: t.lateness_us,
            law_call_ns: LawCallJson {
                p50: t.law_call_ns.p50,
                p99: t.law_call_ns.p99,
                max: t.law_call_ns.max,
                clock_read_ns: t.law_call_ns.clock_read_ns,
            },
            overruns: t.overruns,
            wall_s: t.wall_s,
            paced: matches!(pacing, Pacing::WallClock { .. }),
            granted: GrantedJson {
                requested: rt_requested,
                granted: &granted,
            },
            costs: CostsJson {
                k: ep.costs.as_ref().map(|c| c.k),
                w: ep.costs.as_ref().map(|c| c.w),
                own_cost: ep.own_cost,
                duty_cycle: &ep.duty_cycle,
            },
            counters: ep.counters,
            valid: ep.valid,
            status: ep.status,
            rig: rig_stats,
            notes: &notes,
        };
        println!("{}", super::to_json(&out)?);
        return Ok(());
    }
    let mode = match pacing {
        Pacing::WallClock { period_ns, spin_ns } => format!(
            "wall clock, period {:.1} µs, spin {:.0} µs",
            period_ns as f64 / 1e3,
            spin_ns as f64 / 1e3
        ),
        Pacing::ByPlant { .. } => "paced by the rig".into(),
        Pacing::AsFastAsPossible => {
            "as fast as possible; period error = tick time, no period".into()
        }
    };
    println!(
        "ticks          {} ({mode}; {:.3} s wall)",
        ep.ticks, t.wall_s
    );
    println!(
        "period error   p50 {:.2} µs  p99 {:.2} µs  p99.9 {:.2} µs  max {:.2} µs",
        t.period_error_us.p50, t.period_error_us.p99, t.period_error_us.p999, t.period_error_us.max
    );
    if let Some(l) = &t.lateness_us {
        println!(
            "lateness       p50 {:.2} µs  p99 {:.2} µs  p99.9 {:.2} µs  max {:.2} µs",
            l.p50, l.p99, l.p999, l.max
        );
    }
    println!(
        "law call       p50 {} ns  p99 {} ns  max {} ns  (each includes one clock read, ~{} ns)",
        t.law_call_ns.p50, t.law_call_ns.p99, t.law_call_ns.max, t.law_call_ns.clock_read_ns
    );
    println!(
        "overruns       {} (a tick a full period late; counted, schedule re-based, no catch-up)",
        t.overruns
    );
    let yes = |b: bool| match (rt_requested, b) {
        (false, _) => "not requested",
        (true, true) => "granted",
        (true, false) => "refused",
    };
    println!(
        "privileges     SCHED_FIFO {}  mlockall {}  timer slack 1 ns {}",
        yes(granted.sched_fifo),
        yes(granted.mlockall),
        yes(granted.timer_slack)
    );
    for n in &granted.notes {
        println!("               {n}");
    }
    if let Some(c) = &ep.costs {
        println!("costs          K {:.6}  W {:.4}", c.k, c.w);
    }
    if let Some(j) = ep.own_cost {
        println!("own cost       {j:.6}");
    }
    println!("duty cycle     {:?}", ep.duty_cycle);
    let c = &ep.counters;
    println!(
        "safety         non-finite {}  safe-command ticks {}  timeouts {}  disconnects {}  malformed {}",
        c.nonfinite, c.safe_ticks, c.timeouts, c.disconnects, c.malformed
    );
    if let Some(r) = rig_stats {
        println!(
            "rig frames     sent {}  received {}  accepted {}  malformed {}  stale {}  \
             out-of-order {}  lost {}  superseded {}  rig held {}  rig safe {}",
            r.sent,
            r.received,
            r.accepted,
            r.malformed,
            r.stale,
            r.out_of_order,
            r.lost,
            r.superseded,
            r.rig_held,
            r.rig_safe
        );
    }
    println!("status         {}", ep.status);
    for n in notes {
        println!("note           {n}");
    }
    Ok(())
}
