//! System identification of the simulated mixing layer, as in the paper's appendix: the jets
//! are switched on and off by a pseudo-random sequence with Poisson hold times, the same
//! sequence is run `R` times with different noise seeds and the probes' u' averaged over the
//! repeats (phase averaging keeps what is locked to the actuation and averages the rest of the
//! turbulence away), coarsened to 4 ms, and OKID + ERA ([`crate::analysis::sysid`]) fit a linear
//! state-space model. The model is then judged on a second, held-out sequence, its Bode diagram
//! taken, and the J_K it predicts for periodic forcing set beside the simulated open-loop map.
//!
//! Deterministic for a request (seeds derived from `seed`, repeats summed in fixed chunks so
//! rayon's scheduling cannot change a bit), parallel over repeats, silent (progress goes to the
//! caller's callback). Simulated plants only; never the store, GP or anything that knows HTTP.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::analysis::costs::{PAPER_SETTLE, PAPER_TAU};
use crate::analysis::sysid::{
    self as id, EraOptions, OkidOptions, SysidError as NumericsError, Taper,
};
use crate::analysis::{CostSpec, MovingMean};
use crate::gp::random::{Purpose, derive_seed};
use crate::plant::Plant;
use crate::sim::mixing_layer::{Flow, MixingLayer, MlConfig, MlConstants, NP, SUBSTEPS};
use crate::sim::openloop::{MAP_DUTY, OpenLoopMap, map_frequencies, open_loop_map};

use super::config::CampaignConfig;

/// Seed tag of system identification (see `run::TAG_REFERENCE`, `open_loop_reference::TAG_MAP`).
const TAG_SYSID: u64 = u64::MAX - 5;
/// Sub-tags: the actuation sequence, the noise seed of a repeat.
const SUB_SEQUENCE: u64 = 1;
const SUB_NOISE: u64 = 2;
/// Sequence 0 identifies, sequence 1 is held out to judge the model.
const IDENTIFY: u64 = 0;
const HOLDOUT: u64 = 1;
/// Repeats per deterministic partial sum (fixed, so the sums do not depend on the thread count).
const CHUNK: usize = 8;
/// The plant's control period (s).
const PLANT_DT: f64 = 1e-3;

/// Why an identification could not be run.
#[derive(Debug, Error)]
pub enum SysidRunError {
    #[error("{field} = {value} is out of range: {allowed}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
    #[error("plant: {0}")]
    Plant(crate::campaign::PlantError),
    #[error("identification: {0}")]
    Numerics(#[from] NumericsError),
    #[error("stopped")]
    Stopped,
}

fn range(
    field: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), SysidRunError> {
    if ok {
        Ok(())
    } else {
        Err(SysidRunError::OutOfRange {
            field,
            value,
            allowed,
        })
    }
}

/// What to identify and how. Every field has the paper's (or our documented) default, so a
/// partial JSON object deserialises.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SysidRequest {
    /// The simulated mixing layer (flow condition, station, PI setting, plenum set point).
    pub plant: MlConfig,
    /// ERA model order r.
    pub order: usize,
    /// Repeats of the identification sequence that are phase-averaged (R).
    pub repeats: usize,
    /// Repeats of the held-out sequence (`None`: as many as `repeats`).
    pub holdout_repeats: Option<usize>,
    /// Length of one run after the settle time (s).
    pub t_run: f64,
    /// Time before recording starts (s): the moving mean of u' fills and the model's initial
    /// transient dies out. Must be a multiple of `dt`.
    pub settle: f64,
    /// Moving-mean window of u' (s), as in the costs.
    pub tau: f64,
    /// Poisson parameter of the hold times: a hold lasts `k * mean_hold / lambda`, `k ~
    /// Poisson(lambda)` redrawn when 0.
    pub lambda: f64,
    /// Mean hold time (s) of the Poisson draw before zero-truncation.
    pub mean_hold: f64,
    /// Sample period of the identification (s): block means of the 1 kHz record.
    pub dt: f64,
    pub okid: OkidOptions,
    pub taper: Taper,
    /// Hankel block rows and columns (`None`: half the Markov parameters each).
    pub era_rows: Option<usize>,
    pub era_cols: Option<usize>,
    /// Seed of the sequences and of every repeat's noise.
    pub seed: u64,
    /// Noise seeds of the open-loop map beside J_model (`seed .. seed + map_seeds`, as `mlc
    /// map --seed --seeds`), averaged point by point; 0 skips the map.
    pub map_seeds: u64,
    /// Points of the Bode diagram (log-spaced from 0.5 Hz to 0.98 of Nyquist).
    pub bode_points: usize,
    /// Seconds at the end of the held-out sequence kept in the report for figures.
    pub window: f64,
}

impl Default for SysidRequest {
    fn default() -> Self {
        SysidRequest {
            plant: MlConfig::ls200(),
            order: 15,
            repeats: 300,
            holdout_repeats: None,
            t_run: 30.0,
            settle: PAPER_SETTLE,
            tau: PAPER_TAU,
            lambda: 4.0,
            mean_hold: 0.1,
            dt: 4e-3,
            okid: OkidOptions::default(),
            taper: Taper::default(),
            era_rows: None,
            era_cols: None,
            seed: 1,
            map_seeds: 3,
            bode_points: 120,
            window: 2.0,
        }
    }
}

impl SysidRequest {
    /// The defaults on `plant`.
    pub fn new(plant: MlConfig) -> Self {
        SysidRequest {
            plant,
            ..Self::default()
        }
    }

    /// The defaults on the (first) mixing layer of a campaign's config, with its seed.
    /// `NotSimulated` for any other plant (a rig's runs cannot be repeated 300 times alike).
    pub fn from_campaign(cfg: &CampaignConfig) -> Result<Self, super::CampaignError> {
        if cfg.plant != super::config::PlantKind::MixingLayer {
            return Err(super::CampaignError::NotSimulated(
                "system identification needs the simulated mixing layer",
            ));
        }
        Ok(SysidRequest {
            plant: super::plants::ml_config(cfg, 0)?,
            seed: cfg.seed,
            ..Self::default()
        })
    }

    /// Samples of 1 ms per identification sample.
    fn factor(&self) -> usize {
        (self.dt / PLANT_DT).round() as usize
    }

    pub fn validate(&self) -> Result<(), SysidRunError> {
        self.plant
            .validate()
            .map_err(|e| SysidRunError::Plant(e.into()))?;
        range(
            "order",
            self.order as f64,
            (1..=200).contains(&self.order),
            "1 <= order <= 200",
        )?;
        range(
            "repeats",
            self.repeats as f64,
            (2..=100_000).contains(&self.repeats),
            "2 <= repeats <= 100000",
        )?;
        if let Some(h) = self.holdout_repeats {
            range(
                "holdout_repeats",
                h as f64,
                (2..=100_000).contains(&h),
                "2 <= holdout_repeats <= 100000",
            )?;
        }
        range(
            "t_run",
            self.t_run,
            self.t_run.is_finite() && self.t_run >= 1.0 && self.t_run <= 600.0,
            "1 <= t_run <= 600 s",
        )?;
        range(
            "tau",
            self.tau,
            self.tau.is_finite() && self.tau > 0.0 && self.tau <= 60.0,
            "0 < tau <= 60 s",
        )?;
        range(
            "lambda",
            self.lambda,
            self.lambda.is_finite() && self.lambda > 0.0 && self.lambda <= 100.0,
            "0 < lambda <= 100",
        )?;
        range(
            "mean_hold",
            self.mean_hold,
            self.mean_hold.is_finite() && self.mean_hold > 0.0 && self.mean_hold <= 10.0,
            "0 < mean_hold <= 10 s",
        )?;
        let f = self.dt / PLANT_DT;
        range(
            "dt",
            self.dt,
            self.dt.is_finite()
                && (f - f.round()).abs() < 1e-9
                && (1.0..=100.0).contains(&f.round()),
            "a multiple of the plant's 1 ms, 1 to 100 ms",
        )?;
        let s = self.settle / self.dt;
        range(
            "settle",
            self.settle,
            self.settle.is_finite()
                && self.settle >= 0.0
                && self.settle <= 60.0
                && (s - s.round()).abs() < 1e-9,
            "0 <= settle <= 60 s, a multiple of dt",
        )?;
        let quantum = self.mean_hold / self.lambda / PLANT_DT;
        range(
            "mean_hold / lambda",
            self.mean_hold / self.lambda,
            quantum >= 1.0 - 1e-9,
            ">= the plant's 1 ms (the hold quantum)",
        )?;
        self.taper.validate()?;
        range(
            "bode_points",
            self.bode_points as f64,
            (2..=10_000).contains(&self.bode_points),
            "2 <= bode_points <= 10000",
        )?;
        range(
            "map_seeds",
            self.map_seeds as f64,
            self.map_seeds <= 100 && self.seed.checked_add(self.map_seeds).is_some(),
            "0 <= map_seeds <= 100",
        )?;
        range(
            "window",
            self.window,
            self.window.is_finite() && self.window > 0.0 && self.window <= self.t_run,
            "0 < window <= t_run",
        )?;
        // What OKID and ERA would refuse only after every run was simulated.
        let m = self.okid.markov;
        range(
            "markov",
            m as f64,
            (3..=2000).contains(&m),
            "3 <= markov <= 2000",
        )?;
        let samples = (self.t_run / self.dt).round() as usize;
        let l = self.okid.observer_order;
        // OKID's least squares wants twice as many rows (samples - l) as unknowns (1 + l (1 + NP)).
        range(
            "observer_order",
            l as f64,
            (1..=200).contains(&l) && samples >= l + 2 * (1 + l * (1 + NP)),
            "1 <= observer_order <= 200 and t_run / dt >= 2 + 45 observer_order (OKID needs \
             twice as many samples as unknowns)",
        )?;
        let rows = self.era_rows.unwrap_or((m - 1) / 2);
        let cols = self.era_cols.unwrap_or((m - 1).saturating_sub(rows));
        range(
            "era_rows + era_cols",
            (rows + cols) as f64,
            rows >= 1 && cols >= 1 && rows + cols < m,
            "era_rows, era_cols >= 1 and era_rows + era_cols <= markov - 1",
        )?;
        range(
            "order",
            self.order as f64,
            self.order <= cols.min(rows * NP),
            "order <= the Hankel matrix's columns, (markov - 1) - (markov - 1) / 2 by default",
        )?;
        Ok(())
    }
}

/// The pseudo-random on/off sequence of the paper's appendix, one command per 1 ms tick: holds
/// of `k * q` with `q = mean_hold / lambda` and `k ~ Poisson(lambda)` redrawn when 0 (a hold
/// of zero length is no hold), so the mean hold is `mean_hold / (1 - exp(-lambda))` (0.1019 s
/// for the paper's lambda = 4, 0.1 s); the first state is a fair coin.
pub fn poisson_sequence(ticks: usize, lambda: f64, mean_hold: f64, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let quantum = ((mean_hold / lambda / PLANT_DT).round() as usize).max(1);
    let limit = (-lambda).exp();
    // Knuth's product of uniforms: exact for the small lambda of a hold-time draw.
    let poisson = |rng: &mut ChaCha8Rng| loop {
        let (mut k, mut prod) = (0usize, rng.random::<f64>());
        while prod > limit {
            k += 1;
            prod *= rng.random::<f64>();
        }
        if k > 0 {
            return k;
        }
    };
    let mut on = rng.random::<bool>();
    let mut out = Vec::with_capacity(ticks);
    while out.len() < ticks {
        let hold = poisson(&mut rng) * quantum;
        let v = if on { 1.0 } else { 0.0 };
        out.extend(std::iter::repeat_n(v, hold.min(ticks - out.len())));
        on = !on;
    }
    out
}

/// One run of `seq` with noise `seed`: u' of every probe after the settle, coarsened
/// (sample-major, `n x NP`), and the sum of the uncoarsened u'^2 per probe.
fn one_run(
    template: &MixingLayer,
    seq: &[f64],
    seed: u64,
    settle_ticks: usize,
    factor: usize,
    window: usize,
) -> (Vec<f64>, [f64; NP]) {
    let mut plant = template.clone();
    let mut s = [0.0; NP];
    plant.reset(seed, &mut s).ok();
    let mut mm = MovingMean::new(NP, window);
    let n = (seq.len() - settle_ticks) / factor;
    let mut out = vec![0.0; n * NP];
    let mut sq = [0.0; NP];
    let inv = 1.0 / factor as f64;
    for (tick, &b) in seq.iter().enumerate().take(settle_ticks + n * factor) {
        plant.step_fractions(&[b; SUBSTEPS], &mut s);
        let mean = mm.push(&s);
        if tick >= settle_ticks {
            let k = (tick - settle_ticks) / factor;
            let o = &mut out[k * NP..(k + 1) * NP];
            for i in 0..NP {
                let up = s[i] - mean[i];
                o[i] += up * inv;
                sq[i] += up * up;
            }
        }
    }
    (out, sq)
}

/// The phase average of `repeats` runs of one sequence: the mean, the half-difference of the
/// means of the even and odd repeats (what is left of the noise), and the mean single-run
/// variance of u' per probe.
struct Averaged {
    mean: Vec<f64>,
    /// Rms of the noise left in `mean`, per probe (from the even/odd split).
    noise_rms: Vec<f64>,
    /// `<u'^2>` of a single run per probe (1 kHz, the costs' definition).
    single_var: Vec<f64>,
}

#[allow(clippy::too_many_arguments)]
fn phase_average(
    template: &MixingLayer,
    req: &SysidRequest,
    which: u64,
    seq: &[f64],
    repeats: usize,
    done: &AtomicUsize,
    total: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
    stop: &AtomicBool,
) -> Result<Averaged, SysidRunError> {
    let settle_ticks = (req.settle / PLANT_DT).round() as usize;
    let factor = req.factor();
    let window = CostSpec {
        dt: PLANT_DT,
        tau: req.tau,
        settle: req.settle,
        t_eval: req.t_run,
    }
    .window_ticks();
    let n = (seq.len() - settle_ticks) / factor;
    // Per chunk: the sums of the even and the odd repeats, and the sum of u'^2 per probe.
    type Sums = (Vec<f64>, Vec<f64>, [f64; NP]);
    let chunks: Vec<Option<Sums>> = (0..repeats.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut even = vec![0.0; n * NP];
            let mut odd = vec![0.0; n * NP];
            let mut sq = [0.0; NP];
            for r in c * CHUNK..((c + 1) * CHUNK).min(repeats) {
                if stop.load(Ordering::Relaxed) {
                    return None;
                }
                let seed = derive_seed(
                    req.seed,
                    Purpose::Evaluation,
                    &[TAG_SYSID, SUB_NOISE, which, r as u64],
                );
                let (y, s2) = one_run(template, seq, seed, settle_ticks, factor, window);
                let acc = if r % 2 == 0 { &mut even } else { &mut odd };
                acc.iter_mut().zip(&y).for_each(|(a, v)| *a += v);
                sq.iter_mut().zip(&s2).for_each(|(a, v)| *a += v);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
            }
            Some((even, odd, sq))
        })
        .collect();
    let mut even = vec![0.0; n * NP];
    let mut odd = vec![0.0; n * NP];
    let mut sq = [0.0; NP];
    for c in chunks {
        let (e, o, s) = c.ok_or(SysidRunError::Stopped)?;
        even.iter_mut().zip(&e).for_each(|(a, v)| *a += v);
        odd.iter_mut().zip(&o).for_each(|(a, v)| *a += v);
        sq.iter_mut().zip(&s).for_each(|(a, v)| *a += v);
    }
    let (ne, no) = (repeats.div_ceil(2) as f64, (repeats / 2) as f64);
    let r = repeats as f64;
    let mean: Vec<f64> = even.iter().zip(&odd).map(|(e, o)| (e + o) / r).collect();
    // var(mean_even - mean_odd) = sigma^2 (1/ne + 1/no); var(mean) = sigma^2 / r.
    let scale = (ne * no).sqrt() / r;
    let mut noise = [0.0; NP];
    for (k, (e, o)) in even.iter().zip(&odd).enumerate() {
        let d = e / ne - o / no;
        noise[k % NP] += d * d;
    }
    let noise_rms = noise
        .iter()
        .map(|v| (v / n as f64).sqrt() * scale)
        .collect();
    let single_var = sq.iter().map(|v| v / (r * (n * factor) as f64)).collect();
    Ok(Averaged {
        mean,
        noise_rms,
        single_var,
    })
}

/// A pole of the identified model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pole {
    pub re: f64,
    pub im: f64,
    /// `|z|`.
    pub modulus: f64,
    /// `arg z / (2 pi dt)` (Hz).
    pub f_hz: f64,
    /// `ln |z| / dt` (1/s): the continuous-time growth rate (negative: decays).
    pub sigma_per_s: f64,
}

/// The identified model, matrices row by row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelMatrices {
    pub dt: f64,
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
    pub c: Vec<Vec<f64>>,
    pub d: Vec<Vec<f64>>,
}

fn rows(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    m.row_iter().map(|r| r.iter().copied().collect()).collect()
}

/// J_model beside the map at one (f, dc).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct JModelPoint {
    pub f: f64,
    pub dc: f64,
    /// `(K_u + K_model) / K_u` (see [`crate::analysis::sysid::j_model`]).
    pub j_model: f64,
    /// Share of the square wave's variance in harmonics at or above Nyquist (not in K_model).
    pub dropped_share: f64,
    /// The simulated open-loop map's J_K and J_W (mean over the map's seeds); NaN (null) when
    /// the map was skipped.
    pub j_k_map: f64,
    pub j_w_map: f64,
}

/// The last seconds of the held-out sequence: the coarsened command, the measured phase
/// average and the model's prediction, per probe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PredictionWindow {
    pub t0_s: f64,
    pub dt: f64,
    pub command: Vec<f64>,
    /// `[probe][sample]`.
    pub measured: Vec<Vec<f64>>,
    pub predicted: Vec<Vec<f64>>,
}

/// One order of the ERA order sweep.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrderPoint {
    pub order: usize,
    pub prediction_error_total: f64,
    pub fit_error_total: f64,
    pub spectral_radius: f64,
}

/// Orders of the sweep (those the Hankel matrix allows, plus the chosen one).
const SWEEP: [usize; 9] = [2, 5, 10, 15, 20, 30, 40, 60, 80];

/// Wall time of each stage (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    pub simulate_s: f64,
    pub fit_s: f64,
    pub map_s: f64,
    pub total_s: f64,
}

/// Everything an identification measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SysidReport {
    pub request: SysidRequest,
    pub flow_condition: Flow,
    pub x_mm: f64,
    pub holdout_repeats: usize,
    /// Identification samples per run (after the settle).
    pub samples: usize,
    /// Share of time on of the identification and held-out sequences (recorded part).
    pub duty: [f64; 2],
    /// Mean hold time of the identification sequence (s).
    pub mean_hold_s: f64,
    /// Operating point subtracted from the command (the identification sequence's mean).
    pub u0: f64,
    /// Every singular value of ERA's Hankel matrix, descending.
    pub hankel_singular_values: Vec<f64>,
    pub hankel_rows: usize,
    pub hankel_cols: usize,
    pub order: usize,
    pub model: ModelMatrices,
    pub poles: Vec<Pole>,
    pub spectral_radius: f64,
    /// OKID's regressor: unknowns per output and numerical rank.
    pub okid_unknowns: usize,
    pub okid_rank: usize,
    /// OKID's Markov parameters (untapered) per probe, `Y_0 .. Y_{m-1}` at `k dt`.
    pub markov_okid: Vec<Vec<f64>>,
    /// The taper's weights.
    pub taper_weights: Vec<f64>,
    /// The model's Markov parameters per probe.
    pub markov_model: Vec<Vec<f64>>,
    /// `|Y_model - Y_okid,tapered| / |Y_okid,tapered|` per probe (the ERA truncation).
    pub impulse_error: Vec<f64>,
    /// Normalised rms error of the model's simulation of the identification sequence per probe.
    pub fit_error: Vec<f64>,
    /// The same on the held-out sequence (1 = no better than predicting zero).
    pub prediction_error: Vec<f64>,
    /// Held-out error over all probes together (energy-weighted).
    pub prediction_error_total: f64,
    /// The held-out error of OKID's own Markov parameters used as an FIR filter (before the
    /// taper and ERA): what the linear fit can do at all, whatever the order. Per probe.
    pub fir_prediction_error: Vec<f64>,
    pub fir_prediction_error_total: f64,
    /// The held-out error over all probes of ERA models of other orders on the same Markov
    /// parameters (the order chosen included): what the Hankel singular values' decay means
    /// for prediction.
    pub order_sweep: Vec<OrderPoint>,
    /// The error a perfect model would show on the held-out average: the rms of the noise left
    /// after phase averaging over the rms of the average, per probe.
    pub noise_floor: Vec<f64>,
    /// Phase-locked share of a single run's u' energy per probe, `(var(avg) - noise^2) / <u'^2>`
    /// on the held-out sequence: how much of the flow a linear input-output model can see.
    pub coherent_share: Vec<f64>,
    pub bode: id::Bode,
    /// The map's unforced K (mean over its seeds) that J_model is normalised by; NaN (null)
    /// when the map was skipped.
    pub k_u: f64,
    pub j_model: Vec<JModelPoint>,
    pub prediction_window: PredictionWindow,
    pub timing: Timing,
}

/// Run the identification (blocking; CPU-bound on the current rayon pool). `progress(done,
/// total)` is called from worker threads after every repeat and map seed.
pub fn run_sysid(
    req: &SysidRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SysidReport, SysidRunError> {
    run_sysid_until(req, progress, &AtomicBool::new(false))
}

/// [`run_sysid`] that gives up with [`SysidRunError::Stopped`] soon after `stop` is set.
pub fn run_sysid_until(
    req: &SysidRequest,
    progress: &(dyn Fn(usize, usize) + Sync),
    stop: &AtomicBool,
) -> Result<SysidReport, SysidRunError> {
    req.validate()?;
    let t0 = Instant::now();
    let holdout_repeats = req.holdout_repeats.unwrap_or(req.repeats);
    let total = req.repeats + holdout_repeats + req.map_seeds as usize;
    let done = AtomicUsize::new(0);
    let template = MixingLayer::new(req.plant).map_err(|e| SysidRunError::Plant(e.into()))?;
    let factor = req.factor();
    let settle_ticks = (req.settle / PLANT_DT).round() as usize;
    let n = ((req.t_run / req.dt).round() as usize).max(1);
    let ticks = settle_ticks + n * factor;
    let seqs: Vec<Vec<f64>> = [IDENTIFY, HOLDOUT]
        .iter()
        .map(|&w| {
            poisson_sequence(
                ticks,
                req.lambda,
                req.mean_hold,
                derive_seed(req.seed, Purpose::Evaluation, &[TAG_SYSID, SUB_SEQUENCE, w]),
            )
        })
        .collect();
    let id_avg = phase_average(
        &template,
        req,
        IDENTIFY,
        &seqs[0],
        req.repeats,
        &done,
        total,
        progress,
        stop,
    )?;
    let ho_avg = phase_average(
        &template,
        req,
        HOLDOUT,
        &seqs[1],
        holdout_repeats,
        &done,
        total,
        progress,
        stop,
    )?;
    let simulate_s = t0.elapsed().as_secs_f64();

    // The command, coarsened like the probes, about the identification sequence's mean.
    let coarse: Vec<Vec<f64>> = seqs
        .iter()
        .map(|s| id::coarsen(s, 1, factor))
        .collect::<Result<_, _>>()?;
    let s0 = settle_ticks / factor;
    let u0 = coarse[0][s0..].iter().sum::<f64>() / n as f64;
    let centred: Vec<Vec<f64>> = coarse
        .iter()
        .map(|c| c.iter().map(|v| v - u0).collect())
        .collect();
    let t_fit = Instant::now();
    let okid = id::okid(&centred[0][s0..], &id_avg.mean, 1, NP, &req.okid)?;
    let tapered = req.taper.apply(&okid.markov);
    let era = id::era(
        &tapered,
        req.dt,
        &EraOptions {
            order: req.order,
            rows: req.era_rows,
            cols: req.era_cols,
        },
    )?;
    let model = &era.model;
    let m = tapered.len();
    let markov_model = model.markov(m);
    let per_probe =
        |mk: &id::Markov| -> Vec<Vec<f64>> { (0..NP).map(|i| mk.response(i, 0)).collect() };
    let tap_rows = per_probe(&tapered);
    let model_rows = per_probe(&markov_model);
    let impulse_error = tap_rows
        .iter()
        .zip(&model_rows)
        .map(|(a, b)| id::nrmse(a, b, 1).map(|v| v[0]))
        .collect::<Result<Vec<_>, _>>()?;
    // Simulate from the reset (the settle included: the model's start-up transient dies out
    // there) and score the recorded part.
    let predict = |c: &[f64]| -> Result<Vec<f64>, NumericsError> {
        let y = model.simulate(c)?;
        Ok(y[s0 * NP..].to_vec())
    };
    let y_fit = predict(&centred[0])?;
    let y_ho = predict(&centred[1])?;
    let fit_error = id::nrmse(&id_avg.mean, &y_fit, NP)?;
    let prediction_error = id::nrmse(&ho_avg.mean, &y_ho, NP)?;
    let prediction_error_total = id::nrmse_total(&ho_avg.mean, &y_ho);
    let fir_ho = id::fir_response(&okid.markov, &centred[1])?;
    let fir_prediction_error = id::nrmse(&ho_avg.mean, &fir_ho[s0 * NP..], NP)?;
    let fir_prediction_error_total = id::nrmse_total(&ho_avg.mean, &fir_ho[s0 * NP..]);
    let max_order = (era.rows * NP).min(era.cols);
    let mut orders: Vec<usize> = SWEEP
        .iter()
        .copied()
        .chain([req.order])
        .filter(|&o| o <= max_order)
        .collect();
    orders.sort_unstable();
    orders.dedup();
    let order_sweep = orders
        .iter()
        .map(|&order| {
            let e = id::era(
                &tapered,
                req.dt,
                &EraOptions {
                    order,
                    rows: req.era_rows,
                    cols: req.era_cols,
                },
            )?;
            let sim = |c: &[f64]| e.model.simulate(c).map(|y| y[s0 * NP..].to_vec());
            Ok(OrderPoint {
                order,
                prediction_error_total: id::nrmse_total(&ho_avg.mean, &sim(&centred[1])?),
                fit_error_total: id::nrmse_total(&id_avg.mean, &sim(&centred[0])?),
                spectral_radius: e.model.spectral_radius(),
            })
        })
        .collect::<Result<Vec<_>, NumericsError>>()?;
    let rms_of = |y: &[f64]| -> Vec<f64> {
        let mut s = [0.0; NP];
        for (k, v) in y.iter().enumerate() {
            s[k % NP] += v * v;
        }
        s.iter().map(|v| (v / n as f64).sqrt()).collect()
    };
    let ho_rms = rms_of(&ho_avg.mean);
    let noise_floor = ho_avg
        .noise_rms
        .iter()
        .zip(&ho_rms)
        .map(|(e, r)| e / r)
        .collect();
    let coherent_share = (0..NP)
        .map(|i| (ho_rms[i].powi(2) - ho_avg.noise_rms[i].powi(2)) / ho_avg.single_var[i])
        .collect();
    let nyq = model.nyquist();
    let (f_lo, f_hi) = (0.5f64, 0.98 * nyq);
    let freqs: Vec<f64> = (0..req.bode_points)
        .map(|k| f_lo * (f_hi / f_lo).powf(k as f64 / (req.bode_points - 1) as f64))
        .collect();
    let bode = id::bode(model, &freqs, 0)?;
    let fit_s = t_fit.elapsed().as_secs_f64();

    // The open-loop map below Nyquist, by the sim's own map code, one noise seed at a time.
    let t_map = Instant::now();
    let map_freqs: Vec<f64> = map_frequencies().into_iter().filter(|&f| f < nyq).collect();
    let mut maps: Vec<OpenLoopMap> = Vec::new();
    for s in req.seed..req.seed + req.map_seeds {
        if stop.load(Ordering::Relaxed) {
            return Err(SysidRunError::Stopped);
        }
        let map = open_loop_map(
            req.plant,
            MlConstants::default(),
            s,
            &map_freqs,
            &MAP_DUTY,
            CostSpec::default(),
        )
        .map_err(|e| SysidRunError::Plant(e.into()))?;
        maps.push(map);
        progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
    }
    let mean_map = OpenLoopMap::mean(&maps);
    let k_u = mean_map.as_ref().map_or(f64::NAN, |m| m.k_u);
    let mut j_model = Vec::new();
    for &dc in &MAP_DUTY {
        for &f in &map_freqs {
            let (k, dropped_share) = id::square_wave_energy(model, f, dc, 0)?;
            let at = mean_map
                .as_ref()
                .and_then(|m| m.points.iter().find(|p| p.f == f && p.dc == dc));
            j_model.push(JModelPoint {
                f,
                dc,
                j_model: (k_u + k) / k_u,
                dropped_share,
                j_k_map: at.map_or(f64::NAN, |p| p.j_k),
                j_w_map: at.map_or(f64::NAN, |p| p.j_w),
            });
        }
    }
    let map_s = t_map.elapsed().as_secs_f64();

    let wn = ((req.window / req.dt).round() as usize).clamp(1, n);
    let from = n - wn;
    let column = |y: &[f64], i: usize| -> Vec<f64> { (from..n).map(|k| y[k * NP + i]).collect() };
    let prediction_window = PredictionWindow {
        t0_s: req.settle + from as f64 * req.dt,
        dt: req.dt,
        command: coarse[1][s0 + from..s0 + n].to_vec(),
        measured: (0..NP).map(|i| column(&ho_avg.mean, i)).collect(),
        predicted: (0..NP).map(|i| column(&y_ho, i)).collect(),
    };
    let poles = model
        .eigenvalues()
        .iter()
        .map(|z| Pole {
            re: z.re,
            im: z.im,
            modulus: z.norm(),
            f_hz: z.arg() / (2.0 * std::f64::consts::PI * req.dt),
            sigma_per_s: z.norm().ln() / req.dt,
        })
        .collect();
    let duty =
        [0usize, 1].map(|w| seqs[w][settle_ticks..].iter().sum::<f64>() / (n * factor) as f64);
    let switches = seqs[0].windows(2).filter(|w| w[0] != w[1]).count();
    Ok(SysidReport {
        request: req.clone(),
        flow_condition: req.plant.flow,
        x_mm: req.plant.x * 1e3,
        holdout_repeats,
        samples: n,
        duty,
        mean_hold_s: ticks as f64 * PLANT_DT / (switches + 1) as f64,
        u0,
        hankel_singular_values: era.hankel_singular_values.clone(),
        hankel_rows: era.rows,
        hankel_cols: era.cols,
        order: model.order(),
        model: ModelMatrices {
            dt: model.dt,
            a: rows(&model.a),
            b: rows(&model.b),
            c: rows(&model.c),
            d: rows(&model.d),
        },
        spectral_radius: model.spectral_radius(),
        poles,
        okid_unknowns: okid.unknowns,
        okid_rank: okid.rank,
        markov_okid: per_probe(&okid.markov),
        taper_weights: (0..m).map(|k| req.taper.weight(k, m)).collect(),
        markov_model: model_rows,
        impulse_error,
        fit_error,
        prediction_error,
        prediction_error_total,
        fir_prediction_error,
        fir_prediction_error_total,
        order_sweep,
        noise_floor,
        coherent_share,
        bode,
        k_u,
        j_model,
        prediction_window,
        timing: Timing {
            simulate_s,
            fit_s,
            map_s,
            total_s: t0.elapsed().as_secs_f64(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poisson_holds_have_the_documented_mean() {
        let seq = poisson_sequence(600_000, 4.0, 0.1, 7);
        assert_eq!(seq.len(), 600_000);
        let switches = seq.windows(2).filter(|w| w[0] != w[1]).count();
        let mean_hold = seq.len() as f64 * 1e-3 / (switches + 1) as f64;
        // Zero-truncated Poisson(4) x 25 ms: 0.1 / (1 - e^-4) = 0.1019 s; ~6000 holds.
        let want = 0.1 / (1.0 - (-4.0f64).exp());
        assert!((mean_hold - want).abs() < 0.003, "{mean_hold}");
        let duty = seq.iter().sum::<f64>() / seq.len() as f64;
        assert!((duty - 0.5).abs() < 0.03, "{duty}");
        // Every hold is a whole number of 25 ms quanta.
        let mut run = 1;
        for w in seq.windows(2).take(100_000) {
            if w[0] == w[1] {
                run += 1;
            } else {
                assert_eq!(run % 25, 0);
                run = 1;
            }
        }
        assert_eq!(seq, poisson_sequence(600_000, 4.0, 0.1, 7));
    }

    #[test]
    fn a_campaign_config_gives_its_plant_and_seed() {
        let mut cfg = crate::campaign::presets::get("maxw-ls-200").expect("preset");
        cfg.seed = 42;
        let req = SysidRequest::from_campaign(&cfg).expect("mixing layer");
        assert_eq!((req.plant, req.seed), (MlConfig::ls200(), 42));
        cfg.plant = crate::campaign::PlantKind::Gmfm;
        assert!(SysidRequest::from_campaign(&cfg).is_err());
    }

    #[test]
    fn requests_are_range_checked() {
        let ok = SysidRequest::default();
        assert!(ok.validate().is_ok());
        for bad in [
            SysidRequest {
                dt: 4.5e-3,
                ..ok.clone()
            },
            SysidRequest {
                repeats: 1,
                ..ok.clone()
            },
            SysidRequest {
                order: 0,
                ..ok.clone()
            },
            SysidRequest {
                settle: 1.001,
                ..ok.clone()
            },
            SysidRequest {
                lambda: f64::NAN,
                ..ok.clone()
            },
        ] {
            assert!(
                matches!(bad.validate(), Err(SysidRunError::OutOfRange { .. })),
                "{bad:?}"
            );
        }
        let json: SysidRequest =
            serde_json::from_str(r#"{"repeats": 20, "order": 10}"#).expect("partial");
        assert_eq!((json.repeats, json.order, json.t_run), (20, 10, 30.0));
        assert!(serde_json::from_str::<SysidRequest>(r#"{"repeat": 20}"#).is_err());
    }
}
