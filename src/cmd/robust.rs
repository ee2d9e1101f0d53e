//! `mlc robust`: a law, a periodic forcing, or a stored campaign's best law and open-loop
//! reference, run in a training and a test flow condition with the same number of evaluations;
//! prints J in each (mean and rms) and their average. The work is `campaign::robust`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use mlc::campaign::config::FlowCondition;
use mlc::campaign::robust::{
    RobustReport, RobustRequest, Subject, campaign_robustness, robustness,
};
use mlc::campaign::{CampaignConfig, Objective};
use mlc::store::{Durability, Store};

use super::plant_args::campaign_flow;

#[derive(Args, Debug)]
pub struct RobustArgs {
    /// A law in LISP over S0..S6.
    #[arg(long, conflicts_with_all = ["forcing", "campaign"])]
    pub law: Option<String>,
    /// Periodic forcing F,DC (Hz, duty cycle as a fraction), e.g. 19,0.5.
    #[arg(long, conflicts_with = "campaign")]
    pub forcing: Option<String>,
    /// A stored campaign: its best law and its open-loop reference, trained in its own
    /// conditions (--train is then ignored).
    #[arg(long)]
    pub campaign: Option<i64>,
    /// Training flow condition (ls, hs or U1,U2,THETA_MM).
    #[arg(long, default_value = "ls")]
    pub train: String,
    /// Test flow condition.
    #[arg(long, default_value = "hs")]
    pub test: String,
    /// Rake station, mm (ignored with --campaign).
    #[arg(long, default_value_t = 200.0)]
    pub x: f64,
    /// The goal J is reported for (ignored with --campaign).
    #[arg(long, value_parser = parse_goal, default_value = "max_w")]
    pub goal: Objective,
    /// Evaluations per condition (noise seeds), also the unforced runs pooled per condition.
    #[arg(long, default_value_t = 10)]
    pub evaluations: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The database of --campaign.
    #[arg(long, default_value = "mlc.db")]
    pub db: PathBuf,
    #[arg(long)]
    pub json: bool,
}

fn parse_goal(s: &str) -> Result<Objective, String> {
    serde_json::from_value(serde_json::Value::String(s.to_string()))
        .map_err(|_| format!("unknown goal {s:?}: max_k, max_w, min_k or min_w"))
}

fn forcing(text: &str) -> Result<(f64, f64)> {
    let v: Vec<&str> = text.split(',').map(str::trim).collect();
    let [f, dc] = v.as_slice() else {
        bail!("--forcing takes F,DC (Hz, duty cycle in (0, 1)), got {text:?}");
    };
    let f: f64 = f.parse().with_context(|| format!("--forcing: F = {f:?}"))?;
    let dc: f64 = dc
        .parse()
        .with_context(|| format!("--forcing: DC = {dc:?}"))?;
    Ok((f, dc))
}

pub fn run(a: RobustArgs) -> Result<()> {
    let test = campaign_flow(&a.test)?;
    if let Some(id) = a.campaign {
        let store = Store::open(&a.db, Durability::Normal)
            .with_context(|| format!("opening {}", a.db.display()))?;
        let r = campaign_robustness(&store, id, &[test], a.evaluations, a.seed)?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
            return Ok(());
        }
        println!("campaign {id}");
        print_report("best law", &r.best_law);
        match &r.open_loop {
            Some(o) => print_report("open-loop reference", o),
            None => println!("open-loop reference: none"),
        }
        return Ok(());
    }
    let subject = match (&a.law, &a.forcing) {
        (Some(lisp), None) => Subject::Law { lisp: lisp.clone() },
        (None, Some(text)) => {
            let (f, dc) = forcing(text)?;
            Subject::Forcing { f, dc }
        }
        _ => bail!("give --law LISP, --forcing F,DC or --campaign ID"),
    };
    let mut config = CampaignConfig {
        goal: a.goal,
        ..CampaignConfig::default()
    };
    config.mixing_layer.flow = vec![campaign_flow(&a.train)?, test];
    config.mixing_layer.station_mm = a.x;
    let r = robustness(&RobustRequest {
        config,
        subject,
        evaluations: a.evaluations,
        seed: a.seed,
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print_report("", &r);
    }
    Ok(())
}

fn flow_label(f: &FlowCondition) -> String {
    match f {
        FlowCondition::Ls => "low speed (ls)".into(),
        FlowCondition::Hs => "high speed (hs)".into(),
        FlowCondition::Custom(c) => format!("{},{},{} mm", c.u1, c.u2, c.theta_mm),
    }
}

fn print_report(title: &str, r: &RobustReport) {
    let what = match &r.subject {
        Subject::Law { lisp } => format!("law {lisp}"),
        Subject::Forcing { f, dc } => format!("forcing {f} Hz, duty cycle {:.0} %", dc * 100.0),
    };
    if title.is_empty() {
        println!("{what}, x = {} mm, goal {}", r.station_mm, r.goal.name());
    } else {
        println!(
            "{title}: {what}, x = {} mm, goal {}",
            r.station_mm,
            r.goal.name()
        );
    }
    for c in &r.conditions {
        println!(
            "  {:<28} J = {:.4} +- {:.4} (rms over {} evaluations, {} bad; reference +- {:.1} %)",
            flow_label(&c.flow),
            c.j_mean,
            c.j_rms,
            c.evaluations,
            c.bad,
            100.0 * c.reference_rel_se
        );
    }
    println!("  <J> = {:.4}", r.mean_j);
}
