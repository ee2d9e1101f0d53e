//! The figures of one run, as the paper shows them for a law or a forcing: the variance profile
//! `<u'^2>` per probe, the actuation spectrum with its dominant frequency, duty cycle and `C_mu`,
//! the pseudo-visualisation (u' of every probe over a window, probes x samples, with the
//! actuation stripe) and the plenum pressure trace. Records in, figures out: nothing here knows
//! a plant or a law, and none of it is meant for the per-tick path (figures are made once per
//! run, on request).

use serde::{Deserialize, Serialize};

use super::costs::{CostAccumulator, CostError, CostSpec};
use super::stats::{dominant_frequency, duty_cycle, spectrum};

/// Which part of the scoring window a figure shows: `seconds` long, ending `before_end_s`
/// before the end of the window. The default is the paper's: the last second.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FigureWindow {
    pub seconds: f64,
    pub before_end_s: f64,
}

impl Default for FigureWindow {
    fn default() -> Self {
        FigureWindow {
            seconds: 1.0,
            before_end_s: 0.0,
        }
    }
}

impl FigureWindow {
    /// `(first tick, ticks)` of the window within a scoring window of `eval_ticks` ticks of
    /// `dt`, clamped into it (at least one tick when the scoring window has any).
    pub fn ticks(&self, dt: f64, eval_ticks: usize) -> (usize, usize) {
        let n = if self.seconds.is_finite() && self.seconds > 0.0 {
            (self.seconds / dt).round() as usize
        } else {
            eval_ticks
        };
        let n = n.clamp(1, eval_ticks.max(1)).min(eval_ticks);
        let back = if self.before_end_s.is_finite() && self.before_end_s > 0.0 {
            (self.before_end_s / dt).round() as usize
        } else {
            0
        };
        let end = eval_ticks.saturating_sub(back).max(n);
        (end - n, n)
    }
}

/// The actuation spectrum over the scoring window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpectrumFigure {
    pub freq_hz: Vec<f64>,
    pub power: Vec<f64>,
    /// The strongest non-zero bin, refined (NaN serialises as null: a constant actuation).
    pub dominant_hz: Option<f64>,
}

impl SpectrumFigure {
    /// The spectrum of `actuation` sampled every `dt`.
    pub fn of(actuation: &[f64], dt: f64) -> SpectrumFigure {
        let s = spectrum(actuation, dt);
        SpectrumFigure {
            freq_hz: s.freq,
            power: s.power,
            dominant_hz: dominant_frequency(actuation, dt),
        }
    }
}

/// u' of every probe over a window, probe-major (`u[p * n_samples + i]`), and the command over
/// the same ticks: the paper's pseudo-visualisation, shown in grey scale.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PseudoVis {
    pub dt: f64,
    /// Start of the window, seconds after the start of the scoring window.
    pub from_s: f64,
    pub n_probes: usize,
    pub n_samples: usize,
    pub u: Vec<f32>,
    pub actuation: Vec<f32>,
}

/// One signal over a window.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceFigure {
    pub dt: f64,
    pub from_s: f64,
    pub unit: String,
    pub values: Vec<f32>,
}

/// Every figure of one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// `<u'^2>_T` per cost probe (m^2/s^2); empty for a plant without probe costs.
    pub profile: Vec<f64>,
    pub spectrum: SpectrumFigure,
    /// Share of the scoring window the actuator was on.
    pub duty: f64,
    /// Mean momentum coefficient over the scoring window, for plants with jets.
    pub c_mu: Option<f64>,
    pub pseudo: PseudoVis,
    /// Plenum pressure over the window, for plants that have a plenum.
    pub plenum: Option<TraceFigure>,
}

/// A run's record, as the control loop keeps it: the sensor vector after the reset and after
/// every tick (`(ticks + 1) * n_sensors`, tick-major), the command of every tick of the scoring
/// window, and one auxiliary signal over the scoring window.
#[derive(Clone, Copy, Debug)]
pub struct RunRecord<'a> {
    pub spec: CostSpec,
    pub n_sensors: usize,
    pub sensors: &'a [f64],
    /// Indices into the sensor vector of the probes u' is taken of, in probe order.
    pub probes: &'a [usize],
    /// Whether the moving mean starts with the reset values (the loop primes it when the
    /// law's inputs share it), so u' here is the loop's u' bit for bit.
    pub primed: bool,
    pub actuation: &'a [f64],
    pub plenum: Option<(&'a [f64], &'a str)>,
    pub c_mu: Option<f64>,
}

/// u' of the probes over `window` and the variance profile over the whole scoring window, by
/// the same accumulator the loop scores with (so the profile equals the loop's bit for bit).
pub fn fluctuations(
    rec: &RunRecord<'_>,
    window: FigureWindow,
) -> Result<(PseudoVis, Vec<f64>), CostError> {
    let np = rec.probes.len();
    let mut acc = CostAccumulator::new(np, rec.spec)?;
    let settle = rec.spec.settle_ticks();
    let eval = rec.spec.eval_ticks();
    let ticks = (rec.sensors.len() / rec.n_sensors.max(1)).saturating_sub(1);
    let eval_recorded = ticks.saturating_sub(settle).min(eval);
    let (from, n) = window.ticks(rec.spec.dt, eval_recorded);
    let mut u = vec![0.0f32; np * n];
    let mut row = vec![0.0; np];
    let pick = |t: usize, row: &mut [f64]| {
        let s = &rec.sensors[t * rec.n_sensors..(t + 1) * rec.n_sensors];
        for (r, &i) in row.iter_mut().zip(rec.probes) {
            *r = s.get(i).copied().unwrap_or(f64::NAN);
        }
    };
    if rec.primed {
        pick(0, &mut row);
        acc.prime(&row);
    }
    for k in 0..ticks {
        pick(k + 1, &mut row);
        let up = acc.feed(&row);
        if k >= settle + from && k < settle + from + n {
            let i = k - settle - from;
            for (p, &v) in up.iter().enumerate() {
                u[p * n + i] = v as f32;
            }
        }
    }
    let actuation = rec
        .actuation
        .get(from..from + n)
        .map_or_else(Vec::new, |a| a.iter().map(|&v| v as f32).collect());
    let profile = acc.costs().profile;
    Ok((
        PseudoVis {
            dt: rec.spec.dt,
            from_s: from as f64 * rec.spec.dt,
            n_probes: np,
            n_samples: n,
            u,
            actuation,
        },
        profile,
    ))
}

/// Every figure of a run.
pub fn figures(rec: &RunRecord<'_>, window: FigureWindow) -> Result<Figures, CostError> {
    let (pseudo, profile) = fluctuations(rec, window)?;
    let (from, n) = (
        (pseudo.from_s / rec.spec.dt).round() as usize,
        pseudo.n_samples,
    );
    let plenum = rec.plenum.map(|(values, unit)| TraceFigure {
        dt: rec.spec.dt,
        from_s: pseudo.from_s,
        unit: unit.to_string(),
        values: values
            .get(from..from + n)
            .map_or_else(Vec::new, |v| v.iter().map(|&x| x as f32).collect()),
    });
    Ok(Figures {
        profile,
        spectrum: SpectrumFigure::of(rec.actuation, rec.spec.dt),
        duty: duty_cycle(rec.actuation),
        c_mu: rec.c_mu.filter(|c| c.is_finite()),
        pseudo,
        plenum,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> CostSpec {
        CostSpec {
            dt: 1e-3,
            tau: 0.04,
            settle: 0.1,
            t_eval: 0.4,
        }
    }

    #[test]
    fn the_window_is_the_end_of_the_scoring_window_by_default() {
        let w = FigureWindow::default();
        assert_eq!(w.ticks(1e-3, 10_000), (9_000, 1_000));
        // Shorter scoring windows are shown whole.
        assert_eq!(w.ticks(1e-3, 400), (0, 400));
        let w = FigureWindow {
            seconds: 0.5,
            before_end_s: 2.0,
        };
        assert_eq!(w.ticks(1e-3, 10_000), (7_500, 500));
        // A window reaching before the start is moved into the scoring window.
        assert_eq!(w.ticks(1e-3, 1_000), (0, 500));
    }

    /// Two probes carrying a sine of known amplitude over a constant: u' is the sine (once the
    /// moving mean of two whole periods has filled), the profile its variance, and the window's samples are the
    /// window's ticks.
    #[test]
    fn fluctuations_follow_the_loop_and_the_window() {
        let spec = spec();
        let ticks = spec.total_ticks();
        let mut sensors = vec![0.0; (ticks + 1) * 3];
        for t in 0..=ticks {
            let s = (2.0 * std::f64::consts::PI * 50.0 * t as f64 * 1e-3).sin();
            sensors[t * 3] = 7.0; // not a probe
            sensors[t * 3 + 1] = 5.0 + s;
            sensors[t * 3 + 2] = 5.0 + 0.5 * s;
        }
        let actuation: Vec<f64> = (0..spec.eval_ticks())
            .map(|k| if (k / 10) % 2 == 0 { 1.0 } else { 0.0 })
            .collect();
        let plenum = vec![15.0; spec.eval_ticks()];
        let rec = RunRecord {
            spec,
            n_sensors: 3,
            sensors: &sensors,
            probes: &[1, 2],
            primed: false,
            actuation: &actuation,
            plenum: Some((&plenum, "mbar")),
            c_mu: Some(0.1),
        };
        let f = figures(
            &rec,
            FigureWindow {
                seconds: 0.1,
                before_end_s: 0.0,
            },
        )
        .unwrap();
        assert_eq!((f.pseudo.n_probes, f.pseudo.n_samples), (2, 100));
        assert!((f.pseudo.from_s - 0.3).abs() < 1e-12);
        // Amplitude 1 and 0.5 sines: variances 1/2 and 1/8 over whole periods.
        assert!((f.profile[0] - 0.5).abs() < 0.01, "{:?}", f.profile);
        assert!((f.profile[1] - 0.125).abs() < 0.005, "{:?}", f.profile);
        let max0 = f.pseudo.u[..100].iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!((max0 - 1.0).abs() < 0.02, "{max0}");
        // The profile is the streaming accumulator's, as the loop computes it.
        let mut acc = CostAccumulator::new(2, spec).unwrap();
        for t in 1..=ticks {
            acc.feed(&sensors[t * 3 + 1..t * 3 + 3]);
        }
        assert_eq!(acc.costs().profile, f.profile);
        assert_eq!(f.pseudo.actuation.len(), 100);
        assert_eq!(f.plenum.as_ref().map(|p| p.values.len()), Some(100));
        // A 50 Hz square wave (10 ticks on, 10 off) at 1 kHz.
        let d = f.spectrum.dominant_hz.unwrap();
        assert!((d - 50.0).abs() < 1.0, "{d}");
        assert_eq!(f.duty, 0.5);
    }
}
