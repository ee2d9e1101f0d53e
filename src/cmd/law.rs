//! `mlc law`: run one law on the simulated mixing layer for settle + T, as an evaluation of a
//! campaign would, and print J_K, J_W, K, W, C_mu and the duty cycle. J is normalised by an
//! unforced run with the same seed and the same stepping (the loop with the safe command), so
//! J = 1 means "no better than no forcing". The law runs exactly as typed. The work is
//! `campaign::law_run::run_law`, which the server's `/laws/run` calls too.

use anyhow::{Result, anyhow};
use clap::Args;
use serde::Serialize;

use mlc::analysis::FigureWindow;
use mlc::analysis::costs::{PAPER_SETTLE, PAPER_T};
use mlc::analysis::plot::write_figures;
use mlc::campaign::config::PiGain;
use mlc::campaign::law_run::{ConditionReport, LawRunRequest, run_law};
use mlc::campaign::{CampaignConfig, CampaignError};
use mlc::sim::mixing_layer as ml;

use super::eval::describe_parse_error;
use super::plant_args::{FlowArgs, InputArgs, campaign_flow};

#[derive(Args, Debug)]
pub struct LawArgs {
    /// The law in OpenMLC LISP over S0..S6 (u' of the 7 feedback probes), e.g. '(- S3 0.1)'.
    pub law: String,
    #[command(flatten)]
    pub flow: FlowArgs,
    /// Noise seed (the same for the law and its unforced reference).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Settle time before scoring (s).
    #[arg(long, default_value_t = PAPER_SETTLE)]
    pub settle: f64,
    /// Scoring time T (s).
    #[arg(long, default_value_t = PAPER_T)]
    pub t: f64,
    /// Run the reference interpreter instead of the JIT.
    #[arg(long)]
    pub interp: bool,
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Print JSON {"j_k","j_w","k","w","c_mu","duty_cycle",...}.
    #[arg(long)]
    pub json: bool,
    /// Write the run's figures into DIR, each as CSV and PNG: variance profile, actuation
    /// spectrum, pseudo-visualisation (the last --window seconds), plenum pressure.
    #[arg(long, value_name = "DIR")]
    pub figures: Option<std::path::PathBuf>,
    /// Length of the pseudo-visualisation and plenum window (s), at the end of T.
    #[arg(long, default_value_t = 1.0)]
    pub window: f64,
}

/// What `mlc law --json` prints (non-finite numbers as null).
#[derive(Serialize)]
struct LawOutput<'a> {
    law: &'a str,
    flow: String,
    /// The condition the flow text resolved to (a custom one's boundary-layer class included).
    flow_condition: ml::Flow,
    x_mm: f64,
    seed: u64,
    j_k: f64,
    j_w: f64,
    k: f64,
    w: f64,
    k_u: f64,
    w_u: f64,
    c_mu: f64,
    duty_cycle: f64,
    profile: &'a [f64],
    nonfinite: u64,
    valid: bool,
    status: mlc::rt::EpisodeStatus,
    settle_s: f64,
    t_s: f64,
}

/// The campaign config that runs what the flags describe.
fn config(a: &LawArgs) -> Result<CampaignConfig> {
    let flow = campaign_flow(&a.flow.flow)?;
    let mut cfg = CampaignConfig {
        settle: Some(a.settle),
        t: Some(a.t),
        inputs: a.inputs.config(false),
        ..CampaignConfig::default()
    };
    cfg.mixing_layer.flow = vec![flow];
    cfg.mixing_layer.station_mm = a.flow.x;
    if a.flow.high_gain {
        cfg.mixing_layer.pi = PiGain::HighGain;
        cfg.mixing_layer.plenum_mbar = 25.0;
    }
    Ok(cfg)
}

pub fn run(a: LawArgs) -> Result<()> {
    // The flow and station checks of the plant itself, with their messages.
    let flow_condition = a.flow.mixing_layer()?.config().flow;
    let req = LawRunRequest {
        config: config(&a)?,
        lisp: a.law.clone(),
        seed: a.seed,
        interpreter: a.interp,
        figures: a.figures.as_ref().map(|_| FigureWindow {
            seconds: a.window,
            before_end_s: 0.0,
        }),
    };
    let report = run_law(&req).map_err(|e| match e {
        CampaignError::Parse(p) => anyhow!("{}", describe_parse_error(&a.law, &p)),
        e => e.into(),
    })?;
    let c: &ConditionReport = report
        .conditions
        .first()
        .ok_or_else(|| anyhow!("the mixing layer returned no condition"))?;
    if let (Some(dir), Some(fig)) = (&a.figures, &report.figures) {
        let files = write_figures(fig, dir, &a.law)?;
        eprintln!("wrote {} files into {}", files.len(), dir.display());
    }
    if a.json {
        let out = LawOutput {
            law: &a.law,
            flow: a.flow.flow.to_ascii_lowercase(),
            flow_condition,
            x_mm: a.flow.x,
            seed: a.seed,
            j_k: c.j_k,
            j_w: c.j_w,
            k: c.k,
            w: c.w,
            k_u: c.k_u,
            w_u: c.w_u,
            c_mu: c.c_mu,
            duty_cycle: c.duty,
            profile: &c.profile,
            nonfinite: c.nonfinite,
            valid: c.valid,
            status: c.status,
            settle_s: a.settle,
            t_s: a.t,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "law {} on the mixing layer, flow {} x = {} mm, seed {}, settle {} s + T {} s",
        a.law, a.flow.flow, a.flow.x, a.seed, a.settle, a.t
    );
    println!(
        "J_K   {:.4}   (K {:.5} / K_u {:.5} m^2/s^2)",
        c.j_k, c.k, c.k_u
    );
    println!("J_W   {:.4}   (W {:.4} / W_u {:.4})", c.j_w, c.w, c.w_u);
    if c.c_mu.is_finite() {
        println!("C_mu  {:.4}", c.c_mu);
    } else {
        println!("C_mu  (no mass-flow signal)");
    }
    println!("duty  {:.1} %", 100.0 * c.duty);
    if c.nonfinite > 0 {
        println!(
            "non-finite outputs on {} ticks (safe command sent)",
            c.nonfinite
        );
    }
    Ok(())
}
