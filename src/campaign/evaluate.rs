//! One evaluation: a law on the campaign's plant(s) with one seed, turned into the numbers the
//! store keeps and the cost GP is told. A [`Worker`] owns one plant and one episode runner per
//! flow condition and is reused across evaluations (one per thread), so nothing here allocates
//! per tick. It never touches the store or the GP engine.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use crate::analysis::dominant_frequency;
use crate::gp::BAD_COST;
use crate::law::Law;
use crate::plant::{MASS_FLOW_AUX, Plant};
use crate::rt::{Episode, EpisodeConfig, EpisodeRunner, EpisodeStatus, Pacing, Traces};

use super::CampaignError;
use super::config::{CampaignConfig, Objective, PlantKind};
use super::plants;

/// First slot of the final statistics' evaluations: past any population (populations are
/// bounded far below it by validation), so their (generation, slot, repetition) never collides
/// with the engine's.
pub const FINAL_SLOT: u32 = 1 << 30;

/// The figure of merit a GP cost stands for.
pub fn j_of_cost(goal: Objective, cost: f64) -> f64 {
    match goal.goal() {
        Some(g) if cost < BAD_COST => g.j_of_cost(cost),
        Some(_) => f64::NAN,
        None => cost,
    }
}

/// What one flow condition's unforced run (the law `rt::UnforcedLaw`) measured: the
/// normalisation of J.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnforcedCosts {
    pub k: f64,
    pub w: f64,
    /// The plant's own cost (verification plants), NaN otherwise.
    pub own: f64,
}

/// The numbers of one evaluation (means over the flow conditions when there are several).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// The goal's figure of merit: J_K or J_W normalised by this generation's unforced flow, or
    /// the plant's own cost.
    pub j: f64,
    /// What GP is told (lower is better): `1/J` for the Max goals, `J` otherwise, `BAD_COST` when
    /// the evaluation is a bad value.
    pub cost: f64,
    pub k: f64,
    pub w: f64,
    pub c_mu: f64,
    pub duty: f64,
    pub dominant_hz: f64,
    pub bad: bool,
    pub wall_ns: u64,
}

impl Outcome {
    /// The outcome of an evaluation that measured nothing (its evaluator failed): a bad value.
    pub fn failed(wall_ns: u64) -> Outcome {
        Outcome {
            j: f64::NAN,
            cost: BAD_COST,
            k: f64::NAN,
            w: f64::NAN,
            c_mu: f64::NAN,
            duty: f64::NAN,
            dominant_hz: f64::NAN,
            bad: true,
            wall_ns,
        }
    }
}

/// A raw measurement of one flow condition before normalisation: what an evaluator returns
/// (NaN for what the plant does not define), turned into J by [`combine`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Raw {
    pub k: f64,
    pub w: f64,
    pub own: f64,
    pub c_mu: f64,
    pub duty: f64,
    pub dominant_hz: f64,
    pub bad: bool,
}

/// One condition's run as [`Worker::evaluate_recorded`] keeps it.
pub(super) struct Recorded {
    pub spec: crate::analysis::CostSpec,
    /// The loop primed its cost mean with the reset values (see `rt::EpisodeRunner`).
    pub primed: bool,
    pub probes: Vec<usize>,
    pub aux_names: Vec<&'static str>,
    pub raw: Raw,
    pub episode: Episode,
}

/// One run of a law on a worker's first condition (see [`Worker::run_raw`]).
pub(super) struct RawRun {
    pub raw: Raw,
    /// What happened to the plant (a rig may time out).
    pub status: EpisodeStatus,
    /// The full signals and the settle ticks they start with, when the worker keeps traces.
    pub traces: Option<(Traces, usize)>,
}

/// One condition of a worker: its plant, its runner, and how to get C_mu from the aux record.
struct Condition {
    plant: Box<dyn Plant>,
    runner: EpisodeRunner,
    /// (index of the mass-flow aux signal, C_mu per kg/s), for plants with jets.
    c_mu: Option<(usize, f64)>,
}

/// One thread's plants and runners.
pub struct Worker {
    objective: Objective,
    nonfinite_is_bad: bool,
    dt: f64,
    conditions: Vec<Condition>,
}

impl Worker {
    /// Plants for every flow condition of `cfg`; `traces` keeps full signals (for figures).
    pub fn new(cfg: &CampaignConfig, traces: bool) -> Result<Worker, CampaignError> {
        let mut conditions = Vec::new();
        for c in 0..plants::n_conditions(cfg) {
            let built = plants::build(cfg, c)?;
            let plant = built.plant;
            let ep = episode_config(cfg, plant.as_ref(), traces);
            let runner = EpisodeRunner::new(plant.as_ref(), ep)?;
            let c_mu = built.c_mu_per_kg_s.and_then(|scale| {
                plant
                    .aux_names()
                    .iter()
                    .position(|n| *n == MASS_FLOW_AUX)
                    .map(|i| (i, scale))
            });
            conditions.push(Condition {
                plant,
                runner,
                c_mu,
            });
        }
        let dt = conditions.first().map_or(1e-3, |c| c.plant.dt());
        Ok(Worker {
            objective: cfg.goal,
            nonfinite_is_bad: cfg.nonfinite_is_bad,
            dt,
            conditions,
        })
    }

    /// A worker on one given plant (the diagnostics' plants with known answers): no C_mu
    /// channel, non-finite law values are bad.
    #[cfg(test)]
    pub(crate) fn from_plant(
        objective: Objective,
        plant: Box<dyn Plant>,
        ep: EpisodeConfig,
    ) -> Result<Worker, CampaignError> {
        let runner = EpisodeRunner::new(plant.as_ref(), ep)?;
        let dt = plant.dt();
        Ok(Worker {
            objective,
            nonfinite_is_bad: true,
            dt,
            conditions: vec![Condition {
                plant,
                runner,
                c_mu: None,
            }],
        })
    }

    /// Run `law` on every condition with `seed`: one raw measurement per condition.
    pub fn measure(&mut self, law: &dyn Law, seed: u64) -> Result<Vec<Raw>, CampaignError> {
        let mut out = Vec::with_capacity(self.conditions.len());
        for c in &mut self.conditions {
            let ep = c.runner.run(law, c.plant.as_mut(), seed)?;
            out.push(raw_of(&ep, self.dt, self.nonfinite_is_bad, c.c_mu));
        }
        Ok(out)
    }

    /// Measure the unforced flow (or any reference law) of every condition.
    pub fn unforced(
        &mut self,
        law: &dyn Law,
        seed: u64,
    ) -> Result<Vec<UnforcedCosts>, CampaignError> {
        Ok(self
            .measure(law, seed)?
            .into_iter()
            .map(|r| UnforcedCosts {
                k: r.k,
                w: r.w,
                own: r.own,
            })
            .collect())
    }

    /// Evaluate `law` with `seed`, normalised by `unforced` (one entry per condition).
    pub fn evaluate(
        &mut self,
        law: &dyn Law,
        seed: u64,
        unforced: &[UnforcedCosts],
    ) -> Result<Outcome, CampaignError> {
        let start = Instant::now();
        let raws = self.measure(law, seed)?;
        let mut o = combine(self.objective, &raws, unforced);
        o.wall_ns = start.elapsed().as_nanos().min(u128::from(u64::MAX)) as u64;
        Ok(o)
    }

    /// Run `law` once with full traces kept (the worker must have been built with `traces`):
    /// the outcome and the first condition's traces.
    pub fn traced(
        &mut self,
        law: &dyn Law,
        seed: u64,
        unforced: &[UnforcedCosts],
    ) -> Result<(Outcome, Traces, usize), CampaignError> {
        let c = self
            .conditions
            .first_mut()
            .ok_or(CampaignError::Internal("a worker without a plant"))?;
        let ep = c.runner.run(law, c.plant.as_mut(), seed)?;
        let raw = raw_of(&ep, self.dt, self.nonfinite_is_bad, c.c_mu);
        let o = combine(self.objective, &[raw], &unforced[..1]);
        let settle = ep.settle_ticks as usize;
        let t = ep.traces.ok_or(CampaignError::Internal(
            "traces asked of a worker built without",
        ))?;
        Ok((o, t, settle))
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Run `law` with `seed` on every condition as [`Worker::evaluate`] does (the same numbers,
    /// bit for bit) and keep each condition's episode (with traces when the worker keeps them)
    /// and what its figures need.
    pub(super) fn evaluate_recorded(
        &mut self,
        law: &dyn Law,
        seed: u64,
        unforced: &[UnforcedCosts],
    ) -> Result<(Outcome, Vec<Recorded>), CampaignError> {
        let mut raws = Vec::with_capacity(self.conditions.len());
        let mut runs = Vec::with_capacity(self.conditions.len());
        for c in &mut self.conditions {
            let ep = c.runner.run(law, c.plant.as_mut(), seed)?;
            let raw = raw_of(&ep, self.dt, self.nonfinite_is_bad, c.c_mu);
            raws.push(raw);
            runs.push(Recorded {
                spec: c.runner.cost_spec(),
                primed: c.runner.primes_costs(),
                probes: c.plant.cost_probes().to_vec(),
                aux_names: c.plant.aux_names().to_vec(),
                raw,
                episode: ep,
            });
        }
        Ok((combine(self.objective, &raws, unforced), runs))
    }

    /// Run `law` once on the first condition (a rig's only one): its raw numbers, the episode's
    /// status sentence, and the traces when the worker keeps them (with the settle ticks).
    pub(super) fn run_raw(&mut self, law: &dyn Law, seed: u64) -> Result<RawRun, CampaignError> {
        let c = self
            .conditions
            .first_mut()
            .ok_or(CampaignError::Internal("a worker without a plant"))?;
        let ep = c.runner.run(law, c.plant.as_mut(), seed)?;
        let raw = raw_of(&ep, self.dt, self.nonfinite_is_bad, c.c_mu);
        let settle = ep.settle_ticks as usize;
        Ok(RawRun {
            raw,
            status: ep.status,
            traces: ep.traces.map(|t| (t, settle)),
        })
    }
}

pub(super) fn episode_config(
    cfg: &CampaignConfig,
    plant: &dyn Plant,
    traces: bool,
) -> EpisodeConfig {
    let own = plant.own_cost_steps();
    EpisodeConfig {
        settle: cfg.settle_time(),
        duration: cfg.t_eval(),
        inputs: cfg.inputs.clone(),
        probe_costs: own.is_none(),
        traces,
        // A rig's step waits for its next frame: it paces the loop.
        pacing: match cfg.plant {
            PlantKind::Rig => Pacing::ByPlant {
                period_ns: (plant.dt() * 1e9).round() as u64,
            },
            _ => Pacing::AsFastAsPossible,
        },
        ..EpisodeConfig::default()
    }
}

fn raw_of(ep: &Episode, dt: f64, nonfinite_is_bad: bool, c_mu: Option<(usize, f64)>) -> Raw {
    let (k, w) = ep
        .costs
        .as_ref()
        .map_or((f64::NAN, f64::NAN), |c| (c.k, c.w));
    // C_mu is linear in the jets' mass flow, so the mean mass flow gives the mean C_mu.
    let c_mu = c_mu
        .and_then(|(i, scale)| ep.aux_mean.get(i).map(|(_, m)| m * scale))
        .unwrap_or(f64::NAN);
    let duty = ep.duty_cycle.first().copied().unwrap_or(f64::NAN);
    let dominant_hz = dominant_frequency(&ep.actuation, dt).unwrap_or(f64::NAN);
    let bad = !ep.valid || (nonfinite_is_bad && ep.counters.nonfinite > 0);
    Raw {
        k,
        w,
        own: ep.own_cost.unwrap_or(f64::NAN),
        c_mu,
        duty,
        dominant_hz,
        bad,
    }
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in xs {
        s += x;
        n += 1;
    }
    if n == 0 { f64::NAN } else { s / n as f64 }
}

/// Normalise each condition by its own unforced flow, then average over conditions.
pub(super) fn combine(objective: Objective, raws: &[Raw], unforced: &[UnforcedCosts]) -> Outcome {
    let j = match objective.goal() {
        Some(goal) => mean(raws.iter().zip(unforced).map(|(r, u)| {
            goal.j(
                crate::analysis::j_k(r.k, u.k),
                crate::analysis::j_w(r.w, u.w),
            )
        })),
        None => mean(raws.iter().map(|r| r.own)),
    };
    let bad = raws.iter().any(|r| r.bad) || !j.is_finite();
    let cost = if bad {
        BAD_COST
    } else {
        match objective.goal() {
            Some(goal) => goal.cost(j),
            None => j,
        }
    };
    Outcome {
        j,
        cost,
        k: mean(raws.iter().map(|r| r.k)),
        w: mean(raws.iter().map(|r| r.w)),
        c_mu: mean(raws.iter().map(|r| r.c_mu)),
        duty: mean(raws.iter().map(|r| r.duty)),
        dominant_hz: mean(raws.iter().map(|r| r.dominant_hz)),
        bad,
        wall_ns: 0,
    }
}

/// Periodic on/off forcing at `f` Hz with duty cycle `dc`, sampled once per tick of `dt`: the
/// open-loop reference on a rig, where the command goes over the wire each period (the
/// simulated reference resolves the valve sub-steps instead). The phase counts calls, so a
/// fresh law must be made for each run (the loop calls a law once per tick).
#[derive(Debug)]
pub struct PeriodicLaw {
    pub n_inputs: usize,
    pub f: f64,
    pub dc: f64,
    pub dt: f64,
    tick: AtomicU64,
}

impl PeriodicLaw {
    pub fn new(n_inputs: usize, f: f64, dc: f64, dt: f64) -> PeriodicLaw {
        PeriodicLaw {
            n_inputs,
            f,
            dc,
            dt,
            tick: AtomicU64::new(0),
        }
    }
}

impl Law for PeriodicLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn eval(&self, _inputs: &[f64], outputs: &mut [f64]) {
        let k = self.tick.fetch_add(1, Ordering::Relaxed);
        // Periods counted with a little slack, so a tick that falls on a period's start or on
        // the end of the on-time by the arithmetic (50 Hz x 20 ticks = 1.0000000000000002) is
        // placed as exact arithmetic would place it.
        const EPS: f64 = 1e-9;
        let x = self.f * k as f64 * self.dt;
        let phase = x - (x + EPS).floor();
        outputs[0] = if phase < self.dc - EPS { 1.0 } else { 0.0 };
    }
}

/// A law with a constant output: `b = 0` is the unforced flow (jets off, zero forcing).
#[derive(Clone, Copy, Debug)]
pub struct ConstantLaw {
    pub n_inputs: usize,
    pub value: f64,
}

impl Law for ConstantLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn eval(&self, _inputs: &[f64], outputs: &mut [f64]) {
        outputs[0] = self.value;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_law_is_on_for_its_duty_cycle() {
        // 50 Hz at 1 kHz: 20 ticks per period, 30 % on = the first 6 of each period.
        let law = PeriodicLaw::new(0, 50.0, 0.3, 1e-3);
        let mut out = [0.0];
        let mut on = Vec::new();
        for _ in 0..200 {
            law.eval(&[], &mut out);
            on.push(out[0]);
        }
        assert_eq!(on.iter().sum::<f64>(), 60.0);
        assert_eq!(&on[..8], &[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]);
        assert_eq!(on[20], 1.0);
        assert_eq!(on[19], 0.0);
    }
}
