//! `mlc map`: the open-loop map of the simulated mixing layer  as a table, JSON or CSV.

use anyhow::{Context, Result};
use clap::Args;
use mlc::analysis::CostSpec;
use mlc::sim::calibrate::{CalibrationReport, evaluate};
use mlc::sim::mixing_layer::{Flow, MlConfig, MlConstants};
use mlc::sim::openloop::{MAP_DUTY, MapPoint, map_frequencies, mean_open_loop_map};
use serde::Serialize;

#[derive(Args, Debug)]
pub struct MapArgs {
    /// Flow condition: ls (low speed), hs (high speed) or a custom U1,U2,THETA_MM (m/s, m/s,
    /// trailing-edge boundary layer in mm; e.g. 6,1.5,0.8).
    #[arg(long, default_value = "ls")]
    pub flow: String,
    /// Rake station downstream of the trailing edge, in mm (> 0).
    #[arg(long, default_value_t = 200.0, allow_hyphen_values = true)]
    pub x: f64,
    /// Noise seed (the same for every point and the unforced reference).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Average the maps of this many noise seeds (seed, seed + 1, ...), point by point: the
    /// mean map the calibration scores (`--seeds 6` with seed 1 = `mlc calibrate --check`).
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// High-gain PI and 25 mbar set point instead of the nominal 15 mbar.
    #[arg(long)]
    pub high_gain: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also write every point as CSV (f,dc,j_k,j_w,c_mu).
    #[arg(long)]
    pub csv: Option<std::path::PathBuf>,
    /// Model constants from this JSON file (as `mlc calibrate --save` writes) instead of the
    /// shipped calibration.
    #[arg(long, value_name = "FILE")]
    pub constants: Option<std::path::PathBuf>,
}

/// `mlc map --json`.
#[derive(Serialize)]
struct MapJson<'a> {
    /// The `--flow` text, lower case.
    flow: String,
    /// What it resolved to.
    flow_condition: Flow,
    x_mm: f64,
    seed: u64,
    seeds: u64,
    k_u: f64,
    w_u: f64,
    points: &'a [MapPoint],
    best_k: MapPoint,
    best_w: MapPoint,
    min_k: MapPoint,
    /// At the calibration's condition only.
    #[serde(skip_serializing_if = "Option::is_none")]
    calibration_table: Option<&'a CalibrationReport>,
}

pub fn run(a: MapArgs) -> Result<()> {
    let flow = Flow::from_spec(&a.flow)?;
    if !(a.x.is_finite() && a.x > 0.0) {
        anyhow::bail!(
            "--x = {} mm is out of range: the station must be > 0 mm downstream",
            a.x
        );
    }
    let mut cfg = MlConfig::new(flow, a.x / 1000.0);
    if a.high_gain {
        cfg = cfg.high_gain();
    }
    cfg.validate()?;
    let constants = match &a.constants {
        Some(p) => super::calibrate::load_constants(p)?,
        None => MlConstants::default(),
    };
    if !(1..=100).contains(&a.seeds) || a.seed.checked_add(a.seeds).is_none() {
        anyhow::bail!(
            "--seeds = {} is out of range: 1 to 100 noise seeds, from --seed on",
            a.seeds
        );
    }
    let seeds: Vec<u64> = (a.seed..a.seed + a.seeds).collect();
    // At the calibration's condition the map is scored against the calibration table, as `mlc
    // calibrate --check` scores it: the same maps, plus the unforced centre rms and the
    // trailing-edge spectrum.
    let (map, table) = if cfg == MlConfig::ls200() {
        let (report, map) = evaluate(constants, &seeds)?;
        (map, Some(report))
    } else {
        let map = mean_open_loop_map(
            cfg,
            constants,
            &seeds,
            &map_frequencies(),
            &MAP_DUTY,
            CostSpec::default(),
        )?;
        (map, None)
    };
    if let Some(path) = &a.csv {
        let mut s = String::from("f,dc,j_k,j_w,c_mu\n");
        for p in &map.points {
            s.push_str(&format!(
                "{},{},{},{},{}\n",
                p.f, p.dc, p.j_k, p.j_w, p.c_mu
            ));
        }
        std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))?;
    }
    if a.json {
        let v = MapJson {
            flow: a.flow.to_ascii_lowercase(),
            flow_condition: flow,
            x_mm: a.x,
            seed: a.seed,
            seeds: a.seeds,
            k_u: map.k_u,
            w_u: map.w_u,
            points: &map.points,
            best_k: map.best_k,
            best_w: map.best_w,
            min_k: map.min_k,
            calibration_table: table.as_ref(),
        };
        println!("{}", super::to_json(&v)?);
        return Ok(());
    }
    println!(
        "open-loop map: flow {} (U1 {} m/s, U2 {} m/s, {} boundary layer theta {} mm), x = {} mm, {}; unforced K_u = {:.4} m^2/s^2, W_u = {:.3}",
        a.flow,
        flow.u1,
        flow.u2,
        if flow.turbulent_bl {
            "turbulent"
        } else {
            "laminar"
        },
        flow.theta_bl * 1e3,
        a.x,
        if a.seeds == 1 {
            format!("seed {}", a.seed)
        } else {
            format!("mean of seeds {}-{}", a.seed, a.seed + a.seeds - 1)
        },
        map.k_u,
        map.w_u
    );
    print!("{:>8} ", "f [Hz]");
    for dc in MAP_DUTY {
        print!("| dc {:>2.0}%: J_K   J_W   C_mu ", dc * 100.0);
    }
    println!();
    // The points run frequency-fastest per duty cycle (the map's own grid, which at LS, 200 mm
    // is the calibration's).
    let nf = map.points.len() / MAP_DUTY.len();
    for i in 0..nf {
        print!("{:>8.2} ", map.points[i].f);
        for d in 0..MAP_DUTY.len() {
            let p = &map.points[d * nf + i];
            print!("|        {:5.2} {:5.2} {:5.3} ", p.j_k, p.j_w, p.c_mu);
        }
        println!();
    }
    for (name, p) in [
        ("max J_K", map.best_k),
        ("max J_W", map.best_w),
        ("min J_K", map.min_k),
    ] {
        println!(
            "{name}: f = {:.2} Hz, dc = {:.0} %: J_K = {:.3}, J_W = {:.3}, C_mu = {:.3}",
            p.f,
            p.dc * 100.0,
            p.j_k,
            p.j_w,
            p.c_mu
        );
    }
    let p = map.min_w();
    println!(
        "min J_W: f = {:.2} Hz, dc = {:.0} %: J_W = {:.3} ({} of {} points below 1)",
        p.f,
        p.dc * 100.0,
        p.j_w,
        map.points.iter().filter(|q| q.j_w < 1.0).count(),
        map.points.len()
    );
    if let Some(report) = &table {
        println!();
        println!("the calibration table of docs/plant.md (LS, x = 200 mm) on this map:");
        super::calibrate::print_report(report);
    }
    if a.seeds == 1 && table.is_some() {
        println!(
            "one noise seed: a single map scatters by the evaluation-to-evaluation spread \
             (docs/plant.md, section 3.3); --seeds 6 prints the mean map the calibration scores"
        );
    }
    Ok(())
}
