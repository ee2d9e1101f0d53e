//! `mlc sysid`: ERA/OKID system identification of the simulated mixing layer (the paper's
//! appendix) as a summary table, JSON, or figures (CSV data and PNG charts) in a directory.

use std::io::IsTerminal;
use std::path::Path;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use mlc::analysis::plot::{Chart, Curve, chart_png};
use mlc::campaign::sysid::{SysidReport, SysidRequest, run_sysid};

use super::plant_args::FlowArgs;

#[derive(Args, Debug)]
pub struct SysidArgs {
    #[command(flatten)]
    pub flow: FlowArgs,
    /// ERA model order r.
    #[arg(long, default_value_t = 15)]
    pub order: usize,
    /// Repeats R of the 30 s pseudo-random sequence that are phase-averaged (the held-out
    /// sequence is averaged over as many).
    #[arg(long, default_value_t = 300)]
    pub repeats: usize,
    /// Repeats of the held-out sequence (default: --repeats).
    #[arg(long)]
    pub holdout_repeats: Option<usize>,
    /// OKID observer order (past samples of 4 ms).
    #[arg(long, default_value_t = 40)]
    pub observer_order: usize,
    /// Markov parameters recovered by OKID (samples of 4 ms).
    #[arg(long, default_value_t = 100)]
    pub markov: usize,
    /// Seed of the sequences and of every repeat's noise (map: seeds SEED.. SEED+MAP_SEEDS-1).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Noise seeds of the open-loop map set beside J_model (0: no map).
    #[arg(long, default_value_t = 3)]
    pub map_seeds: u64,
    /// Print the whole report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the figures into this directory: each figure's data as CSV and as a PNG chart.
    #[arg(long, value_name = "DIR")]
    pub figures: Option<std::path::PathBuf>,
    /// The probe of the reconstruction figure (0: y = -92 mm on the low-speed side, 10: the
    /// centre, 20: y = +92 mm on the high-speed side).
    #[arg(long, default_value_t = 10)]
    pub probe: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: SysidArgs) -> Result<()> {
    let plant = *a.flow.mixing_layer()?.config();
    let probes = mlc::sim::mixing_layer::NP;
    if a.probe >= probes {
        anyhow::bail!(
            "--probe {} is out of range: 0 <= probe <= {}",
            a.probe,
            probes - 1
        );
    }
    let req = SysidRequest {
        order: a.order,
        repeats: a.repeats,
        holdout_repeats: a.holdout_repeats,
        seed: a.seed,
        map_seeds: a.map_seeds,
        okid: mlc::analysis::sysid::OkidOptions {
            observer_order: a.observer_order,
            markov: a.markov,
            ..Default::default()
        },
        ..SysidRequest::new(plant)
    };
    let bar = if a.quiet || !std::io::stderr().is_terminal() {
        ProgressBar::hidden()
    } else {
        let b = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template(
                "{spinner} sysid [{bar:30}] {pos}/{len} runs (repeats, then map seeds), ETA {eta}",
            )
            .map_err(|e| anyhow::anyhow!("progress bar template: {e}"))?
            .progress_chars("=> "),
        );
        b
    };
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let report = run_sysid(&req, &progress)?;
    bar.finish_and_clear();
    if let Some(dir) = &a.figures {
        write_figures(dir, &report)?;
        write_charts(dir, &report, a.probe)?;
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_summary(&a, &report);
    Ok(())
}

fn print_summary(a: &SysidArgs, r: &SysidReport) {
    let f = &r.flow_condition;
    println!(
        "system identification: flow {} (U1 {} m/s, U2 {} m/s), x = {} mm; R = {} repeats (held out: {}), {} s runs at {} ms, seed {}",
        a.flow.flow,
        f.u1,
        f.u2,
        r.x_mm,
        r.request.repeats,
        r.holdout_repeats,
        r.request.t_run,
        r.request.dt * 1e3,
        r.request.seed
    );
    println!(
        "actuation: Poisson holds (lambda {}, quantum {} ms), mean hold {:.4} s, duty {:.3} / {:.3} (identification / held out)",
        r.request.lambda,
        r.request.mean_hold / r.request.lambda * 1e3,
        r.mean_hold_s,
        r.duty[0],
        r.duty[1]
    );
    println!(
        "OKID: observer order {}, {} unknowns per probe (rank {}), {} Markov parameters; ERA: Hankel {} x {} blocks, order {}",
        r.request.okid.observer_order,
        r.okid_unknowns,
        r.okid_rank,
        r.markov_okid[0].len(),
        r.hankel_rows,
        r.hankel_cols,
        r.order
    );
    let sv = &r.hankel_singular_values;
    let s0 = sv[0];
    let show: Vec<String> = (0..sv.len().min(30))
        .map(|k| format!("{:.2e}", sv[k] / s0))
        .collect();
    println!(
        "Hankel singular values / first ({} in all): {}",
        sv.len(),
        show.join(" ")
    );
    println!(
        "model: spectral radius {:.4}; poles (f Hz, sigma 1/s): {}",
        r.spectral_radius,
        r.poles
            .iter()
            .filter(|p| p.im >= 0.0)
            .map(|p| format!("({:.1}, {:.1})", p.f_hz, p.sigma_per_s))
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!(
        "probe | impulse err | fit err | held-out err | FIR held-out | noise floor | coherent share"
    );
    for i in 0..r.prediction_error.len() {
        println!(
            "{:>5} | {:>11.3} | {:>7.3} | {:>12.3} | {:>12.3} | {:>11.3} | {:>14.3}",
            i,
            r.impulse_error[i],
            r.fit_error[i],
            r.prediction_error[i],
            r.fir_prediction_error[i],
            r.noise_floor[i],
            r.coherent_share[i]
        );
    }
    println!(
        "held-out error over all probes: {:.3} (1 = the zero model); OKID's Markov parameters as an FIR filter: {:.3}",
        r.prediction_error_total, r.fir_prediction_error_total
    );
    println!(
        "ERA order sweep (held-out / identification error over all probes): {}",
        r.order_sweep
            .iter()
            .map(|o| format!(
                "r={}: {:.3}/{:.3}",
                o.order, o.prediction_error_total, o.fit_error_total
            ))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "J_model against the simulated open-loop map (K_u = {:.4}), dc = 50 %:",
        r.k_u
    );
    println!("{:>8} | J_model | J_K map | J_W map | dropped", "f [Hz]");
    for p in r.j_model.iter().filter(|p| p.dc == 0.5) {
        println!(
            "{:>8.2} | {:>7.3} | {:>7.3} | {:>7.3} | {:>7.4}",
            p.f, p.j_model, p.j_k_map, p.j_w_map, p.dropped_share
        );
    }
    let t = &r.timing;
    println!(
        "wall: simulate {:.1} s, fit {:.1} s, map {:.1} s, total {:.1} s",
        t.simulate_s, t.fit_s, t.map_s, t.total_s
    );
}

fn write(dir: &Path, name: &str, s: String) -> Result<()> {
    let p = dir.join(name);
    std::fs::write(&p, s).with_context(|| format!("writing {}", p.display()))
}

/// One CSV per figure: Hankel singular values, impulse responses, errors per probe, Bode,
/// J_model against the map, the held-out prediction window.
fn write_figures(dir: &Path, r: &SysidReport) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let np = r.prediction_error.len();
    let mut s = String::from("k,sigma,sigma_rel\n");
    for (k, v) in r.hankel_singular_values.iter().enumerate() {
        s.push_str(&format!(
            "{},{},{}\n",
            k + 1,
            v,
            v / r.hankel_singular_values[0]
        ));
    }
    write(dir, "hankel_singular_values.csv", s)?;
    let mut s = String::from("t_s,taper");
    for i in 0..np {
        s.push_str(&format!(",okid_{i},model_{i}"));
    }
    s.push('\n');
    for k in 0..r.markov_okid[0].len() {
        s.push_str(&format!(
            "{},{}",
            k as f64 * r.request.dt,
            r.taper_weights[k]
        ));
        for i in 0..np {
            s.push_str(&format!(
                ",{},{}",
                r.markov_okid[i][k], r.markov_model[i][k]
            ));
        }
        s.push('\n');
    }
    write(dir, "impulse_response.csv", s)?;
    let mut s = String::from(
        "probe,impulse_error,fit_error,prediction_error,fir_prediction_error,noise_floor,coherent_share\n",
    );
    for i in 0..np {
        s.push_str(&format!(
            "{i},{},{},{},{},{},{}\n",
            r.impulse_error[i],
            r.fit_error[i],
            r.prediction_error[i],
            r.fir_prediction_error[i],
            r.noise_floor[i],
            r.coherent_share[i]
        ));
    }
    let mut o = String::from("order,prediction_error_total,fit_error_total,spectral_radius\n");
    for p in &r.order_sweep {
        o.push_str(&format!(
            "{},{},{},{}\n",
            p.order, p.prediction_error_total, p.fit_error_total, p.spectral_radius
        ));
    }
    write(dir, "order_sweep.csv", o)?;
    write(dir, "errors.csv", s)?;
    let mut s = String::from("f_hz");
    for i in 0..np {
        s.push_str(&format!(",mag_{i},phase_rad_{i}"));
    }
    s.push('\n');
    for (k, f) in r.bode.freq_hz.iter().enumerate() {
        s.push_str(&f.to_string());
        for i in 0..np {
            s.push_str(&format!(
                ",{},{}",
                r.bode.magnitude[i][k], r.bode.phase_rad[i][k]
            ));
        }
        s.push('\n');
    }
    write(dir, "bode.csv", s)?;
    let mut s = String::from("f,dc,j_model,j_k_map,j_w_map,dropped_share\n");
    for p in &r.j_model {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            p.f, p.dc, p.j_model, p.j_k_map, p.j_w_map, p.dropped_share
        ));
    }
    write(dir, "j_model.csv", s)?;
    let w = &r.prediction_window;
    let mut s = String::from("t_s,command");
    for i in 0..np {
        s.push_str(&format!(",measured_{i},predicted_{i}"));
    }
    s.push('\n');
    for k in 0..w.command.len() {
        s.push_str(&format!("{},{}", w.t0_s + k as f64 * w.dt, w.command[k]));
        for i in 0..np {
            s.push_str(&format!(",{},{}", w.measured[i][k], w.predicted[i][k]));
        }
        s.push('\n');
    }
    write(dir, "prediction.csv", s)
}

/// Probes drawn in the Bode charts: both edges, the quarters and the centre of the rake.
const BODE_PROBES: [usize; 5] = [0, 5, 10, 15, 20];

fn probe_name(i: usize) -> String {
    match i {
        10 => "probe 10 (centre)".into(),
        _ => format!("probe {i}"),
    }
}

fn curve(label: impl Into<String>, points: impl Iterator<Item = (f64, f64)>) -> Curve {
    Curve {
        label: label.into(),
        points: points.collect(),
    }
}

/// The PNG charts beside the CSV files: Bode magnitude and phase, the Hankel singular values'
/// decay, the held-out reconstruction of one probe, the errors per probe, J_model against the
/// map.
fn write_charts(dir: &Path, r: &SysidReport, probe: usize) -> Result<()> {
    let png = |name: &str, chart: Chart| -> Result<()> {
        chart_png(&dir.join(name), &chart).with_context(|| format!("drawing {name}"))
    };
    let f = &r.bode.freq_hz;
    let flow = format!(
        "U1/U2 {}/{} m/s, x {} mm, R {}, order {}",
        r.flow_condition.u1, r.flow_condition.u2, r.x_mm, r.request.repeats, r.order
    );
    let probes: Vec<usize> = BODE_PROBES
        .into_iter()
        .filter(|&i| i < r.bode.magnitude.len())
        .collect();
    png(
        "bode_magnitude.png",
        Chart {
            caption: format!("Bode magnitude, command to u' ({flow})"),
            x_label: "f (Hz)".into(),
            y_label: "|G| (m/s per unit command)".into(),
            log_x: true,
            log_y: true,
            curves: probes
                .iter()
                .map(|&i| {
                    curve(
                        probe_name(i),
                        f.iter().copied().zip(r.bode.magnitude[i].iter().copied()),
                    )
                })
                .collect(),
            ..Chart::default()
        },
    )?;
    png(
        "bode_phase.png",
        Chart {
            caption: format!("Bode phase, unwrapped ({flow})"),
            x_label: "f (Hz)".into(),
            y_label: "phase (degrees)".into(),
            log_x: true,
            curves: probes
                .iter()
                .map(|&i| {
                    curve(
                        probe_name(i),
                        f.iter()
                            .copied()
                            .zip(r.bode.phase_rad[i].iter().map(|p| p.to_degrees())),
                    )
                })
                .collect(),
            ..Chart::default()
        },
    )?;
    let sv = &r.hankel_singular_values;
    png(
        "hankel_singular_values.png",
        Chart {
            caption: format!("Hankel singular values of ERA ({flow})"),
            x_label: "index k".into(),
            y_label: "sigma_k / sigma_1".into(),
            log_y: true,
            dots: true,
            curves: vec![curve(
                "sigma_k / sigma_1",
                sv.iter()
                    .enumerate()
                    .map(|(k, v)| ((k + 1) as f64, v / sv[0])),
            )],
            marks: vec![(r.order as f64, format!("model order {}", r.order))],
            ..Chart::default()
        },
    )?;
    let w = &r.prediction_window;
    let t = |k: usize| w.t0_s + k as f64 * w.dt;
    png(
        &format!("prediction_probe{probe}.png"),
        Chart {
            caption: format!(
                "Held-out sequence, {}: phase average vs model (error {:.3})",
                probe_name(probe),
                r.prediction_error[probe]
            ),
            x_label: "t (s)".into(),
            y_label: "u' (m/s), phase-averaged".into(),
            curves: vec![
                curve(
                    format!("measured (average of {} runs)", r.holdout_repeats),
                    w.measured[probe]
                        .iter()
                        .enumerate()
                        .map(|(k, v)| (t(k), *v)),
                ),
                curve(
                    format!("model, order {}", r.order),
                    w.predicted[probe]
                        .iter()
                        .enumerate()
                        .map(|(k, v)| (t(k), *v)),
                ),
            ],
            ..Chart::default()
        },
    )?;
    let per_probe =
        |label: &str, v: &[f64]| curve(label, v.iter().enumerate().map(|(i, e)| (i as f64, *e)));
    png(
        "errors.png",
        Chart {
            caption: format!("Error per probe, 1 = the zero model ({flow})"),
            x_label: "probe (0 = low-speed side, 10 = centre)".into(),
            y_label: "|y - y_model| / |y|".into(),
            dots: true,
            curves: vec![
                per_probe("held-out", &r.prediction_error),
                per_probe("identification (fit)", &r.fit_error),
                per_probe(
                    "OKID Markov parameters as FIR, held-out",
                    &r.fir_prediction_error,
                ),
                per_probe("noise floor of the average", &r.noise_floor),
            ],
            ..Chart::default()
        },
    )?;
    let mut dcs: Vec<f64> = r.j_model.iter().map(|p| p.dc).collect();
    dcs.dedup();
    let dc = if dcs.contains(&0.5) {
        0.5
    } else {
        dcs.first().copied().unwrap_or(0.5)
    };
    let at = || r.j_model.iter().filter(move |p| p.dc == dc);
    let map_note = if r.k_u.is_finite() {
        format!(
            "K_u = {:.4} m^2/s^2 over {} map seeds",
            r.k_u, r.request.map_seeds
        )
    } else {
        "no map (--map-seeds 0): nothing to compare".into()
    };
    png(
        "j_model.png",
        Chart {
            caption: format!(
                "J_model vs the simulated open-loop map, dc = {} %",
                dc * 100.0
            ),
            x_label: format!("forcing frequency f (Hz); {map_note}"),
            y_label: "J_K = K / K_u (dimensionless)".into(),
            log_x: true,
            dots: true,
            curves: vec![
                curve("J_model (linear model)", at().map(|p| (p.f, p.j_model))),
                curve("J_K, simulated map", at().map(|p| (p.f, p.j_k_map))),
            ],
            ..Chart::default()
        },
    )?;
    Ok(())
}
