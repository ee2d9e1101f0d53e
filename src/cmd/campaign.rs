//! `mlc run`, `mlc export`, `mlc presets`: campaigns from the command line. Parses arguments
//! into library calls, draws the progress bar, prints the summary; the work is in `campaign`.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use mlc::campaign::{self, CampaignConfig, Event, EventKind, RunEnd, RunOptions, Summary, presets};
use mlc::store::{Durability, Store};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// A named experiment (see `mlc presets`).
    #[arg(long, conflicts_with_all = ["config", "resume"])]
    pub preset: Option<String>,
    /// A campaign config file (JSON).
    #[arg(long, conflicts_with = "resume")]
    pub config: Option<PathBuf>,
    /// Resume the campaign with this id.
    #[arg(long)]
    pub resume: Option<i64>,
    /// The SQLite database.
    #[arg(long, default_value = "mlc.db")]
    pub db: PathBuf,
    /// Override the config's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override the config's worker threads (0 = every core).
    #[arg(long)]
    pub parallelism: Option<usize>,
    /// Start a new campaign even when an unfinished one with the same config and seed exists
    /// (by default `mlc run` resumes it).
    #[arg(long)]
    pub new: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ExportFormat {
    Json,
    Csv,
}

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// Campaign id.
    pub id: i64,
    #[arg(long, value_enum, default_value = "json")]
    pub format: ExportFormat,
    #[arg(long, default_value = "mlc.db")]
    pub db: PathBuf,
}

#[derive(Args, Debug)]
pub struct PresetsArgs {
    /// Print every preset with its full config as JSON.
    #[arg(long)]
    pub json: bool,
}

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigint(_: libc::c_int) {
    INTERRUPTED.store(true, Ordering::SeqCst);
    // A second Ctrl-C kills as usual; committed evaluations are safe either way.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_DFL);
    }
}

/// Ctrl-C stops after the evaluations in flight; the campaign can be resumed.
fn stop_on_sigint() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    unsafe {
        libc::signal(
            libc::SIGINT,
            on_sigint as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
    let s = stop.clone();
    std::thread::spawn(move || {
        while !INTERRUPTED.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        s.store(true, Ordering::SeqCst);
    });
    stop
}

fn load_config(args: &RunArgs) -> Result<CampaignConfig> {
    let mut cfg = if let Some(name) = &args.preset {
        presets::get(name).with_context(|| {
            format!(
                "unknown preset {name:?}; known: {}",
                presets::names().join(", ")
            )
        })?
    } else if let Some(path) = &args.config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut cfg =
            CampaignConfig::from_json(&text).with_context(|| format!("in {}", path.display()))?;
        if cfg.name.is_empty() {
            cfg.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        cfg
    } else {
        bail!("give --preset NAME, --config FILE or --resume ID");
    };
    if let Some(seed) = args.seed {
        cfg.seed = seed;
    }
    if let Some(p) = args.parallelism {
        cfg.parallelism = p;
    }
    cfg.validate()?;
    Ok(cfg)
}

pub fn run(args: RunArgs) -> Result<()> {
    if let Some(p) = args.parallelism
        && p > campaign::config::MAX_PARALLELISM
    {
        bail!(
            "--parallelism must be between 0 (every core) and {}, got {p}",
            campaign::config::MAX_PARALLELISM
        );
    }
    let mut store = Store::open(&args.db, Durability::Normal)
        .with_context(|| format!("opening {}", args.db.display()))?;
    let id = match args.resume {
        Some(id) => id,
        None => {
            let cfg = load_config(&args)?;
            let existing = if args.new {
                None
            } else {
                campaign::find_unfinished(&store, &cfg)?
            };
            match existing {
                Some(id) => id,
                None => campaign::create(&store, &cfg)?,
            }
        }
    };
    let opts = RunOptions {
        stop: stop_on_sigint(),
        parallelism: args.parallelism,
        ..RunOptions::default()
    };
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} {prefix} [{bar:30}] {pos}/{len} evaluations, {msg}, ETA {eta}",
            )
            .map_err(|e| anyhow::anyhow!("progress bar template: {e}"))?
            .progress_chars("=> "),
        );
        b.set_prefix("starting");
        b.set_message("best J -");
        b
    };
    let mut n_g = 0usize;
    let mut on_event = |e: &Event| match &e.kind {
        EventKind::Started {
            committed,
            expected,
            generations,
            resumed,
        } => {
            n_g = *generations;
            bar.set_length(*expected);
            bar.set_prefix(format!("campaign {id}, gen 1/{n_g}"));
            bar.set_message("best J -");
            if *resumed {
                bar.println(format!(
                    "resuming campaign {id}: {committed} evaluations committed"
                ));
            }
        }
        EventKind::OpenLoopMap {
            f, dc, j, points, ..
        } => {
            bar.println(format!(
                "open-loop map: {points} points, best f = {f:.2} Hz, dc = {:.0} %, J = {j:.4}",
                dc * 100.0
            ));
        }
        EventKind::References { generation, .. } => {
            bar.set_prefix(format!("campaign {id}, gen {generation}/{n_g}"));
        }
        EventKind::Evaluation { .. } => bar.inc(1),
        EventKind::Generation {
            generation,
            best_j: j,
            ..
        } => {
            bar.set_message(format!("gen {generation} best J {j:.4}"));
        }
        EventKind::Ended { .. } | EventKind::Failed { .. } => {}
    };
    let end = campaign::run(&mut store, id, &opts, &mut on_event)?;
    bar.finish_and_clear();
    match end {
        RunEnd::Stopped => {
            eprintln!(
                "campaign {id} stopped; `mlc run --resume {id} --db {}` continues it",
                args.db.display()
            );
            std::process::exit(130);
        }
        RunEnd::Finished(s) => {
            if args.json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print_summary(&s);
            }
        }
    }
    Ok(())
}

fn print_summary(s: &Summary) {
    println!("campaign {} finished in {:.2} s", s.campaign_id, s.wall_s);
    println!("best law: {}", s.best.lisp);
    println!("          b = {}", s.best.infix);
    println!(
        "J = {:.4} (estimator); over its {} evaluations: mean {:.4}, rms {:.4}",
        s.best.j, s.best.evaluations, s.best.j_mean, s.best.j_rms
    );
    match &s.open_loop {
        Some(o) => println!(
            "open-loop reference: f = {:.2} Hz, dc = {:.0} %: J = {:.4}, mean {:.4}, rms {:.4}",
            o.f,
            o.dc * 100.0,
            o.j,
            o.j_mean,
            o.j_rms
        ),
        None => println!("open-loop reference: none"),
    }
    println!(
        "best law: dominant frequency {:.2} Hz, duty cycle {:.1} %, C_mu {:.3}",
        s.dominant_hz,
        s.duty * 100.0,
        s.c_mu
    );
}

pub fn export(args: ExportArgs) -> Result<()> {
    let store = Store::open(&args.db, Durability::Normal)
        .with_context(|| format!("opening {}", args.db.display()))?;
    let out = std::io::stdout();
    let mut out = out.lock();
    match args.format {
        ExportFormat::Json => {
            let v = store.export_json(args.id)?;
            serde_json::to_writer_pretty(&mut out, &v)?;
            writeln!(out)?;
        }
        ExportFormat::Csv => store.export_csv(args.id, &mut out)?,
    }
    Ok(())
}

pub fn presets(args: PresetsArgs) -> Result<()> {
    let all = presets::all();
    if args.json {
        let v: Vec<_> = all
            .iter()
            .map(|p| {
                serde_json::json!({
                    "name": p.name,
                    "description": p.description,
                    "evaluations": campaign::expected_evaluations(&p.config),
                    "config": p.config,
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let w = all.iter().map(|p| p.name.len()).max().unwrap_or(0);
        for p in &all {
            println!("{:w$}  {}", p.name, p.description);
        }
    }
    Ok(())
}
