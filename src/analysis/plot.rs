//! A run's figures as files a person opens: each figure as CSV (for their own plots) and as PNG
//! (plotters), the pseudo-visualisation in the paper's grey scale (u' in [-1.5, 1.5] m/s, black
//! to white) with the actuation stripe on top, and a general line chart ([`Chart`]: labelled
//! axes, log scales, several curves) for the other commands' figures. Figures in, files out; it
//! never runs anything.

use std::io::Write;
use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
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

/// One curve of a [`Chart`].
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// A line chart: axis labels (with their units), log axes, curves in a fixed colour order, and
/// vertical marks (e.g. the chosen model order).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Chart {
    pub caption: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    /// Draw every point as a dot too (few points).
    pub dots: bool,
    pub curves: Vec<Curve>,
    /// `(x, label)` of dashed vertical lines.
    pub marks: Vec<(f64, String)>,
}

const FONT: &str = "sans-serif";

/// Curve colours in order (distinct in print and for the common colour blindnesses).
const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
];

/// A tick label that stays short on a log axis (0.001, 1e-5) and on a linear one.
fn tick(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// The range of the finite values (positive ones on a log axis), padded on a linear axis.
fn span(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    match (lo < hi, log) {
        (true, true) => (lo / 1.1, hi * 1.1),
        (true, false) => {
            let pad = 0.05 * (hi - lo);
            (lo - pad, hi + pad)
        }
        (false, true) if lo == hi => (lo / 2.0, lo * 2.0),
        (false, true) => (1e-12, 1.0),
        (false, false) if lo == hi => (lo - 1.0, lo + 1.0),
        (false, false) => (0.0, 1.0),
    }
}

fn draw_chart<X, Y>(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    chart: &Chart,
    curves: &[Vec<(f64, f64)>],
    x: X,
    y: Y,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let s = |e: &dyn std::fmt::Display| e.to_string();
    let mut c = ChartBuilder::on(root)
        .caption(&chart.caption, (FONT, 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(78)
        .build_cartesian_2d(x, y)
        .map_err(|e| s(&e))?;
    // Text of 12 px or less loses glyphs that reach below the baseline (J of DejaVu Sans) in
    // plotters' rasteriser here: every text is 14 px or more.
    c.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .axis_desc_style((FONT, 15))
        .label_style((FONT, 14))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(|e| s(&e))?;
    let (y0, y1) = (c.y_range().start, c.y_range().end);
    for (x, label) in &chart.marks {
        c.draw_series(DashedLineSeries::new(
            [(*x, y0), (*x, y1)],
            6,
            4,
            RGBColor(120, 120, 120).stroke_width(1),
        ))
        .map_err(|e| s(&e))?
        .label(label.as_str())
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RGBColor(120, 120, 120)));
    }
    for (k, (curve, points)) in chart.curves.iter().zip(curves).enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let style = colour.stroke_width(2);
        c.draw_series(LineSeries::new(points.iter().copied(), style))
            .map_err(|e| s(&e))?
            .label(curve.label.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
        if chart.dots {
            c.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| s(&e))?;
        }
    }
    if chart.curves.iter().any(|c| !c.label.is_empty()) || !chart.marks.is_empty() {
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT, 14))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| s(&e))?;
    }
    Ok(())
}

/// Draw `chart` into a 1000 x 560 PNG. Non-finite points (and non-positive ones on a log axis)
/// are left out; a chart without data is drawn with empty axes.
pub fn chart_png(path: &Path, chart: &Chart) -> Result<(), PlotError> {
    let e = draw(path);
    let keep = |&(x, y): &(f64, f64)| {
        x.is_finite() && y.is_finite() && (!chart.log_x || x > 0.0) && (!chart.log_y || y > 0.0)
    };
    let curves: Vec<Vec<(f64, f64)>> = chart
        .curves
        .iter()
        .map(|c| c.points.iter().copied().filter(keep).collect())
        .collect();
    let all = || curves.iter().flatten();
    let (x0, x1) = span(all().map(|p| p.0), chart.log_x);
    let (y0, mut y1) = span(all().map(|p| p.1), chart.log_y);
    // Room above the data for the legend (upper right), so it never hides a curve.
    let entries = chart.curves.iter().filter(|c| !c.label.is_empty()).count() + chart.marks.len();
    if entries > 0 {
        let share = ((entries * 22 + 16) as f64 / 440.0).min(0.5);
        y1 = if chart.log_y {
            (y1.ln() + (y1.ln() - y0.ln()) * share / (1.0 - share)).exp()
        } else {
            y1 + (y1 - y0) * share / (1.0 - share)
        };
    }
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(x.to_string()))?;
    match (chart.log_x, chart.log_y) {
        (false, false) => draw_chart(&root, chart, &curves, x0..x1, y0..y1),
        (true, false) => draw_chart(&root, chart, &curves, (x0..x1).log_scale(), y0..y1),
        (false, true) => draw_chart(&root, chart, &curves, x0..x1, (y0..y1).log_scale()),
        (true, true) => draw_chart(
            &root,
            chart,
            &curves,
            (x0..x1).log_scale(),
            (y0..y1).log_scale(),
        ),
    }
    .map_err(&e)?;
    root.present().map_err(|x| e(x.to_string()))
}

/// Write a CSV file: a header line and one line per row.
pub fn csv_file(
    path: &Path,
    header: &str,
    rows: impl Iterator<Item = String>,
) -> Result<(), PlotError> {
    write_csv(path, header, rows)
}

/// A line chart of `(x, y)` points.
fn line_png(
    path: &Path,
    caption: &str,
    (x_label, y_label): (&str, &str),
    points: &[(f64, f64)],
    log_y: bool,
) -> Result<(), PlotError> {
    chart_png(
        path,
        &Chart {
            caption: caption.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            log_y,
            dots: !log_y,
            curves: vec![Curve {
                label: String::new(),
                points: points.to_vec(),
            }],
            ..Chart::default()
        },
    )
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
