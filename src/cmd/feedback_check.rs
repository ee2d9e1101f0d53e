//! `mlc feedback-check`: the diagnostics of `campaign::feedback` (phase coherence, relay laws,
//! bursts against continuous forcing) on the simulated mixing layer, as a table or JSON.

use anyhow::{Context, Result, bail};
use clap::Args;

use mlc::campaign::feedback::{
    BlobCheck, BlobFigures, BlobRelayCheck, FeedbackCheck, FeedbackCheckRequest, RunFigures,
    feedback_check,
};
use mlc::campaign::presets;

use super::plant_args::campaign_flow;

#[derive(Args, Debug)]
pub struct FeedbackCheckArgs {
    /// Flow condition (ls, hs or U1,U2,THETA_MM).
    #[arg(long, default_value = "ls")]
    pub flow: String,
    /// Rake station, mm.
    #[arg(long, default_value_t = 200.0)]
    pub x: f64,
    /// The periodic forcing F,DC (Hz, duty cycle as a fraction): the open-loop optimum of LS at
    /// 200 mm by default.
    #[arg(long, default_value = "19,0.5")]
    pub forcing: String,
    /// Burst switching frequencies (Hz), comma-separated.
    #[arg(long, default_value = "0.2,0.5,1,2")]
    pub bursts: String,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Skip the physics check against the vortex-blob layer (jittered periods, relays; about
    /// 30 s of CPU).
    #[arg(long)]
    pub no_blob: bool,
    #[arg(long)]
    pub json: bool,
}

fn numbers(flag: &str, text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .with_context(|| format!("--{flag}: {s:?} is not a number"))
        })
        .collect()
}

pub fn run(a: FeedbackCheckArgs) -> Result<()> {
    let mut config = presets::get("maxw-ls-200").context("the maxw-ls-200 preset")?;
    config.mixing_layer.flow = vec![campaign_flow(&a.flow)?];
    config.mixing_layer.station_mm = a.x;
    let forcing = numbers("forcing", &a.forcing)?;
    let [f, dc] = forcing.as_slice() else {
        bail!("--forcing takes F,DC, got {:?}", a.forcing);
    };
    let burst_hz = numbers("bursts", &a.bursts)?;
    if let Some(b) = burst_hz.iter().find(|b| !(**b > 0.0 && **b < *f)) {
        bail!("--bursts: each must be in (0, F = {f}) Hz, got {b}");
    }
    let report = feedback_check(&FeedbackCheckRequest {
        config,
        seed: a.seed,
        forcing: (*f, *dc),
        burst_hz,
        blob: !a.no_blob,
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report);
    }
    Ok(())
}

fn figures(r: &RunFigures) -> String {
    format!(
        "J_K {:.3}  J_W {:.3}  C_mu {:.3}  duty {:.2}  f {:.2} Hz  switch-ons {:.1}/s",
        r.j_k, r.j_w, r.c_mu, r.duty, r.dominant_hz, r.switch_hz
    )
}

fn print_report(r: &FeedbackCheck) {
    let c = &r.coherence;
    println!(
        "feedback check, x = {} mm, flow {:?}, seed {}",
        r.station_mm, r.flow, r.seed
    );
    println!(
        "\nphase coherence with periodic forcing at {} Hz, dc {:.0} % ({}); convection delay \
         x/U_c = {:.1} ms",
        c.f,
        c.dc * 100.0,
        figures(&c.forcing),
        c.convection_delay_s * 1e3
    );
    println!("  input probe  coherence  phase delay (ms, modulo the period)");
    for s in &c.sensors {
        println!(
            "  {:5} {:5}  {:9.3}  {:8.1}",
            s.input,
            s.probe,
            s.coherence.msc,
            s.phase_delay_s * 1e3
        );
    }
    println!("\nrelay laws b = H(law): the loop's own oscillation, and periodic forcing there");
    for l in &r.relays {
        match &l.periodic {
            Some(p) => println!(
                "  {:10} closed loop {}\n  {:10} periodic    {}",
                l.lisp,
                figures(&l.closed_loop),
                "",
                figures(p)
            ),
            None => println!(
                "  {:10} does not oscillate: {}",
                l.lisp,
                figures(&l.closed_loop)
            ),
        }
    }
    println!("\nthe actuator: bursts of the forcing against continuous forcing at dc/2");
    for a in &r.actuator {
        println!("  PI {:?}", a.pi);
        println!("    continuous at dc   {}", figures(&a.full));
        println!(
            "    continuous at dc/2 {}  plenum {:.2} mbar",
            figures(&a.continuous),
            a.plenum_continuous_mbar
        );
        for b in &a.bursts {
            println!(
                "    bursts at {:4} Hz {}  plenum {:.2} mbar first 50 ms, {:.2} mbar while on",
                b.burst_hz,
                figures(&b.bursts),
                b.plenum_burst_start_mbar,
                b.plenum_on_mbar
            );
        }
    }
    if let Some(b) = &r.blob {
        print_blob(b);
    }
}

fn blob_figures(b: &BlobFigures) -> String {
    format!(
        "J_K {:.3}  J_W {:.3}  duty {:.2}  f {:.2} Hz  switch-ons {:.1}/s",
        b.j_k, b.j_w, b.duty, b.dominant_hz, b.switch_hz
    )
}

fn print_blob(b: &BlobCheck) {
    println!(
        "
the vortex-blob layer (Biot-Savart alone) against the band model; jittered periods at \
         {} Hz, dc {:.0} %, means over {} seeds",
        b.f,
        b.dc * 100.0,
        b.seeds
    );
    println!("  sigma   band J_K  band J_W   blob J_K  blob J_W");
    for p in &b.regularity {
        println!(
            "  {:5.2}  {:8.3}  {:8.3}  {:9.3}  {:8.3}",
            p.sigma, p.j_k, p.j_w, p.blob_j_k, p.blob_j_w
        );
    }
    println!("  the clean wave chattered: each on-tick off with probability q");
    println!("  q       switch-ons/s  band J_K  band J_W   blob J_K  blob J_W");
    for p in &b.chatter {
        println!(
            "  {:5.2}  {:12.1}  {:8.3}  {:8.3}  {:9.3}  {:8.3}",
            p.flicker, p.switch_hz, p.j_k, p.j_w, p.blob_j_k, p.blob_j_w
        );
    }
    println!("  relays b = H(sign u'_k) on the blob layer's rake, and the clean wave there");
    print_blob_relays(&b.relays);
    println!(
        "  the same relays reading u' + white noise of {} times its rms (a hot wire's fine scales)",
        b.relay_noise
    );
    print_blob_relays(&b.noisy_relays);
}

fn print_blob_relays(relays: &[BlobRelayCheck]) {
    for l in relays {
        let name = format!(
            "probe {:2} {}",
            l.probe,
            if l.sign > 0.0 { "+" } else { "-" }
        );
        match &l.periodic {
            Some(p) => println!(
                "  {name}  closed loop {}
  {:10}  periodic    {}",
                blob_figures(&l.closed_loop),
                "",
                blob_figures(p)
            ),
            None => println!(
                "  {name}  does not oscillate: {}",
                blob_figures(&l.closed_loop)
            ),
        }
    }
}
