//! Can feedback do on the simulated mixing layer what it does in the real one? Three diagnostics,
//! each a number a person can read, run through the campaign's own loop (the same worker, the
//! same 1 kHz Heaviside, the same costs as an evaluation):
//!
//! - **phase coherence**: periodic forcing at (f, dc); the coherence of each feedback sensor's u'
//!   with the actuation at f, and the delay its phase implies, next to the convection time
//!   x / U_c. A real shear layer carries the locked structures' phase downstream, so a sensor
//!   sees them, delayed;
//! - **the loop's natural oscillation**: the relay laws `b = H(S_k)` and `b = H(-S_k)` of each
//!   feedback sensor: the frequency and duty cycle at which each closes on itself, its J, and the
//!   J of periodic forcing at that frequency and duty cycle (the map's value there);
//! - **the actuator**: bursts of the forcing switched on and off at 0.2-2 Hz against continuous
//!   forcing at the same mean on-time (so about the same C_mu), with the nominal and the
//!   high-gain PI plenum, and the plenum pressure at the start of the bursts and on average while
//!   on;
//! - **the physics check** (optional, [`BlobCheck`]): jittered periods in the band model and in
//!   the vortex-blob layer, and relays on the blob layer's rake, which say whether the band
//!   model's preference for a clean period is physical (docs/plant.md section 3.6).
//!
//! Nothing here writes the store.

use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;

use crate::analysis::coherence::{Coherence, coherence_at};
use crate::analysis::{j_k, j_w, switch_rate};
use crate::gp::Expr;
use crate::jit::Compiler;
use crate::law::Law;
use crate::sim::mixing_layer::FEEDBACK;

use super::config::{CampaignConfig, PiGain, PlantKind};
use super::evaluate::{ConstantLaw, Outcome, PeriodicLaw, UnforcedCosts, Worker};
use super::plants;
use super::{CampaignError, PlantError};

/// Shortest Welch segment of the coherence estimate (s).
const COHERENCE_SEGMENT_S: f64 = 1.0;
/// Share of the scoring window a relay must be on (and off) to count as oscillating.
const RELAY_MIN_DUTY: f64 = 0.02;
/// The start of a burst over which the plenum is averaged (s).
const BURST_START_S: f64 = 0.05;

/// What to check.
#[derive(Clone, Debug)]
pub struct FeedbackCheckRequest {
    /// A mixing-layer config with one flow condition (its station, PI setting, T and settle
    /// are used; the PI setting is varied by the actuator check).
    pub config: CampaignConfig,
    pub seed: u64,
    /// The periodic forcing (Hz, duty cycle): typically the open-loop optimum.
    pub forcing: (f64, f64),
    /// Burst (switching) frequencies of the actuator check (Hz).
    pub burst_hz: Vec<f64>,
    /// Also run the physics check against the vortex-blob layer ([`BlobCheck`]; seconds).
    pub blob: bool,
}

/// J and actuator figures of one run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RunFigures {
    pub j_k: f64,
    pub j_w: f64,
    pub c_mu: f64,
    pub duty: f64,
    /// Dominant actuation frequency (Hz); NaN for a constant command.
    pub dominant_hz: f64,
    /// Switch-ons per second ([`crate::analysis::switch_rate`]): the dominant frequency for a
    /// clean square wave, more for a law that chatters.
    pub switch_hz: f64,
}

/// One feedback sensor's coherence with the periodic actuation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SensorCoherence {
    /// The law input (`S0..`).
    pub input: String,
    /// The rake probe it is.
    pub probe: usize,
    pub coherence: Coherence,
    /// The sensor's lag behind the actuation implied by the phase (s), in [0, 1/f).
    pub phase_delay_s: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CoherenceCheck {
    pub f: f64,
    pub dc: f64,
    /// x / U_c (s): when the structures the jets shed reach the rake.
    pub convection_delay_s: f64,
    pub forcing: RunFigures,
    pub sensors: Vec<SensorCoherence>,
}

/// One relay law.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RelayCheck {
    pub lisp: String,
    /// True when the relay switches (duty within [2 %, 98 %]) at a dominant frequency.
    pub oscillates: bool,
    pub closed_loop: RunFigures,
    /// Periodic forcing at the relay's dominant frequency and duty cycle (when it oscillates).
    pub periodic: Option<RunFigures>,
}

/// Bursts at one switching frequency.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BurstCheck {
    pub burst_hz: f64,
    pub bursts: RunFigures,
    /// Mean plenum pressure over the first 50 ms of the bursts (mbar).
    pub plenum_burst_start_mbar: f64,
    /// Mean plenum pressure while the bursts are on (mbar).
    pub plenum_on_mbar: f64,
}

/// The actuator check of one PI setting.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActuatorCheck {
    pub pi: PiGain,
    /// Continuous forcing at the requested (f, dc).
    pub full: RunFigures,
    /// Continuous forcing at (f, dc / 2): the bursts' mean on-time.
    pub continuous: RunFigures,
    /// Its mean plenum pressure (mbar).
    pub plenum_continuous_mbar: f64,
    pub bursts: Vec<BurstCheck>,
}

/// Clean against jittered periods at one jitter level, in both models: J means over the seeds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RegularityPoint {
    /// Rms of the period's relative jitter.
    pub sigma: f64,
    /// The campaign's model (the band model), through the campaign's loop.
    pub j_k: f64,
    pub j_w: f64,
    /// Switch-ons per second of the command (the band model's run).
    pub switch_hz: f64,
    /// The vortex-blob layer.
    pub blob_j_k: f64,
    pub blob_j_w: f64,
    pub blob_switch_hz: f64,
}

/// The clean square wave with each on-tick turned off with probability `flicker`
/// ([`crate::sim::openloop::flicker`]), in both models (means over the same seeds).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ChatterPoint {
    pub flicker: f64,
    pub j_k: f64,
    pub j_w: f64,
    /// Switch-ons per second of the command (the band model's run).
    pub switch_hz: f64,
    pub blob_j_k: f64,
    pub blob_j_w: f64,
}

/// J and the command's figures of one blob-layer run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BlobFigures {
    pub j_k: f64,
    pub j_w: f64,
    pub duty: f64,
    pub dominant_hz: f64,
    pub switch_hz: f64,
}

/// A relay `b = H(sign u'_k)` on the blob layer's rake.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct BlobRelayCheck {
    pub probe: usize,
    pub sign: f64,
    pub oscillates: bool,
    pub closed_loop: BlobFigures,
    /// The clean square wave at the relay's dominant frequency and duty cycle.
    pub periodic: Option<BlobFigures>,
}

/// Is the band model's preference for a clean period physical? The same two questions put to
/// the vortex-blob layer, whose response to forcing comes from Biot-Savart alone: how J falls
/// when the forcing's periods jitter (at the request's f and dc), and how relays on the rake's
/// feedback probes compare with the clean square wave at their own frequency and duty cycle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BlobCheck {
    pub f: f64,
    pub dc: f64,
    /// Seeds averaged per regularity point (the request's seed and the next ones).
    pub seeds: u64,
    pub regularity: Vec<RegularityPoint>,
    /// The clean wave chattered at [`CHATTER_FLICKERS`].
    pub chatter: Vec<ChatterPoint>,
    pub relays: Vec<BlobRelayCheck>,
    /// The relative rms of the white noise the noisy relays read on top of u'
    /// ([`BLOB_RELAY_NOISE`]).
    pub relay_noise: f64,
    /// The same relays reading `u' + noise`, as a hot wire's signal with its fine scales would.
    pub noisy_relays: Vec<BlobRelayCheck>,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FeedbackCheck {
    pub station_mm: f64,
    pub flow: super::config::FlowCondition,
    #[serde(with = "crate::store::hex_u64")]
    pub seed: u64,
    pub coherence: CoherenceCheck,
    pub relays: Vec<RelayCheck>,
    pub actuator: Vec<ActuatorCheck>,
    /// When asked for.
    pub blob: Option<BlobCheck>,
}

/// On/off bursts of periodic forcing: the carrier (f, dc) is on during the first half of each
/// burst period `1 / burst_hz`, off otherwise; the carrier's phase runs on, as a function
/// generator's would.
struct BurstLaw {
    n_inputs: usize,
    f: f64,
    dc: f64,
    burst_hz: f64,
    dt: f64,
    tick: AtomicU64,
}

impl Law for BurstLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn eval(&self, _inputs: &[f64], outputs: &mut [f64]) {
        let t = self.tick.fetch_add(1, Ordering::Relaxed) as f64 * self.dt;
        const EPS: f64 = 1e-9;
        let carrier = self.f * t - (self.f * t + EPS).floor();
        let burst = self.burst_hz * t - (self.burst_hz * t + EPS).floor();
        outputs[0] = if burst < 0.5 - EPS && carrier < self.dc - EPS {
            1.0
        } else {
            0.0
        };
    }
}

/// A command per tick from a precomputed schedule (0 past its end): the jittered square waves.
struct ScheduleLaw {
    n_inputs: usize,
    schedule: Vec<f64>,
    tick: AtomicU64,
}

impl Law for ScheduleLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn eval(&self, _inputs: &[f64], outputs: &mut [f64]) {
        let k = self.tick.fetch_add(1, Ordering::Relaxed) as usize;
        outputs[0] = self.schedule.get(k).copied().unwrap_or(0.0);
    }
}

/// One law on one config with `seed`: its figures, the scoring window's commands, the feedback
/// sensors' values over it and the plenum trace.
struct Run {
    figures: RunFigures,
    commands: Vec<f64>,
    /// Per feedback sensor, its raw values over the scoring window.
    feedback: Vec<Vec<f64>>,
    plenum: Vec<f64>,
    /// Ticks before the scoring window (the laws' clocks start at the episode's first tick).
    settle: usize,
}

/// Run `law` on `worker` (built with traces, one condition); `feedback`: the plant's feedback
/// sensors.
fn run(
    worker: &mut Worker,
    law: &dyn Law,
    seed: u64,
    unforced: &[UnforcedCosts],
    feedback: &[usize],
) -> Result<Run, CampaignError> {
    let dt = worker.dt();
    let (o, recorded) = worker.evaluate_recorded(law, seed, unforced)?;
    let r = recorded
        .first()
        .ok_or(CampaignError::Internal("a worker without a plant"))?;
    let traces = r.episode.traces.as_ref().ok_or(CampaignError::Internal(
        "a traced worker returned no traces",
    ))?;
    let settle = r.episode.settle_ticks as usize;
    let ticks = r.episode.ticks as usize;
    let ns = traces.n_sensors;
    let feedback = feedback
        .iter()
        // sensors[k + 1] is what the plant answered to command k.
        .map(|&p| {
            (settle..ticks)
                .map(|k| traces.sensors[(k + 1) * ns + p])
                .collect()
        })
        .collect();
    let n_aux = r.aux_names.len().max(1);
    let plenum = r
        .aux_names
        .iter()
        .position(|n| *n == crate::plant::PLENUM_AUX)
        .map(|i| {
            r.episode
                .aux
                .iter()
                .skip(i)
                .step_by(n_aux)
                .copied()
                .collect()
        })
        .unwrap_or_default();
    Ok(Run {
        figures: figures_of(&o, unforced, &r.episode.actuation, dt),
        commands: r.episode.actuation.clone(),
        feedback,
        plenum,
        settle,
    })
}

fn figures_of(o: &Outcome, unforced: &[UnforcedCosts], commands: &[f64], dt: f64) -> RunFigures {
    let u = unforced.first().copied().unwrap_or(UnforcedCosts {
        k: f64::NAN,
        w: f64::NAN,
        own: f64::NAN,
    });
    RunFigures {
        j_k: j_k(o.k, u.k),
        j_w: j_w(o.w, u.w),
        c_mu: o.c_mu,
        duty: o.duty,
        dominant_hz: o.dominant_hz,
        switch_hz: switch_rate(commands, dt),
    }
}

/// Run the three diagnostics.
pub fn feedback_check(req: &FeedbackCheckRequest) -> Result<FeedbackCheck, CampaignError> {
    let cfg = &req.config;
    cfg.validate()?;
    if cfg.plant != PlantKind::MixingLayer || cfg.mixing_layer.flow.len() != 1 {
        return Err(CampaignError::NotSimulated(
            "the feedback check runs on the simulated mixing layer with one flow condition",
        ));
    }
    let (f, dc) = req.forcing;
    if !(f > 0.0 && f < 0.5 / cfg.plant.dt() && dc > 0.0 && dc < 1.0) {
        return Err(PlantError::Forcing {
            f,
            dc,
            nyquist: 0.5 / cfg.plant.dt(),
        }
        .into());
    }
    let layout = cfg.gp_config().inputs;
    let n = layout.len();
    let dt = cfg.plant.dt();
    let zero = ConstantLaw {
        n_inputs: n,
        value: 0.0,
    };
    // One traced worker per plant setting, reused by every run on it.
    let mut worker = Worker::new(cfg, true)?;
    let unforced = worker.unforced(&zero, req.seed)?;

    // Phase coherence.
    let periodic = run(
        &mut worker,
        &PeriodicLaw::new(n, f, dc, dt),
        req.seed,
        &unforced,
        &FEEDBACK,
    )?;
    let ml = plants::ml_config(cfg, 0)?;
    let coherence = CoherenceCheck {
        f,
        dc,
        convection_delay_s: ml.x / ml.flow.uc(),
        sensors: sensor_coherences(&periodic, &FEEDBACK, dt, f),
        forcing: periodic.figures,
    };
    let relays = relay_checks(&mut worker, &layout, &FEEDBACK, req.seed, &unforced)?;

    // The actuator: bursts against continuous forcing, nominal and high-gain plenum.
    let mut actuator = Vec::new();
    for pi in [PiGain::Nominal, PiGain::HighGain] {
        let mut c = cfg.clone();
        c.mixing_layer.pi = pi;
        let mut worker = Worker::new(&c, true)?;
        let unforced = worker.unforced(&zero, req.seed)?;
        let full = run(
            &mut worker,
            &PeriodicLaw::new(n, f, dc, dt),
            req.seed,
            &unforced,
            &FEEDBACK,
        )?;
        let half = run(
            &mut worker,
            &PeriodicLaw::new(n, f, dc / 2.0, dt),
            req.seed,
            &unforced,
            &FEEDBACK,
        )?;
        let mut bursts = Vec::new();
        for &burst_hz in &req.burst_hz {
            let law = BurstLaw {
                n_inputs: n,
                f,
                dc,
                burst_hz,
                dt,
                tick: AtomicU64::new(0),
            };
            let r = run(&mut worker, &law, req.seed, &unforced, &FEEDBACK)?;
            let (start, on) = burst_plenum(&r.plenum, burst_hz, dt, r.commands.len(), r.settle);
            bursts.push(BurstCheck {
                burst_hz,
                bursts: r.figures,
                plenum_burst_start_mbar: start,
                plenum_on_mbar: on,
            });
        }
        actuator.push(ActuatorCheck {
            pi,
            full: full.figures,
            continuous: half.figures,
            plenum_continuous_mbar: crate::analysis::mean(&half.plenum),
            bursts,
        });
    }
    let blob = if req.blob {
        Some(blob_check(cfg, &mut worker, &unforced, req)?)
    } else {
        None
    };
    Ok(FeedbackCheck {
        station_mm: cfg.mixing_layer.station_mm,
        flow: cfg.mixing_layer.flow[0],
        seed: req.seed,
        coherence,
        relays,
        actuator,
        blob,
    })
}

/// The jitter levels of the regularity check.
pub const JITTER_SIGMAS: [f64; 4] = [0.0, 0.1, 0.2, 0.3];
/// Seeds per regularity point.
const REGULARITY_SEEDS: u64 = 3;
/// Probabilities of an off-tick inside the clean wave's on phases (0 is the clean wave; 0.2 at
/// 19 Hz, dc 50 %, is about the hundred switch-ons a second of the band model's relays).
pub const CHATTER_FLICKERS: [f64; 4] = [0.0, 0.1, 0.2, 0.3];
/// The flicker draws' own stream.
const CHATTER_STREAM: u64 = 0x6a17_7e12_5eed_0002;
/// The noisy blob relays' relative noise rms: 0.5 is a fifth of the variance white, as the band
/// model's feedback probes carry 12-26 % of theirs above 100 Hz (docs/plant.md, section 3.6).
pub const BLOB_RELAY_NOISE: f64 = 0.5;
/// The jitter draws' stream is the run's seed with these bits flipped, so the schedule's
/// randomness is not the plant's.
const JITTER_STREAM: u64 = 0x6a17_7e12_5eed_0001;

/// The regularity and relay questions put to both models (see [`BlobCheck`]). `worker` is the
/// request's (nominal plenum), `unforced` its unforced run with `req.seed`.
fn blob_check(
    cfg: &CampaignConfig,
    worker: &mut Worker,
    unforced: &[UnforcedCosts],
    req: &FeedbackCheckRequest,
) -> Result<BlobCheck, CampaignError> {
    use crate::sim::openloop::{OpenLoopError, flicker, jittered_square};
    use crate::sim::vortex_blob::{BlobDrive, BlobDriven, blob_driven, blob_spec};
    use rayon::prelude::*;

    let (f, dc) = req.forcing;
    let ml = plants::ml_config(cfg, 0)?;
    let (flow, x) = (ml.flow, ml.x);
    let spec = blob_spec();
    let n = cfg.gp_config().inputs.len();
    let dt = cfg.plant.dt();
    let band_ticks = ((cfg.settle_time() + cfg.t_eval()) / dt).ceil() as usize + 2;
    let seeds: Vec<u64> = (0..REGULARITY_SEEDS).map(|i| req.seed + i).collect();
    let plant_err = |e: OpenLoopError| CampaignError::Plant(e.into());
    let blob_unforced: Vec<BlobDriven> = seeds
        .par_iter()
        .map(|&s| blob_driven(flow, x, BlobDrive::Schedule(&[]), s, spec))
        .collect::<Result<_, _>>()
        .map_err(plant_err)?;
    let blob_figures = |d: &BlobDriven, u: &BlobDriven| BlobFigures {
        j_k: j_k(d.run.k, u.run.k),
        j_w: j_w(d.run.w, u.run.w),
        duty: d.duty,
        dominant_hz: d.dominant_hz,
        switch_hz: d.switch_hz,
    };

    // Regularity: the band model through the campaign's loop, one unforced run per seed.
    let mut regularity = Vec::new();
    let mut band_unforced = vec![unforced.to_vec()];
    let zero = ConstantLaw {
        n_inputs: n,
        value: 0.0,
    };
    for &s in &seeds[1..] {
        band_unforced.push(worker.unforced(&zero, s)?);
    }
    // One schedule per (model's length, seed), put to both models: band and blob means.
    type Schedule<'s> = &'s (dyn Fn(usize, f64, u64) -> Result<Vec<f64>, OpenLoopError> + Sync);
    let mut both = |schedule: Schedule<'_>| -> Result<RegularityPoint, CampaignError> {
        let k = seeds.len() as f64;
        let mut p = RegularityPoint::default();
        for (i, &s) in seeds.iter().enumerate() {
            let law = ScheduleLaw {
                n_inputs: n,
                schedule: schedule(band_ticks, dt, s).map_err(plant_err)?,
                tick: AtomicU64::new(0),
            };
            let r = run(worker, &law, s, &band_unforced[i], &FEEDBACK)?.figures;
            p.j_k += r.j_k / k;
            p.j_w += r.j_w / k;
            p.switch_hz += r.switch_hz / k;
        }
        let blob: Vec<BlobFigures> = seeds
            .par_iter()
            .zip(&blob_unforced)
            .map(|(&s, u)| {
                let schedule = schedule(spec.total_ticks(), spec.dt, s)?;
                let d = blob_driven(flow, x, BlobDrive::Schedule(&schedule), s, spec)?;
                Ok(blob_figures(&d, u))
            })
            .collect::<Result<_, OpenLoopError>>()
            .map_err(plant_err)?;
        p.blob_j_k = blob.iter().map(|b| b.j_k).sum::<f64>() / k;
        p.blob_j_w = blob.iter().map(|b| b.j_w).sum::<f64>() / k;
        p.blob_switch_hz = blob.iter().map(|b| b.switch_hz).sum::<f64>() / k;
        Ok(p)
    };
    for &sigma in &JITTER_SIGMAS {
        let p = both(&|ticks, dt, s| jittered_square(f, dc, sigma, ticks, dt, s ^ JITTER_STREAM))?;
        regularity.push(RegularityPoint { sigma, ..p });
    }
    // Chatter: the clean wave with random off-ticks inside its on phases, the pulse train a
    // relay on a noisy sensor sends.
    let mut chatter = Vec::new();
    for &q in &CHATTER_FLICKERS {
        let p = both(&|ticks, dt, s| {
            let mut w = jittered_square(f, dc, 0.0, ticks, dt, 0)?;
            flicker(&mut w, q, s ^ CHATTER_STREAM)?;
            Ok(w)
        })?;
        chatter.push(ChatterPoint {
            flicker: q,
            j_k: p.j_k,
            j_w: p.j_w,
            switch_hz: p.switch_hz,
            blob_j_k: p.blob_j_k,
            blob_j_w: p.blob_j_w,
        });
    }

    // Relays on the blob layer's feedback probes, each against the clean wave at its own point.
    let u0 = &blob_unforced[0];
    let blob_relays = |noise: f64| {
        FEEDBACK
            .par_iter()
            .flat_map(|&probe| [(probe, 1.0), (probe, -1.0)])
            .map(|(probe, sign)| {
                let drive = BlobDrive::Relay { probe, sign, noise };
                let d = blob_driven(flow, x, drive, req.seed, spec)?;
                let closed_loop = blob_figures(&d, u0);
                let oscillates = d.dominant_hz.is_finite()
                    && (RELAY_MIN_DUTY..=1.0 - RELAY_MIN_DUTY).contains(&d.duty)
                    && d.dominant_hz < 0.5 / spec.dt;
                let periodic = if oscillates {
                    let schedule = jittered_square(
                        d.dominant_hz,
                        d.duty,
                        0.0,
                        spec.total_ticks(),
                        spec.dt,
                        0,
                    )?;
                    let p = blob_driven(flow, x, BlobDrive::Schedule(&schedule), req.seed, spec)?;
                    Some(blob_figures(&p, u0))
                } else {
                    None
                };
                Ok(BlobRelayCheck {
                    probe,
                    sign,
                    oscillates,
                    closed_loop,
                    periodic,
                })
            })
            .collect::<Result<Vec<_>, OpenLoopError>>()
            .map_err(plant_err)
    };
    Ok(BlobCheck {
        f,
        dc,
        seeds: REGULARITY_SEEDS,
        regularity,
        chatter,
        relays: blob_relays(0.0)?,
        relay_noise: BLOB_RELAY_NOISE,
        noisy_relays: blob_relays(BLOB_RELAY_NOISE)?,
    })
}

/// Each feedback sensor's coherence with the periodic actuation of `periodic` at `f`, and the
/// lag its phase implies (modulo the period).
fn sensor_coherences(periodic: &Run, feedback: &[usize], dt: f64, f: f64) -> Vec<SensorCoherence> {
    periodic
        .feedback
        .iter()
        .zip(feedback)
        .enumerate()
        .filter_map(|(i, (y, &probe))| {
            let c = coherence_at(&periodic.commands, y, dt, f, COHERENCE_SEGMENT_S)?;
            let period = 1.0 / c.f;
            let lag = (-c.phase / (2.0 * std::f64::consts::PI * c.f)).rem_euclid(period);
            Some(SensorCoherence {
                input: format!("S{i}"),
                probe,
                coherence: c,
                phase_delay_s: lag,
            })
        })
        .collect()
}

/// The relays `b = H(S_i)` and `b = H(-S_i)` of every feedback sensor, each closed on the
/// plant of `worker` and, when it oscillates, compared with periodic forcing at its own
/// dominant frequency and duty cycle.
fn relay_checks(
    worker: &mut Worker,
    layout: &crate::law::InputLayout,
    feedback: &[usize],
    seed: u64,
    unforced: &[UnforcedCosts],
) -> Result<Vec<RelayCheck>, CampaignError> {
    let compiler = Compiler::new()?;
    let (n, dt) = (layout.len(), worker.dt());
    let mut relays = Vec::new();
    for i in 0..feedback.len() {
        for lisp in [format!("S{i}"), format!("(- 0 S{i})")] {
            let expr = Expr::parse_with_layout(&lisp, layout)?;
            let law = compiler.compile(&expr, layout)?;
            let closed = run(worker, &law, seed, unforced, feedback)?.figures;
            let oscillates = closed.dominant_hz.is_finite()
                && (RELAY_MIN_DUTY..=1.0 - RELAY_MIN_DUTY).contains(&closed.duty);
            let periodic = if oscillates {
                let law = PeriodicLaw::new(n, closed.dominant_hz, closed.duty, dt);
                Some(run(worker, &law, seed, unforced, feedback)?.figures)
            } else {
                None
            };
            relays.push(RelayCheck {
                lisp,
                oscillates,
                closed_loop: closed,
                periodic,
            });
        }
    }
    Ok(relays)
}

/// Mean plenum pressure over the first [`BURST_START_S`] of every burst and over the whole
/// on-phases, from the scoring window's trace (which starts `settle` ticks into the run, where
/// the burst law's clock started).
fn burst_plenum(plenum: &[f64], burst_hz: f64, dt: f64, n: usize, settle: usize) -> (f64, f64) {
    let (mut start, mut on) = (Vec::new(), Vec::new());
    // The burst law's phase arithmetic, so a tick is on here when it was on there.
    const EPS: f64 = 1e-9;
    for (k, &p) in plenum.iter().take(n).enumerate() {
        let x = burst_hz * (k + settle) as f64 * dt;
        let phase = x - (x + EPS).floor();
        if phase < 0.5 - EPS {
            on.push(p);
            if phase / burst_hz < BURST_START_S - EPS {
                start.push(p);
            }
        }
    }
    (crate::analysis::mean(&start), crate::analysis::mean(&on))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::oscillator::DelayLine;
    use crate::rt::{EpisodeConfig, InputConfig};

    /// Phase coherence and relays on a pure delay (see [`DelayLine`]): coherence 1, the lag of
    /// each sensor's own delay, and each `-S_i` relay at its known frequency and 50 % duty.
    #[test]
    fn the_diagnostics_find_a_delay_lines_known_answers() {
        let delay = 24;
        let ep = EpisodeConfig {
            traces: true,
            ..EpisodeConfig::default()
        };
        let inputs = ep.inputs.clone();
        let mut worker = Worker::from_plant(
            crate::campaign::config::Objective::MaxK,
            Box::new(DelayLine::new(delay)),
            ep,
        )
        .unwrap();
        assert_eq!(inputs, InputConfig::default());
        let layout = inputs.layout(3, 1);
        let (n, dt, seed) = (layout.len(), worker.dt(), 1);
        let zero = ConstantLaw {
            n_inputs: n,
            value: 0.0,
        };
        let unforced = worker.unforced(&zero, seed).unwrap();
        let feedback = [0, 1, 2];

        let f = 20.0;
        let periodic = run(
            &mut worker,
            &PeriodicLaw::new(n, f, 0.5, dt),
            seed,
            &unforced,
            &feedback,
        )
        .unwrap();
        let sensors = sensor_coherences(&periodic, &feedback, dt, f);
        assert_eq!(sensors.len(), 3);
        for (i, s) in sensors.iter().enumerate() {
            assert!(s.coherence.msc > 1.0 - 1e-9, "{s:?}");
            let lag = (delay + i) as f64 * dt;
            assert!((s.phase_delay_s - lag).abs() < 1e-6, "{i}: {s:?}");
        }

        let relays = relay_checks(&mut worker, &layout, &feedback, seed, &unforced).unwrap();
        assert_eq!(relays.len(), 6);
        for (i, pair) in relays.chunks(2).enumerate() {
            let (plus, minus) = (&pair[0], &pair[1]);
            assert_eq!(plus.lisp, format!("S{i}"));
            assert!(!plus.oscillates, "{plus:?}");
            assert!(minus.oscillates, "{minus:?}");
            let expected = 1.0 / (2.0 * (delay + i + 1) as f64 * dt);
            let c = &minus.closed_loop;
            assert!(
                (c.dominant_hz - expected).abs() < 0.05,
                "{i}: {c:?} vs {expected}"
            );
            assert!((c.duty - 0.5).abs() < 0.01, "{c:?}");
            // A noiseless loop switches once a period: no chattering.
            assert!((c.switch_hz - expected).abs() < 0.15, "{c:?} vs {expected}");
            let p = minus.periodic.as_ref().unwrap();
            assert!((p.dominant_hz - c.dominant_hz).abs() < 0.05, "{p:?}");
            assert!((p.duty - c.duty).abs() < 0.01, "{p:?}");
        }
    }

    #[test]
    fn bursts_are_the_carrier_gated_by_half_of_every_burst_period() {
        let (dt, f, dc, burst_hz) = (1e-3, 20.0, 0.5, 2.0);
        let law = BurstLaw {
            n_inputs: 0,
            f,
            dc,
            burst_hz,
            dt,
            tick: AtomicU64::new(0),
        };
        let mut out = [0.0];
        let b: Vec<f64> = (0..2000)
            .map(|_| {
                law.eval(&[], &mut out);
                out[0]
            })
            .collect();
        // Four bursts of 250 ticks, each five carrier periods of 25 ticks on, 25 off.
        assert_eq!(b.iter().sum::<f64>(), 4.0 * 5.0 * 25.0);
        assert!(b[..25].iter().all(|&x| x == 1.0) && b[25..50].iter().all(|&x| x == 0.0));
        assert!(b[250..500].iter().all(|&x| x == 0.0));
        assert_eq!(b[500], 1.0);
    }

    #[test]
    fn the_plenum_is_read_at_the_start_of_each_burst_and_while_on() {
        // 1 Hz bursts, 1 ms ticks, the window starting 200 ticks into the run: the pressure is
        // 3 in the first 50 ms of a burst, 2 in the rest of the on-half, 0 when off.
        let (dt, settle) = (1e-3, 200);
        let p: Vec<f64> = (0..3000)
            .map(|k| match (k + settle) % 1000 {
                t if t < 50 => 3.0,
                t if t < 500 => 2.0,
                _ => 0.0,
            })
            .collect();
        let (start, on) = burst_plenum(&p, 1.0, dt, p.len(), settle);
        assert_eq!(start, 3.0);
        assert!((on - (50.0 * 3.0 + 450.0 * 2.0) / 500.0).abs() < 1e-12);
    }
}
