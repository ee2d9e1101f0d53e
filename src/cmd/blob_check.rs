//! `mlc blob-check`: the fast model's scalings against the 2-D vortex-blob mixing layer
//! (docs/plant.md, section 3.5): the J_W-weighted optimum frequency of dc-50 % forcing at LS
//! 200 mm, LS 500 mm and HS 200 mm in both models, and their ratios against `1/theta` and
//! `Uc/theta`.

use anyhow::Result;
use clap::Args;
use mlc::sim::vortex_blob::{ScalingRatios, ScalingRow, scaling_check};

#[derive(Args, Debug)]
pub struct BlobCheckArgs {
    /// Noise seed of both models.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON (every row with the blob layer's J_K and J_W per frequency, and the ratios).
    #[arg(long)]
    pub json: bool,
}

/// `mlc blob-check --json`.
#[derive(serde::Serialize)]
struct BlobJson<'a> {
    rows: &'a [ScalingRow],
    ratios: &'a ScalingRatios,
}

pub fn run(a: BlobCheckArgs) -> Result<()> {
    let rows = scaling_check(a.seed)?;
    let r = ScalingRatios::of(&rows);
    if a.json {
        println!(
            "{}",
            super::to_json(&BlobJson {
                rows: &rows,
                ratios: &r
            })?
        );
        return Ok(());
    }
    println!(
        "J_W-weighted optimum frequency of dc-50 % forcing (seed {}):",
        a.seed
    );
    println!(
        "{:<6} {:>6} {:>17} {:>17} {:>10} {:>10}",
        "flow", "x (mm)", "theta base (mm)", "theta blob (mm)", "blob (Hz)", "fast (Hz)"
    );
    for row in &rows {
        println!(
            "{:<6} {:>6.0} {:>17.2} {:>17.2} {:>10.1} {:>10.1}",
            row.flow,
            row.x * 1e3,
            row.theta_base * 1e3,
            row.blob.unforced.theta * 1e3,
            row.blob_hz,
            row.fast_hz
        );
    }
    println!(
        "\n{:<20} {:>12} {:>12} {:>8} {:>8}",
        "ratio", "theta base", "theta blob", "blob", "fast"
    );
    for (name, tb, tl, b, f) in [
        (
            "LS 500 / LS 200 mm",
            r.theta_x,
            r.blob_theta_x,
            r.blob_x,
            r.fast_x,
        ),
        (
            "HS / LS at 200 mm",
            r.theta_u,
            r.blob_theta_u,
            r.blob_u,
            r.fast_u,
        ),
    ] {
        println!("{name:<20} {tb:>12.2} {tl:>12.2} {b:>8.2} {f:>8.2}");
    }
    Ok(())
}
