//! `mlc calibrate`: rerun the search that produced the shipped mixing-layer constants (LS,
//! x = 200 mm) and print the report against the calibration table (docs/plant.md §3).

use anyhow::Result;
use clap::Args;
use mlc::sim::calibrate::{
    CALIBRATION_SEEDS, CalibrationReport, SHIPPED_SEARCH, TE_BAND, TE_CONTRAST, evaluate,
    near_band, search,
};
use mlc::sim::mixing_layer::MlConstants;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Iterations of the search (default: the shipped run's).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Seed of the search's own random stream (default: the shipped run's).
    #[arg(long)]
    pub search_seed: Option<u64>,
    /// Plant noise seeds the search scores (the mean map over them; the rows over every
    /// point are also read on each one's map), comma-separated (default: the shipped run's, 1-6).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Only score the shipped constants (no search).
    #[arg(long)]
    pub check: bool,
    /// Print the report and constants as JSON.
    #[arg(long)]
    pub json: bool,
    /// Start the search from (or, with --check, score) the constants in this JSON file
    /// (`MlConstants` fields) instead of the shipped starting point: exploratory searches.
    #[arg(long, value_name = "FILE")]
    pub start: Option<std::path::PathBuf>,
    /// Write the best constants as JSON to this file after every accepted step.
    #[arg(long, value_name = "FILE")]
    pub save: Option<std::path::PathBuf>,
}

pub fn load_constants(path: &std::path::Path) -> Result<MlConstants> {
    use anyhow::Context;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read constants file {}", path.display()))?;
    MlConstants::from_json_str(&text)
        .with_context(|| format!("{}: not a set of mixing-layer constants", path.display()))
}

/// Print `r` as a table against the calibration targets (`mlc calibrate` and `mlc map` at LS, 200 mm).
pub fn print_report(r: &CalibrationReport) {
    let ok = |b: bool| if b { "ok" } else { "MISSED" };
    println!("{:<44} {:>20}   {:<22}", "quantity", "model", "target");
    let (lo, hi) = TE_BAND;
    let contrast_label = format!("  its contrast ({lo:.0}-{hi:.0} Hz / elsewhere)");
    let contrast_target = format!(">= {TE_CONTRAST} (1 dB; ours)");
    // A per-seed row shows its range over the seeds' maps and how many meet the target (a NaN,
    // a map that blew up, does not). With one seed its map is the mean map: no per-seed rows.
    let several = r.jw_min_each.len() > 1;
    let each = |label, v: &[f64], target, good: fn(f64) -> bool| {
        let smallest = v.iter().copied().fold(f64::INFINITY, f64::min);
        let largest = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let met = v.iter().filter(|&&x| good(x)).count();
        several.then(|| {
            (
                label,
                format!("{smallest:.3}-{largest:.3}, {met} of {}", v.len()),
                target,
                met == v.len(),
            )
        })
    };
    let mut rows: Vec<(&str, String, &str, bool)> = vec![
        (
            "unforced spectrum peak at x = 30 mm (Hz)",
            format!("{:.1}", r.te_peak_hz),
            "~90",
            (lo..=hi).contains(&r.te_peak_hz),
        ),
        (
            &contrast_label,
            format!("{:.2}", r.te_contrast),
            &contrast_target,
            r.te_contrast >= TE_CONTRAST,
        ),
        (
            "unforced u' rms at the centre (m/s)",
            format!("{:.3}", r.centre_rms),
            "0.5-0.7",
            (0.5..=0.7).contains(&r.centre_rms),
        ),
        (
            "J_W max",
            format!("{:.3}", r.jw_max),
            "2.1-2.3",
            (2.1..=2.3).contains(&r.jw_max),
        ),
        (
            "  at f (Hz), dc",
            format!("{:.1}, {:.0}%", r.jw_max_f, r.jw_max_dc * 100.0),
            "19-23 Hz, 50 %",
            near_band(r.jw_max_f, 19.0, 23.0) && r.jw_max_dc == 0.5,
        ),
        (
            "J_K max",
            format!("{:.3}", r.jk_max),
            "2.2-2.45",
            (2.2..=2.45).contains(&r.jk_max),
        ),
        (
            "  at f (Hz), dc",
            format!("{:.1}, {:.0}%", r.jk_max_f, r.jk_max_dc * 100.0),
            "10-14 Hz, 70 %",
            near_band(r.jk_max_f, 10.0, 14.0) && r.jk_max_dc == 0.7,
        ),
        (
            "max J_K for f > 75 Hz",
            format!("{:.3}", r.jk_above_75_max),
            "< 1",
            r.jk_above_75_max < 1.0,
        ),
    ];
    rows.extend(each(
        "  on each seed's map",
        &r.jk_above_75_max_each,
        "< 1",
        |k| k < 1.0,
    ));
    rows.extend([
        (
            "min J_K for f > 75 Hz",
            format!("{:.3}", r.jk_above_75_min),
            "~0.7",
            (0.6..=0.8).contains(&r.jk_above_75_min),
        ),
        (
            "min J_K (whole map)",
            format!("{:.3}", r.jk_min),
            ">= 0.6 (no deeper minimum)",
            r.jk_min >= 0.6,
        ),
        ("min J_W", format!("{:.3}", r.jw_min), "> 1", r.jw_min > 1.0),
    ]);
    rows.extend(each("  on each seed's map", &r.jw_min_each, "> 1", |w| {
        w > 1.0
    }));
    rows.push((
        "C_mu at dc 50 %, f <= 50 Hz",
        format!("{:.3}", r.c_mu_50),
        "~0.25",
        (0.22..=0.28).contains(&r.c_mu_50),
    ));
    for (q, v, t, good) in rows {
        println!("{q:<44} {v:>20}   {t:<22} {}", ok(good));
    }
    if several {
        println!(
            "(on the mean map of the seeds; \"each seed's map\": the range over the seeds' own \
             maps, and how many meet the target)"
        );
    }
    println!("loss {:.4}", r.loss);
}

/// `mlc calibrate --json` after a search.
#[derive(serde::Serialize)]
struct SearchJson<'a> {
    report: &'a CalibrationReport,
    constants: &'a MlConstants,
    /// Accepted steps of the search.
    accepted: usize,
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    let start = match &a.start {
        Some(p) => Some(load_constants(p)?),
        None => None,
    };
    let seeds = a.seeds.clone().unwrap_or(CALIBRATION_SEEDS.to_vec());
    if seeds.is_empty() {
        anyhow::bail!("--seeds: give at least one plant seed");
    }
    if a.check {
        let (r, _) = evaluate(start.unwrap_or_default(), &seeds)?;
        if a.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            print_report(&r);
        }
        return Ok(());
    }
    let iterations = a.iterations.unwrap_or(SHIPPED_SEARCH.iterations);
    let search_seed = a.search_seed.unwrap_or(SHIPPED_SEARCH.search_seed);
    let bar = indicatif::ProgressBar::new(iterations as u64);
    let save = a.save.clone();
    let (r, c, steps) = search(
        start.unwrap_or_else(MlConstants::initial_guess),
        iterations,
        search_seed,
        &seeds,
        &mut |_, _, best| {
            bar.inc(1);
            bar.set_message(format!("loss {best:.3}"));
        },
        &mut |c| {
            if let Some(p) = &save {
                // Best effort: a failed write must not stop a long search.
                if let Ok(text) = serde_json::to_string_pretty(c) {
                    let _ = std::fs::write(p, text);
                }
            }
        },
    )?;
    bar.finish_and_clear();
    if a.json {
        let out = SearchJson {
            report: &r,
            constants: &c,
            accepted: steps.len(),
        };
        println!("{}", super::to_json(&out)?);
        return Ok(());
    }
    println!(
        "calibration search: {iterations} iterations, search seed {search_seed}, plant seeds {:?} (mean map), {} accepted steps",
        seeds,
        steps.len()
    );
    print_report(&r);
    println!("constants: {}", serde_json::to_string_pretty(&c)?);
    println!(
        "shipped constants equal these: {}",
        c == MlConstants::default()
    );
    Ok(())
}
