//! `mlc run`, `mlc export`, `mlc presets`: campaigns from the command line. Parses arguments
//! into library calls, draws the progress bar, prints the summary; the work is in `campaign`,
//! and `mlc run` drives it through the same manager (create or resume, stop) as the server.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use mlc::campaign::{
    self, CampaignConfig, Event, EventKind, EventSink, Manager, ManagerOptions, Summary, overrides,
    presets,
};
use mlc::store::{CampaignStatus, Durability, Store};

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
    /// Override one config field, `PATH=VALUE` with a dotted path (repeatable): VALUE is read
    /// as JSON, else taken as a string, e.g. `--set gp.generations=3 --set name=trial`.
    #[arg(long = "set", value_name = "PATH=VALUE", conflicts_with = "resume")]
    pub set: Vec<String>,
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

/// Ctrl-C stops campaign `id` after the evaluations in flight; it can be resumed.
fn stop_on_sigint(manager: Manager, id: i64) {
    unsafe {
        libc::signal(
            libc::SIGINT,
            on_sigint as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
    std::thread::spawn(move || {
        while !INTERRUPTED.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
        }
        if let Err(e) = manager.stop(id) {
            eprintln!("stopping campaign {id}: {e}");
        }
    });
}

/// The config from --preset or --config, with the --set overrides (then --seed and
/// --parallelism) merged in and validated as a whole: the same path as the server's
/// `{"preset": ..., "set": {...}}` requests.
fn load_config(args: &RunArgs) -> Result<CampaignConfig> {
    let mut set = args
        .set
        .iter()
        .map(|a| overrides::parse_set_argument(a))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(seed) = args.seed {
        set.push(("seed".into(), serde_json::json!(seed)));
    }
    if let Some(p) = args.parallelism {
        set.push(("parallelism".into(), serde_json::json!(p)));
    }
    let base = if let Some(name) = &args.preset {
        CampaignConfig::from_preset_request(&overrides::preset_request(name, &[]))?
    } else if let Some(path) = &args.config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("in {}", path.display()))?;
        let mut cfg = CampaignConfig::from_preset_request(&v)
            .with_context(|| format!("in {}", path.display()))?;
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
    Ok(base.with_overrides(&set)?)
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
    // The sink runs on the campaign's thread; indicatif's bar is thread-safe and never blocks
    // for long.
    let n_g = Arc::new(AtomicUsize::new(0));
    let sink: EventSink = {
        let (bar, n_g) = (bar.clone(), n_g.clone());
        Arc::new(move |e: &Event| progress(&bar, &n_g, e))
    };
    let manager = Manager::new(
        ManagerOptions {
            parallelism: args.parallelism,
            ..ManagerOptions::new(&args.db)
        },
        sink,
    )
    .with_context(|| format!("opening {}", args.db.display()))?;
    let store = Store::open(&args.db, Durability::Normal)
        .with_context(|| format!("opening {}", args.db.display()))?;
    // Create or resume: an unfinished campaign with the same config and seed is resumed
    // (unless --new), exactly as the server resumes one by id.
    let id = match args.resume {
        Some(id) => {
            manager.resume(id)?;
            id
        }
        None => {
            let cfg = load_config(&args)?;
            let existing = if args.new {
                None
            } else {
                campaign::find_unfinished(&store, &cfg)?
            };
            match existing {
                Some(id) => {
                    manager.resume(id)?;
                    id
                }
                None => manager.submit(cfg)?,
            }
        }
    };
    stop_on_sigint(manager.clone(), id);
    let started = Instant::now();
    manager.wait(id, None);
    bar.finish_and_clear();
    let row = store
        .campaign(id)?
        .with_context(|| format!("campaign {id} vanished"))?;
    match row.status {
        CampaignStatus::Finished => {
            let s = campaign::summary(&store, id, started.elapsed())?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print_summary(&s);
            }
            Ok(())
        }
        CampaignStatus::Stopped => {
            eprintln!(
                "campaign {id} stopped; `mlc run --resume {id} --db {}` continues it",
                args.db.display()
            );
            std::process::exit(130);
        }
        CampaignStatus::Failed => bail!(
            "campaign {id} failed: {}",
            row.message.as_deref().unwrap_or("no message")
        ),
        s => bail!("campaign {id} ended with status {}", s.as_str()),
    }
}

/// Draw one event on the progress bar.
fn progress(bar: &ProgressBar, n_g: &AtomicUsize, e: &Event) {
    let id = e.campaign_id;
    match &e.kind {
        EventKind::Started {
            committed,
            expected,
            generations,
            resumed,
        } => {
            n_g.store(*generations, Ordering::Relaxed);
            bar.set_length(*expected);
            bar.set_prefix(format!("campaign {id}, gen 1/{generations}"));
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
            let n_g = n_g.load(Ordering::Relaxed);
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
        // A cluster's lost task is worth a line (it is retried, or becomes a bad value).
        EventKind::EvaluationState {
            generation,
            slot,
            repetition,
            attempt,
            state: mlc::campaign::event::EvaluationState::Lost { reason, .. },
            ..
        } => {
            let which = match (slot, repetition) {
                (Some(s), Some(r)) => format!("g{generation}/{s}.{r}"),
                _ => format!("a reference run of generation {generation}"),
            };
            bar.println(format!("{which} (attempt {attempt}): {reason}"));
        }
        EventKind::EvaluationState { .. } | EventKind::Ended { .. } | EventKind::Failed { .. } => {}
    }
}

fn print_summary(s: &Summary) {
    println!("campaign {} finished in {:.2} s", s.campaign_id, s.wall_s);
    println!("best law: {}", s.best.lisp);
    println!("          b = {}", s.best.infix);
    println!(
        "J = {:.4} (chosen by the {}); over its {} evaluations: mean {:.4} +- {:.4} (se), \
         rms {:.4}",
        s.best.j, s.best.chosen_by, s.best.evaluations, s.best.j_mean, s.best.j_se, s.best.j_rms
    );
    match &s.open_loop {
        Some(o) => println!(
            "open-loop reference: f = {:.2} Hz, dc = {:.0} %: J = {:.4}; over its {} \
             measurements: mean {:.4} +- {:.4} (se), rms {:.4}",
            o.f,
            o.dc * 100.0,
            o.j,
            o.evaluations,
            o.j_mean,
            o.j_se,
            o.j_rms
        ),
        None => println!("open-loop reference: none"),
    }
    let r = &s.reference;
    println!(
        "unforced reference ({} policy, {} run(s) per measurement): the last estimate averages \
         {} run(s), relative standard error {:.2} % (one run scatters by {:.2} %)",
        r.policy,
        r.runs_per_measurement,
        r.runs,
        r.rel_se * 100.0,
        r.single_run_rel_sd * 100.0
    );
    if s.candidates.len() > 1 {
        println!("final statistics, every candidate (best mean first):");
        for c in &s.candidates {
            println!(
                "  J = {:.4} +- {:.4} over {} evaluations  {}",
                c.j_mean, c.j_rms, c.evaluations, c.lisp
            );
        }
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

/// One preset of `mlc presets --json`.
#[derive(serde::Serialize)]
struct PresetJson<'a> {
    name: &'a str,
    description: &'a str,
    /// Evaluations the preset's campaign runs.
    evaluations: u64,
    config: &'a CampaignConfig,
}

pub fn presets(args: PresetsArgs) -> Result<()> {
    let all = presets::all();
    if args.json {
        let v: Vec<PresetJson> = all
            .iter()
            .map(|p| PresetJson {
                name: p.name,
                description: p.description,
                evaluations: campaign::expected_evaluations(&p.config),
                config: &p.config,
            })
            .collect();
        println!("{}", super::to_json(&v)?);
    } else {
        let w = all.iter().map(|p| p.name.len()).max().unwrap_or(0);
        for p in &all {
            println!("{:w$}  {}", p.name, p.description);
        }
    }
    Ok(())
}
