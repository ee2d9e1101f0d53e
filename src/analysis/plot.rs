//! A run's figures as files a person opens: each figure as CSV (for their own plots) and as PNG
//! (plotters), the pseudo-visualisation in the paper's grey scale (u' in [-1.5, 1.5] m/s, black
//! to white) with the actuation stripe on top. Figures in, files out; it never runs anything.

use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use thiserror::Error;

use super::figures::Figures;

/// Why the figures could not be written.
#[derive(Debug, Error)]
pub enum PlotError {
    #[error("writing {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("drawing {path}: {message}")]
    Draw { path: PathBuf, message: String },
}

/// The grey scale range of the pseudo-visualisation (m/s), as in the paper's figures.
pub const PSEUDO_RANGE: f32 = 1.5;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PlotError + '_ {
    move |source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn draw(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    }
}

fn write_csv(
    path: &Path,
    header: &str,
    rows: impl Iterator<Item = String>,
) -> Result<(), PlotError> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io(path))?);
    writeln!(f, "{header}").map_err(io(path))?;
    for r in rows {
        writeln!(f, "{r}").map_err(io(path))?;
    }
    f.flush().map_err(io(path))
}

/// A line chart of `(x, y)` points.
fn line_png(
    path: &Path,
    caption: &str,
    (x_label, y_label): (&str, &str),
    points: &[(f64, f64)],
    log_y: bool,
) -> Result<(), PlotError> {
    let e = draw(path);
    let finite: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!log_y || *y > 0.0))
        .collect();
    let (x0, x1) = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
    let (y0, y1) = finite
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (x0, x1) = if x0 < x1 { (x0, x1) } else { (0.0, 1.0) };
    let (y0, y1) = if y0 < y1 {
        (y0, y1)
    } else if log_y {
        (1e-12, 1.0)
    } else {
        (y0 - 1.0, y0 + 1.0)
    };
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    let mut b = ChartBuilder::on(&root);
    b.caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    if log_y {
        let mut c = b
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|x| e(x.to_string()))?;
        c.configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        c.draw_series(LineSeries::new(finite, &BLACK))
            .map_err(|x| e(x.to_string()))?;
    } else {
        let pad = 0.05 * (y1 - y0);
        let mut c = b
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|x| e(x.to_string()))?;
        c.configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .draw()
            .map_err(|x| e(x.to_string()))?;
        c.draw_series(LineSeries::new(finite.iter().copied(), &BLACK))
            .map_err(|x| e(x.to_string()))?;
        c.draw_series(finite.iter().map(|&p| Circle::new(p, 3, BLACK.filled())))
            .map_err(|x| e(x.to_string()))?;
    }
    root.present().map_err(|x| e(x.to_string()))
}

/// The pseudo-visualisation: probes bottom (0) to top, time to the right, u' in grey, the
/// actuation command as a black (on) / white (off) stripe above.
fn pseudo_png(path: &Path, caption: &str, fig: &Figures) -> Result<(), PlotError> {
    let e = draw(path);
    let p = &fig.pseudo;
    let (np, ns) = (p.n_probes, p.n_samples.max(1));
    let t0 = p.from_s;
    let t1 = p.from_s + ns as f64 * p.dt;
    let root = BitMapBackend::new(path, (1000, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    // Rows 0..np are probes; row np is a gap, rows np+1..np+3 the actuation stripe.
    let rows = np as f64 + 3.0;
    let mut c = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, 0.0..rows)
        .map_err(|x| e(x.to_string()))?;
    c.configure_mesh()
        .disable_mesh()
        .x_desc("t - start of scoring (s)")
        .y_desc("probe")
        .y_labels(np.min(11))
        .draw()
        .map_err(|x| e(x.to_string()))?;
    let grey = |u: f32| {
        let v = ((u.clamp(-PSEUDO_RANGE, PSEUDO_RANGE) + PSEUDO_RANGE) / (2.0 * PSEUDO_RANGE)
            * 255.0)
            .round() as u8;
        RGBColor(v, v, v)
    };
    let dt = p.dt;
    let cells = (0..np).flat_map(|probe| {
        (0..p.n_samples).map(move |i| {
            let t = t0 + i as f64 * dt;
            let u = p.u[probe * p.n_samples + i];
            Rectangle::new(
                [(t, probe as f64), (t + dt, probe as f64 + 1.0)],
                grey(u).filled(),
            )
        })
    });
    c.draw_series(cells).map_err(|x| e(x.to_string()))?;
    let stripe = p.actuation.iter().enumerate().map(|(i, &b)| {
        let t = t0 + i as f64 * dt;
        let color = if b > 0.5 { BLACK } else { WHITE };
        Rectangle::new([(t, np as f64 + 1.0), (t + dt, rows)], color.filled())
    });
    c.draw_series(stripe).map_err(|x| e(x.to_string()))?;
    root.present().map_err(|x| e(x.to_string()))
}

/// Write every figure of `fig` into `dir` (created if missing) as `NAME.csv` and `NAME.png`
/// (profile, spectrum, pseudo, plenum when the plant has one); returns the files written.
pub fn write_figures(fig: &Figures, dir: &Path, title: &str) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut out = Vec::new();
    let mut file = |name: &str| {
        let p = dir.join(name);
        out.push(p.clone());
        p
    };

    let path = file("profile.csv");
    write_csv(
        &path,
        "probe,variance_m2_s2",
        fig.profile
            .iter()
            .enumerate()
            .map(|(i, v)| format!("{i},{v}")),
    )?;
    let points: Vec<(f64, f64)> = fig
        .profile
        .iter()
        .enumerate()
        .map(|(i, &v)| (i as f64, v))
        .collect();
    let path = file("profile.png");
    line_png(
        &path,
        &format!("{title}: variance profile"),
        ("probe", "<u'^2> (m^2/s^2)"),
        &points,
        false,
    )?;

    let path = file("spectrum.csv");
    write_csv(
        &path,
        "frequency_hz,power",
        fig.spectrum
            .freq_hz
            .iter()
            .zip(&fig.spectrum.power)
            .map(|(f, p)| format!("{f},{p}")),
    )?;
    let points: Vec<(f64, f64)> = fig
        .spectrum
        .freq_hz
        .iter()
        .zip(&fig.spectrum.power)
        .skip(1)
        .map(|(&f, &p)| (f, p))
        .collect();
    let dominant = fig
        .spectrum
        .dominant_hz
        .map_or("none".to_string(), |f| format!("{f:.2} Hz"));
    let path = file("spectrum.png");
    line_png(
        &path,
        &format!("{title}: actuation spectrum (dominant {dominant})"),
        ("f (Hz)", "power"),
        &points,
        true,
    )?;

    let p = &fig.pseudo;
    let path = file("pseudo.csv");
    write_csv(
        &path,
        &format!(
            "t_s,b,{}",
            (0..p.n_probes)
                .map(|i| format!("u{i}"))
                .collect::<Vec<_>>()
                .join(",")
        ),
        (0..p.n_samples).map(|i| {
            let mut row = format!(
                "{},{}",
                p.from_s + i as f64 * p.dt,
                p.actuation.get(i).copied().unwrap_or(f32::NAN)
            );
            for probe in 0..p.n_probes {
                row.push_str(&format!(",{}", p.u[probe * p.n_samples + i]));
            }
            row
        }),
    )?;
    let path = file("pseudo.png");
    pseudo_png(
        &path,
        &format!("{title}: u' of every probe, grey [-1.5, 1.5] m/s; actuation on top"),
        fig,
    )?;

    if let Some(pl) = &fig.plenum {
        let path = file("plenum.csv");
        write_csv(
            &path,
            &format!("t_s,pressure_{}", pl.unit),
            pl.values
                .iter()
                .enumerate()
                .map(|(i, v)| format!("{},{v}", pl.from_s + i as f64 * pl.dt)),
        )?;
        let points: Vec<(f64, f64)> = pl
            .values
            .iter()
            .enumerate()
            .map(|(i, &v)| (pl.from_s + i as f64 * pl.dt, f64::from(v)))
            .collect();
        let path = file("plenum.png");
        line_png(
            &path,
            &format!("{title}: plenum pressure"),
            ("t - start of scoring (s)", &format!("p ({})", pl.unit)),
            &points,
            false,
        )?;
    }
    Ok(out)
}
