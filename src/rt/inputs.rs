//! The law's input vector, built each tick from raw sensor values: `S` = u' of the plant's feedback
//! sensors (raw value minus the causal moving mean over `tau`, the same [`MovingMean`] the costs
//! use; or the raw values, for plants whose laws read states), `H` = `sin(2 pi f_k t)`, `B` = the
//! previous actuation command actually sent, `F` = a first-order low-pass of the `S` signals.
//! Preallocated at construction; `build` never allocates. It must never look ahead in time:
//! every input at tick `k` uses samples up to tick `k` only.

use serde::{Deserialize, Serialize};

use crate::analysis::MovingMean;
use crate::analysis::costs::PAPER_TAU;
use crate::law::InputLayout;

use super::RtError;

/// Which inputs a law sees besides the feedback sensors, and how they are computed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputConfig {
    /// Moving-mean window for `u'` (s); the paper's 2 s.
    #[serde(default = "default_tau")]
    pub tau: f64,
    /// `S` = the raw sensor values instead of u' (the verification plants' laws read states).
    #[serde(default)]
    pub raw_sensors: bool,
    /// Frequencies (Hz) of the harmonic inputs `H0..`.
    #[serde(default)]
    pub harmonics_hz: Vec<f64>,
    /// Whether the previous actuation commands are inputs `B0..`.
    #[serde(default)]
    pub last_actuation: bool,
    /// Cut-off (Hz) of the low-pass filtered sensors `F0..`, if they are inputs.
    #[serde(default)]
    pub filtered_cutoff_hz: Option<f64>,
}

fn default_tau() -> f64 {
    PAPER_TAU
}

impl Default for InputConfig {
    /// The paper's setting: only the sensors' u', with a 2 s moving mean.
    fn default() -> Self {
        InputConfig {
            tau: default_tau(),
            raw_sensors: false,
            harmonics_hz: Vec::new(),
            last_actuation: false,
            filtered_cutoff_hz: None,
        }
    }
}

impl InputConfig {
    /// The input layout a law must be built for, given the plant's feedback sensors and actuators.
    pub fn layout(&self, n_feedback: usize, n_actuators: usize) -> InputLayout {
        InputLayout {
            sensors: n_feedback,
            harmonics: self.harmonics_hz.len(),
            last_actuation: if self.last_actuation { n_actuators } else { 0 },
            filtered: if self.filtered_cutoff_hz.is_some() {
                n_feedback
            } else {
                0
            },
        }
    }

    /// Check the values against the control period `dt`.
    pub fn validate(&self, dt: f64) -> Result<(), RtError> {
        if !(self.tau.is_finite() && self.tau >= dt) {
            return Err(RtError::config("inputs.tau", self.tau, "finite and >= dt"));
        }
        let nyquist = 0.5 / dt;
        for &f in &self.harmonics_hz {
            if !(f.is_finite() && f >= 0.0 && f <= nyquist) {
                return Err(RtError::config(
                    "inputs.harmonics_hz",
                    f,
                    "finite, in [0, 1/(2 dt)] Hz",
                ));
            }
        }
        if let Some(fc) = self.filtered_cutoff_hz
            && !(fc.is_finite() && fc > 0.0 && fc <= nyquist)
        {
            return Err(RtError::config(
                "inputs.filtered_cutoff_hz",
                fc,
                "finite, in (0, 1/(2 dt)] Hz",
            ));
        }
        Ok(())
    }
}

/// Builds the input vector each tick; all state preallocated.
#[derive(Clone, Debug)]
pub struct InputBuilder {
    layout: InputLayout,
    dt: f64,
    raw_sensors: bool,
    mean: MovingMean,
    window: usize,
    /// Raw feedback values of this tick (gathered from the sensor vector).
    raw: Vec<f64>,
    /// `2 pi f_k`.
    omega: Vec<f64>,
    /// Low-pass gain per tick, `1 - exp(-2 pi fc dt)` (exact for a first-order filter, held input).
    alpha: f64,
    filt: Vec<f64>,
}

impl InputBuilder {
    pub fn new(
        cfg: &InputConfig,
        n_feedback: usize,
        n_actuators: usize,
        dt: f64,
    ) -> Result<InputBuilder, RtError> {
        cfg.validate(dt)?;
        let window = ((cfg.tau / dt).round() as usize).max(1);
        Ok(InputBuilder {
            layout: cfg.layout(n_feedback, n_actuators),
            dt,
            raw_sensors: cfg.raw_sensors,
            mean: MovingMean::new(n_feedback, window),
            window,
            raw: vec![0.0; n_feedback],
            omega: cfg
                .harmonics_hz
                .iter()
                .map(|f| 2.0 * std::f64::consts::PI * f)
                .collect(),
            alpha: cfg
                .filtered_cutoff_hz
                .map(|fc| 1.0 - (-2.0 * std::f64::consts::PI * fc * dt).exp())
                .unwrap_or(0.0),
            filt: vec![0.0; n_feedback],
        })
    }

    pub fn layout(&self) -> &InputLayout {
        &self.layout
    }

    /// Forget the history (a new episode).
    pub fn reset(&mut self) {
        self.mean.clear();
        self.filt.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Write the inputs of tick `tick` into `out` (`out.len() == layout().len()`).
    /// `sensors` is the plant's whole sensor vector, `feedback` the indices the law sees,
    /// `last_command` the actuation sent at the previous tick.
    #[inline]
    pub fn build(
        &mut self,
        tick: u64,
        sensors: &[f64],
        feedback: &[usize],
        last_command: &[f64],
        out: &mut [f64],
    ) {
        self.gather(sensors, feedback);
        let means = if self.raw_sensors {
            None
        } else {
            Some(self.mean.push(&self.raw))
        };
        write_inputs(
            self.layout,
            self.dt,
            &self.omega,
            self.alpha,
            &self.raw,
            means,
            tick,
            &mut self.filt,
            last_command,
            out,
        );
    }

    /// [`InputBuilder::build`] with the moving means of the feedback sensors given (`means[i]`
    /// for `feedback[i]`, this tick's sample included) instead of kept here: for a loop whose
    /// cost accumulator already keeps the same mean over the same samples.
    #[inline]
    pub fn build_with_means(
        &mut self,
        tick: u64,
        sensors: &[f64],
        feedback: &[usize],
        means: &[f64],
        last_command: &[f64],
        out: &mut [f64],
    ) {
        self.gather(sensors, feedback);
        let means = (!self.raw_sensors).then_some(means);
        write_inputs(
            self.layout,
            self.dt,
            &self.omega,
            self.alpha,
            &self.raw,
            means,
            tick,
            &mut self.filt,
            last_command,
            out,
        );
    }

    #[inline]
    fn gather(&mut self, sensors: &[f64], feedback: &[usize]) {
        for (r, &i) in self.raw.iter_mut().zip(feedback) {
            *r = sensors[i];
        }
    }

    /// Whether `S` are the raw sensor values (no moving mean needed).
    pub fn raw_sensors(&self) -> bool {
        self.raw_sensors
    }

    /// Moving-mean window in ticks.
    pub fn window_ticks(&self) -> usize {
        self.window
    }
}

/// The input vector from the gathered raw feedback values and, for u', their moving means.
#[allow(clippy::too_many_arguments)]
#[inline]
fn write_inputs(
    layout: InputLayout,
    dt: f64,
    omega: &[f64],
    alpha: f64,
    raw: &[f64],
    means: Option<&[f64]>,
    tick: u64,
    filt: &mut [f64],
    last_command: &[f64],
    out: &mut [f64],
) {
    let n = raw.len();
    let (s, rest) = out.split_at_mut(n);
    match means {
        None => s.copy_from_slice(raw),
        Some(means) => {
            for ((o, &r), &m) in s.iter_mut().zip(raw).zip(means) {
                *o = r - m;
            }
        }
    }
    let (h, rest) = rest.split_at_mut(layout.harmonics);
    // t from the tick count, not a running sum, so phase never drifts
    let t = tick as f64 * dt;
    for (o, &w) in h.iter_mut().zip(omega) {
        *o = (w * t).sin();
    }
    let (b, f) = rest.split_at_mut(layout.last_actuation);
    b.copy_from_slice(&last_command[..b.len()]);
    if !f.is_empty() {
        for ((o, y), &x) in f.iter_mut().zip(filt.iter_mut()).zip(&*s) {
            *y += alpha * (x - *y);
            *o = *y;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn raw_sensors_pass_through() {
        let cfg = InputConfig {
            raw_sensors: true,
            ..Default::default()
        };
        let mut b = InputBuilder::new(&cfg, 2, 1, 1e-3).unwrap();
        let mut out = [0.0; 2];
        b.build(0, &[1.0, 2.0, 3.0], &[2, 0], &[0.0], &mut out);
        assert_eq!(out, [3.0, 1.0]);
    }

    #[test]
    fn layout_follows_the_config() {
        let cfg = InputConfig {
            harmonics_hz: vec![10.0, 20.0],
            last_actuation: true,
            filtered_cutoff_hz: Some(5.0),
            ..Default::default()
        };
        let l = cfg.layout(7, 1);
        assert_eq!(
            (l.sensors, l.harmonics, l.last_actuation, l.filtered),
            (7, 2, 1, 7)
        );
        assert_eq!(InputConfig::default().layout(7, 1), InputLayout::sensors(7));
    }

    #[test]
    fn bad_config_names_the_field() {
        let cfg = InputConfig {
            harmonics_hz: vec![600.0],
            ..Default::default()
        };
        let e = cfg.validate(1e-3).unwrap_err().to_string();
        assert!(e.contains("harmonics_hz"), "{e}");
        let cfg = InputConfig {
            tau: f64::NAN,
            ..Default::default()
        };
        assert!(cfg.validate(1e-3).unwrap_err().to_string().contains("tau"));
    }

    #[test]
    fn builds_s_h_b_f_in_order() {
        let cfg = InputConfig {
            tau: 0.002, // two samples
            raw_sensors: false,
            harmonics_hz: vec![250.0],
            last_actuation: true,
            filtered_cutoff_hz: Some(100.0),
        };
        let mut b = InputBuilder::new(&cfg, 2, 1, 1e-3).unwrap();
        let mut out = vec![0.0; b.layout().len()];
        assert_eq!(out.len(), 6);
        // sensor vector of 3, feedback = [2, 0]
        b.build(0, &[1.0, 9.0, 3.0], &[2, 0], &[0.0], &mut out);
        // first sample: mean equals the sample, u' = 0
        assert_eq!(&out[..2], &[0.0, 0.0]);
        assert_eq!(out[2], 0.0); // sin(0)
        b.build(1, &[2.0, 9.0, 5.0], &[2, 0], &[1.0], &mut out);
        // mean of (3, 5) = 4 -> u' = 1; mean of (1, 2) = 1.5 -> u' = 0.5
        assert_eq!(&out[..2], &[1.0, 0.5]);
        assert!((out[2] - (2.0 * std::f64::consts::PI * 250.0 * 1e-3).sin()).abs() < 1e-15);
        assert_eq!(out[3], 1.0);
        let alpha = 1.0 - (-2.0 * std::f64::consts::PI * 100.0 * 1e-3f64).exp();
        assert!((out[4] - alpha * 1.0).abs() < 1e-15);
        assert!((out[5] - alpha * 0.5).abs() < 1e-15);
        b.build(2, &[2.0, 9.0, 5.0], &[2, 0], &[0.0], &mut out);
        // window of two: mean of (5, 5) = 5 -> u' = 0
        assert_eq!(out[0], 0.0);
        b.reset();
        b.build(0, &[7.0, 0.0, 7.0], &[2, 0], &[0.0], &mut out);
        assert_eq!(&out[..2], &[0.0, 0.0]);
        assert_eq!(out[4], 0.0);
    }
}
