//! `mlc law`: run one law on the simulated mixing layer for settle + T, as an evaluation of a
//! campaign would, and print J_K, J_W, K, W, C_mu and the duty cycle. J is normalised by an
//! unforced run with the same seed and the same stepping (the loop with the safe command), so
//! J = 1 means "no better than no forcing". The law runs exactly as typed.

use anyhow::Result;
use clap::Args;
use serde_json::json;

use mlc::analysis::{j_k, j_w};
use mlc::rt::{EpisodeConfig, EpisodeRunner, Unforced};

use super::plant_args::{FlowArgs, InputArgs, build_law, num};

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
    #[arg(long, default_value_t = 2.0)]
    pub settle: f64,
    /// Scoring time T (s).
    #[arg(long, default_value_t = 10.0)]
    pub t: f64,
    /// Run the reference interpreter instead of the JIT.
    #[arg(long)]
    pub interp: bool,
    #[command(flatten)]
    pub inputs: InputArgs,
    /// Print JSON {"j_k","j_w","k","w","c_mu","duty_cycle",...}.
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: LawArgs) -> Result<()> {
    let mut ml = a.flow.mixing_layer()?;
    // The condition the flow text resolved to (a custom one's boundary-layer class included).
    let flow = ml.config().flow;
    let cfg = EpisodeConfig {
        settle: a.settle,
        duration: a.t,
        inputs: a.inputs.config(false),
        ..Default::default()
    };
    let mut runner = EpisodeRunner::new(&ml, cfg)?;
    let layout = runner.layout();
    let law = build_law(&a.law, &layout, a.interp)?;
    let ep = runner.run(law.as_ref(), &mut ml, a.seed)?;
    let mdot = ep
        .aux_mean
        .iter()
        .find(|(n, _)| n == "mass_flow_kg_s")
        .map(|&(_, v)| v);
    let c_mu = mdot.map(|m| ml.c_mu_of(m));
    let unforced = runner.run(&Unforced::for_plant(&ml, layout.len()), &mut ml, a.seed)?;
    let (c, u) = match (&ep.costs, &unforced.costs) {
        (Some(c), Some(u)) => (c, u),
        _ => anyhow::bail!("the mixing layer returned no probe costs"),
    };
    let (jk, jw) = (j_k(c.k, u.k), j_w(c.w, u.w));
    let duty = ep.duty_cycle.first().copied().unwrap_or(f64::NAN);
    if a.json {
        let v = json!({
            "law": a.law, "flow": a.flow.flow.to_ascii_lowercase(), "flow_condition": flow, "x_mm": a.flow.x, "seed": a.seed,
            "j_k": num(jk), "j_w": num(jw), "k": num(c.k), "w": num(c.w),
            "k_u": num(u.k), "w_u": num(u.w),
            "c_mu": c_mu.map(num), "duty_cycle": num(duty),
            "profile": c.profile.iter().map(|&x| num(x)).collect::<Vec<_>>(),
            "nonfinite": ep.counters.nonfinite, "valid": ep.valid, "status": ep.status,
            "settle_s": a.settle, "t_s": a.t,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "law {} on the mixing layer, flow {} x = {} mm, seed {}, settle {} s + T {} s",
        a.law, a.flow.flow, a.flow.x, a.seed, a.settle, a.t
    );
    println!("J_K   {jk:.4}   (K {:.5} / K_u {:.5} m^2/s^2)", c.k, u.k);
    println!("J_W   {jw:.4}   (W {:.4} / W_u {:.4})", c.w, u.w);
    match c_mu {
        Some(v) => println!("C_mu  {v:.4}"),
        None => println!("C_mu  (no mass-flow signal)"),
    }
    println!("duty  {:.1} %", 100.0 * duty);
    if ep.counters.nonfinite > 0 {
        println!(
            "non-finite outputs on {} ticks (safe command sent)",
            ep.counters.nonfinite
        );
    }
    Ok(())
}
