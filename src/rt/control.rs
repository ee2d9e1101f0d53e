//! One control tick and the episode runner. [`Loop`] owns every buffer a tick touches (sensors,
//! inputs, outputs, command) and maps law outputs to actuation; [`EpisodeRunner`] runs one law on
//! one plant for settle + T with one seed and hands back costs, the actuation record and the
//! safety counters. After construction nothing here allocates per tick. A tick never stops on a
//! bad law (non-finite output -> safe command) or a failing plant (fault -> safe command, the
//! episode marked invalid, the loop keeps ticking).

use serde::Serialize;

use crate::analysis::costs::{PAPER_SETTLE, PAPER_T};
use crate::analysis::{CostAccumulator, CostSpec, Costs, duty_cycle, j_k, j_w};
use crate::law::Law;
use crate::plant::{ActuatorKind, Plant, PlantFault};

use super::RtError;
use super::inputs::{InputBuilder, InputConfig};
use super::timing::{Pacer, Pacing, TimingReport, TimingStats, now_ns};

/// What happened to an episode's plant. Shown and serialised as one sentence: `ok`, or the
/// first fault with the counters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EpisodeStatus {
    Ok,
    /// The plant faulted (first at `tick`): the costs are not a measurement of the law.
    Invalid {
        tick: u64,
        fault: PlantFault,
        counters: Counters,
    },
}

impl std::fmt::Display for EpisodeStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EpisodeStatus::Ok => f.write_str("ok"),
            EpisodeStatus::Invalid {
                tick,
                fault,
                counters: c,
            } => write!(
                f,
                "invalid: plant fault at tick {tick} ({fault}); {} timeouts, {} disconnects, {} \
                 malformed; safe command sent for {} ticks",
                c.timeouts, c.disconnects, c.malformed, c.safe_ticks
            ),
        }
    }
}

impl Serialize for EpisodeStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Safety and bookkeeping counters of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Ticks run (law calls).
    pub ticks: u64,
    /// Ticks where the law returned a non-finite output; the safe command was sent instead.
    pub nonfinite: u64,
    /// Ticks where the safe command was sent for any reason (non-finite output or faulted plant).
    pub safe_ticks: u64,
    /// Plant steps that failed because the plant did not answer in time (the rig watchdog).
    pub timeouts: u64,
    /// Plant steps that failed because the connection was gone.
    pub disconnects: u64,
    /// Plant steps that failed on a malformed reply.
    pub malformed: u64,
}

impl Counters {
    pub fn faults(&self) -> u64 {
        self.timeouts + self.disconnects + self.malformed
    }

    fn fault(&mut self, f: PlantFault) {
        match f {
            PlantFault::Timeout => self.timeouts += 1,
            PlantFault::Disconnected => self.disconnects += 1,
            PlantFault::Malformed => self.malformed += 1,
        }
    }
}

/// What happened in one tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickOutcome {
    pub nonfinite: bool,
    pub fault: Option<PlantFault>,
}

/// The per-tick machinery between a law and a plant; all buffers preallocated.
#[derive(Clone, Debug)]
pub struct Loop {
    dt: f64,
    kind: ActuatorKind,
    feedback: Vec<usize>,
    builder: InputBuilder,
    sensors: Vec<f64>,
    inputs: Vec<f64>,
    outputs: Vec<f64>,
    command: Vec<f64>,
    safe: Vec<f64>,
    tick: u64,
    /// The last plant step failed: send the safe command until a step succeeds again.
    faulted: bool,
    counters: Counters,
}

impl Loop {
    /// A loop shaped for `plant` with the inputs of `cfg`.
    pub fn new<P: Plant + ?Sized>(plant: &P, cfg: &InputConfig) -> Result<Loop, RtError> {
        let dt = plant.dt();
        if !(dt.is_finite() && dt > 0.0) {
            return Err(RtError::config("plant.dt", dt, "finite and > 0 s"));
        }
        let n_s = plant.n_sensors();
        let feedback = plant.feedback_sensors().to_vec();
        if let Some(&bad) = feedback.iter().find(|&&i| i >= n_s) {
            return Err(RtError::config(
                "plant.feedback_sensors",
                bad,
                "indices below n_sensors",
            ));
        }
        let n_a = plant.n_actuators();
        let builder = InputBuilder::new(cfg, feedback.len(), n_a, dt)?;
        let mut safe = vec![0.0; n_a];
        plant.safe_command(&mut safe);
        Ok(Loop {
            dt,
            kind: plant.actuator_kind(),
            inputs: vec![0.0; builder.layout().len()],
            feedback,
            builder,
            sensors: vec![0.0; n_s],
            outputs: vec![0.0; n_a],
            command: safe.clone(),
            safe,
            tick: 0,
            faulted: false,
            counters: Counters::default(),
        })
    }

    /// Check that `law` fits this loop's input layout and the plant's actuators.
    pub fn check_law<L: Law + ?Sized>(&self, law: &L) -> Result<(), RtError> {
        if law.n_inputs() > self.inputs.len() {
            return Err(RtError::Inputs {
                law: law.n_inputs(),
                provided: self.inputs.len(),
                layout: format!("{:?}", self.builder.layout()),
            });
        }
        if law.n_outputs() != self.outputs.len() {
            return Err(RtError::Outputs {
                law: law.n_outputs(),
                plant: self.outputs.len(),
            });
        }
        Ok(())
    }

    /// Restart the plant with `seed` and forget all history (counters included).
    pub fn reset<P: Plant + ?Sized>(&mut self, plant: &mut P, seed: u64) -> Result<(), RtError> {
        self.builder.reset();
        self.command.copy_from_slice(&self.safe);
        self.outputs.iter_mut().for_each(|o| *o = 0.0);
        self.tick = 0;
        self.faulted = false;
        self.counters = Counters::default();
        plant.reset(seed, &mut self.sensors).map_err(RtError::Reset)
    }

    /// One tick: inputs from the current sensors, law, actuation mapping, plant step.
    #[inline]
    pub fn tick<L, P>(&mut self, law: &L, plant: &mut P, timing: &mut TimingStats) -> TickOutcome
    where
        L: Law + ?Sized,
        P: Plant + ?Sized,
    {
        self.tick_inner(law, plant, timing, None)
    }

    /// [`Loop::tick`] with the moving means of the feedback sensors given (`means[i]` for
    /// feedback sensor `i`, the current sensor values included), e.g. from a cost accumulator
    /// that keeps the same mean over the same samples.
    #[inline]
    pub fn tick_with_means<L, P>(
        &mut self,
        law: &L,
        plant: &mut P,
        timing: &mut TimingStats,
        means: &[f64],
    ) -> TickOutcome
    where
        L: Law + ?Sized,
        P: Plant + ?Sized,
    {
        self.tick_inner(law, plant, timing, Some(means))
    }

    #[inline(always)]
    fn tick_inner<L, P>(
        &mut self,
        law: &L,
        plant: &mut P,
        timing: &mut TimingStats,
        means: Option<&[f64]>,
    ) -> TickOutcome
    where
        L: Law + ?Sized,
        P: Plant + ?Sized,
    {
        match means {
            None => self.builder.build(
                self.tick,
                &self.sensors,
                &self.feedback,
                &self.command,
                &mut self.inputs,
            ),
            Some(m) => self.builder.build_with_means(
                self.tick,
                &self.sensors,
                &self.feedback,
                m,
                &self.command,
                &mut self.inputs,
            ),
        }
        if timing.law_timed() {
            let t0 = now_ns();
            law.eval(&self.inputs, &mut self.outputs);
            timing.law_called(now_ns().saturating_sub(t0));
        } else {
            law.eval(&self.inputs, &mut self.outputs);
        }

        let nonfinite = self.outputs.iter().any(|b| !b.is_finite());
        if nonfinite {
            self.counters.nonfinite += 1;
        }
        if nonfinite || self.faulted {
            self.counters.safe_ticks += 1;
            self.command.copy_from_slice(&self.safe);
        } else {
            map_actuation(self.kind, &self.outputs, &self.safe, &mut self.command);
        }

        let fault = match plant.step(&self.command, &mut self.sensors) {
            Ok(()) => {
                self.faulted = false;
                None
            }
            Err(f) => {
                // sensors keep their last values; the next tick sends the safe command
                self.faulted = true;
                self.counters.fault(f);
                Some(f)
            }
        };
        self.tick += 1;
        self.counters.ticks += 1;
        TickOutcome { nonfinite, fault }
    }

    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn ticks(&self) -> u64 {
        self.tick
    }
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    /// Sensor values after the last step (or the reset).
    pub fn sensors(&self) -> &[f64] {
        &self.sensors
    }
    /// The input vector of the last tick.
    pub fn inputs(&self) -> &[f64] {
        &self.inputs
    }
    /// The law's raw outputs of the last tick.
    pub fn outputs(&self) -> &[f64] {
        &self.outputs
    }
    /// The actuation command sent at the last tick.
    pub fn command(&self) -> &[f64] {
        &self.command
    }
    pub fn safe_command(&self) -> &[f64] {
        &self.safe
    }
    pub fn layout(&self) -> &crate::law::InputLayout {
        self.builder.layout()
    }
    pub fn feedback(&self) -> &[usize] {
        &self.feedback
    }
    pub fn builder(&self) -> &InputBuilder {
        &self.builder
    }
}

/// Map finite law outputs to actuation: Heaviside `b > 0 -> 1` for on/off jets, clamp for a
/// continuous actuator (a NaN that slips through is the safe command of that actuator).
#[inline]
pub fn map_actuation(kind: ActuatorKind, outputs: &[f64], safe: &[f64], command: &mut [f64]) {
    match kind {
        ActuatorKind::OnOff => {
            for (c, &b) in command.iter_mut().zip(outputs) {
                *c = if b > 0.0 { 1.0 } else { 0.0 };
            }
        }
        ActuatorKind::Continuous { min, max } => {
            for ((c, &b), &s) in command.iter_mut().zip(outputs).zip(safe) {
                *c = if b.is_nan() { s } else { b.clamp(min, max) };
            }
        }
    }
}

/// Timing and recording of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeConfig {
    /// Time before scoring starts (s): the moving mean fills and the plant forgets the past.
    pub settle: f64,
    /// Scoring time T (s).
    pub duration: f64,
    pub inputs: InputConfig,
    pub pacing: Pacing,
    /// Accumulate K and W over the plant's cost probes (the analysis cost accumulator).
    pub probe_costs: bool,
    /// Keep full sensor and actuation traces (for tests and figures; costs memory, not time).
    pub traces: bool,
    /// Unpaced runs read the clock on every `timing_stride`-th tick only: that tick's start,
    /// its law call and the next tick's start (so its tick time), plus the last tick's start
    /// for the wall time. 1 times every tick. Paced runs always time every tick (their period
    /// error is the point). At ~20 ns a read, three reads per tick were a tenth of a simulated
    /// tick; the sampled figures are the same distribution, from fewer ticks (`calls`,
    /// `periods` in the report say how many).
    pub timing_stride: u64,
}

/// Default [`EpisodeConfig::timing_stride`]: ~190 timed ticks per 12 s evaluation.
pub const TIMING_STRIDE: u64 = 64;

impl Default for EpisodeConfig {
    /// The paper's evaluation: 2 s settle (one moving-mean window), T = 10 s, as fast as possible.
    fn default() -> Self {
        EpisodeConfig {
            settle: PAPER_SETTLE,
            duration: PAPER_T,
            inputs: InputConfig::default(),
            pacing: Pacing::AsFastAsPossible,
            probe_costs: true,
            traces: false,
            timing_stride: TIMING_STRIDE,
        }
    }
}

impl EpisodeConfig {
    /// The evaluation a plant defines: for a plant with its own cost (verification plants) the
    /// steps its cost is defined over, no settle, laws reading raw states and no probe costs;
    /// otherwise the paper's settle + T ([`Default`]).
    pub fn for_plant<P: Plant + ?Sized>(plant: &P) -> EpisodeConfig {
        match plant.own_cost_steps() {
            Some(n) => EpisodeConfig {
                settle: 0.0,
                duration: n.max(1) as f64 * plant.dt(),
                inputs: InputConfig {
                    raw_sensors: true,
                    ..Default::default()
                },
                probe_costs: false,
                ..Default::default()
            },
            None => EpisodeConfig::default(),
        }
    }

    fn cost_spec(&self, dt: f64) -> CostSpec {
        CostSpec {
            dt,
            tau: self.inputs.tau,
            settle: self.settle,
            t_eval: self.duration,
        }
    }

    fn validate(&self) -> Result<(), RtError> {
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return Err(RtError::config("settle", self.settle, "finite and >= 0 s"));
        }
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(RtError::config(
                "duration",
                self.duration,
                "finite and > 0 s",
            ));
        }
        if self.timing_stride == 0 {
            return Err(RtError::config("timing_stride", 0, ">= 1 tick"));
        }
        Ok(())
    }
}

/// Full traces of an episode, tick-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Traces {
    pub n_sensors: usize,
    pub n_actuators: usize,
    /// Sensor vectors from the reset and after every step: `(ticks + 1) * n_sensors`.
    pub sensors: Vec<f64>,
    /// The command sent at every tick: `ticks * n_actuators`.
    pub commands: Vec<f64>,
}

/// The result of one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Episode {
    pub seed: u64,
    pub ticks: u64,
    pub settle_ticks: u64,
    pub counters: Counters,
    /// False when the plant failed at least once (rig timeout, disconnect, malformed frame):
    /// the costs are then not a measurement of the law.
    pub valid: bool,
    /// What happened to the plant: `ok`, or the first fault and the counters.
    pub status: EpisodeStatus,
    /// K, W and the variance profile over T, when probe costs were asked for.
    pub costs: Option<Costs>,
    /// The plant's own cost (verification plants).
    pub own_cost: Option<f64>,
    /// Share of the scoring window each actuator was on (command > 0.5).
    pub duty_cycle: Vec<f64>,
    /// Mean of each auxiliary signal over the scoring window, by name.
    pub aux_mean: Vec<(String, f64)>,
    pub timing: TimingReport,
    /// The command sent at every tick of the scoring window, tick-major (for spectra, C_mu).
    #[serde(skip)]
    pub actuation: Vec<f64>,
    /// Each aux signal over the scoring window, tick-major; kept only with
    /// [`EpisodeConfig::traces`] (empty otherwise: the means are summed as the run goes).
    #[serde(skip)]
    pub aux: Vec<f64>,
    #[serde(skip)]
    pub traces: Option<Traces>,
}

impl Episode {
    /// `(J_K, J_W)` of this episode against an unforced reference episode (same seed and
    /// stepping; see [`UnforcedLaw`]); `None` without probe costs on either side.
    pub fn normalised(&self, unforced: &Episode) -> Option<(f64, f64)> {
        let (c, u) = (self.costs.as_ref()?, unforced.costs.as_ref()?);
        Some((j_k(c.k, u.k), j_w(c.w, u.w)))
    }
}

/// Runs episodes of one plant shape; reuse it across laws and seeds (buffers are kept).
pub struct EpisodeRunner {
    cfg: EpisodeConfig,
    lp: Loop,
    acc: Option<CostAccumulator>,
    probes: Vec<usize>,
    /// The probes as a range of the sensor vector when they are consecutive (the mixing
    /// layer's are all of it): fed to the costs in place, without a gather.
    probe_span: Option<std::ops::Range<usize>>,
    probe_buf: Vec<f64>,
    /// One moving mean for inputs and costs: when every feedback sensor is a cost probe with
    /// the same window, the inputs' u' use the accumulator's mean (primed with the reset
    /// values, so it holds the same samples the inputs' own mean would): `shared[i]` is the
    /// probe position of feedback sensor `i`. The costs' mean then also starts at the reset
    /// sample: the same u' once its window is full (settle >= tau, the paper's case), up to
    /// rounding of the running sums; with a shorter settle the filling window includes it.
    shared: Option<Vec<usize>>,
    fb_means: Vec<f64>,
    aux_buf: Vec<f64>,
    /// Running sums of the aux signals over the scoring window.
    aux_sum: Vec<f64>,
    aux_names: Vec<String>,
    timing: TimingStats,
    settle_ticks: u64,
    eval_ticks: u64,
}

impl EpisodeRunner {
    pub fn new<P: Plant + ?Sized>(plant: &P, cfg: EpisodeConfig) -> Result<EpisodeRunner, RtError> {
        cfg.validate()?;
        let lp = Loop::new(plant, &cfg.inputs)?;
        let dt = lp.dt();
        let spec = cfg.cost_spec(dt);
        let probes = plant.cost_probes().to_vec();
        if let Some(&bad) = probes.iter().find(|&&i| i >= plant.n_sensors()) {
            return Err(RtError::config(
                "plant.cost_probes",
                bad,
                "indices below n_sensors",
            ));
        }
        let acc = if cfg.probe_costs {
            Some(CostAccumulator::new(probes.len(), spec)?)
        } else {
            None
        };
        let period_ns = cfg.pacing.period_ns();
        let aux_names: Vec<String> = plant.aux_names().iter().map(|s| s.to_string()).collect();
        Ok(EpisodeRunner {
            settle_ticks: spec.settle_ticks() as u64,
            eval_ticks: spec.eval_ticks() as u64,
            probe_buf: vec![0.0; probes.len()],
            shared: acc
                .as_ref()
                .filter(|a| {
                    !lp.builder().raw_sensors()
                        && a.spec().window_ticks() == lp.builder().window_ticks()
                })
                .and_then(|_| {
                    lp.feedback()
                        .iter()
                        .map(|f| probes.iter().position(|p| p == f))
                        .collect::<Option<Vec<usize>>>()
                }),
            fb_means: vec![0.0; lp.feedback().len()],
            probe_span: probes
                .first()
                .map(|&a| a..a + probes.len())
                .filter(|r| probes.iter().copied().eq(r.clone())),
            aux_buf: vec![0.0; aux_names.len()],
            aux_sum: vec![0.0; aux_names.len()],
            aux_names,
            probes,
            acc,
            lp,
            timing: TimingStats::new(period_ns),
            cfg,
        })
    }

    /// The input layout laws must be built for.
    pub fn layout(&self) -> crate::law::InputLayout {
        *self.lp.layout()
    }

    pub fn config(&self) -> &EpisodeConfig {
        &self.cfg
    }

    /// The timing of the costs this runner accumulates.
    pub fn cost_spec(&self) -> CostSpec {
        self.cfg.cost_spec(self.lp.dt())
    }

    /// True when the costs' moving mean is primed with the reset values (it is shared with the
    /// law's inputs), so a figure recomputing u' from the traces must prime it too.
    pub fn primes_costs(&self) -> bool {
        self.shared.is_some()
    }

    /// Run `law` on `plant` (reset with `seed`) for settle + T.
    pub fn run<L, P>(&mut self, law: &L, plant: &mut P, seed: u64) -> Result<Episode, RtError>
    where
        L: Law + ?Sized,
        P: Plant + ?Sized,
    {
        self.lp.check_law(law)?;
        self.lp.reset(plant, seed)?;
        if let Some(acc) = &mut self.acc {
            acc.clear();
            if self.shared.is_some() {
                for (b, &i) in self.probe_buf.iter_mut().zip(&self.probes) {
                    *b = self.lp.sensors()[i];
                }
                acc.prime(&self.probe_buf);
            }
        }
        self.timing.clear();
        let total = self.settle_ticks + self.eval_ticks;
        let n_s = plant.n_sensors();
        let n_a = plant.n_actuators();
        let n_aux = self.aux_names.len();
        let mut actuation = Vec::with_capacity(self.eval_ticks as usize * n_a);
        let keep_aux = self.cfg.traces;
        let mut aux = Vec::with_capacity(if keep_aux {
            self.eval_ticks as usize * n_aux
        } else {
            0
        });
        // -0.0 is where `Iterator::sum` starts: the same sums as summing the record afterwards
        self.aux_sum.iter_mut().for_each(|s| *s = -0.0);
        let mut traces = self.cfg.traces.then(|| {
            let mut t = Traces {
                n_sensors: n_s,
                n_actuators: n_a,
                sensors: Vec::with_capacity((total as usize + 1) * n_s),
                commands: Vec::with_capacity(total as usize * n_a),
            };
            t.sensors.extend_from_slice(self.lp.sensors());
            t
        });
        let mut first_fault: Option<(u64, PlantFault)> = None;
        let mut pacer = Pacer::new(self.cfg.pacing);
        let stride = match self.cfg.pacing {
            Pacing::AsFastAsPossible => self.cfg.timing_stride.max(1),
            Pacing::ByPlant { .. } | Pacing::WallClock { .. } => 1,
        };
        // position of tick k in the sampling stride (0 = a timed tick)
        let mut phase = 0u64;
        for k in 0..total {
            // a timed tick, the tick after it (closes its period) and the last tick (wall
            // time) read their start; the others do not touch the clock
            if phase <= 1 || k + 1 == total {
                let (start, late) = pacer.wait();
                self.timing.tick_started(start, late);
            } else {
                self.timing.tick_unread();
            }
            self.timing.time_law(phase == 0);
            phase += 1;
            if phase == stride {
                phase = 0;
            }
            let out = match (&self.shared, &self.acc) {
                (Some(pos), Some(acc)) => {
                    let m = acc.means();
                    for (o, &p) in self.fb_means.iter_mut().zip(pos) {
                        *o = m[p];
                    }
                    self.lp
                        .tick_with_means(law, plant, &mut self.timing, &self.fb_means)
                }
                _ => self.lp.tick(law, plant, &mut self.timing),
            };
            if let (Some(f), None) = (out.fault, first_fault) {
                first_fault = Some((k, f));
            }
            let scored = k >= self.settle_ticks;
            // Read the aux signals first and sum them after the cost's work: the plant writes
            // them one by one and the sum loads them in pairs, which stalls (~10 % of this loop)
            // while the stores are still in flight. The plant does not change in between.
            if scored && n_aux > 0 {
                plant.read_aux(&mut self.aux_buf);
            }
            if let Some(acc) = &mut self.acc {
                match &self.probe_span {
                    Some(r) => acc.feed(&self.lp.sensors()[r.clone()]),
                    None => {
                        for (b, &i) in self.probe_buf.iter_mut().zip(&self.probes) {
                            *b = self.lp.sensors()[i];
                        }
                        acc.feed(&self.probe_buf)
                    }
                };
            }
            if scored {
                actuation.extend_from_slice(self.lp.command());
                if n_aux > 0 {
                    for (s, &v) in self.aux_sum.iter_mut().zip(&self.aux_buf) {
                        *s += v;
                    }
                    if keep_aux {
                        aux.extend_from_slice(&self.aux_buf);
                    }
                }
            }
            if let Some(t) = &mut traces {
                t.sensors.extend_from_slice(self.lp.sensors());
                t.commands.extend_from_slice(self.lp.command());
            }
        }
        let counters = *self.lp.counters();
        let status = match first_fault {
            None => EpisodeStatus::Ok,
            Some((tick, fault)) => EpisodeStatus::Invalid {
                tick,
                fault,
                counters,
            },
        };
        let valid = status == EpisodeStatus::Ok;
        let duty = if n_a == 1 {
            vec![duty_cycle(&actuation)]
        } else {
            (0..n_a)
                .map(|j| {
                    let col: Vec<f64> = actuation.iter().skip(j).step_by(n_a).copied().collect();
                    duty_cycle(&col)
                })
                .collect()
        };
        let ticks_scored = (actuation.len() / n_a.max(1)).max(1) as f64;
        let aux_mean = self
            .aux_names
            .iter()
            .zip(&self.aux_sum)
            .map(|(name, s)| (name.clone(), s / ticks_scored))
            .collect();
        Ok(Episode {
            seed,
            ticks: total,
            settle_ticks: self.settle_ticks,
            counters,
            valid,
            status,
            costs: self.acc.as_ref().map(|a| a.costs()),
            own_cost: plant.own_cost(),
            duty_cycle: duty,
            aux_mean,
            timing: self.timing.report(pacer.overruns()),
            actuation,
            aux,
            traces,
        })
    }
}

/// The unforced reference: a law whose outputs map to the plant's safe command every tick (jets
/// off, zero forcing), for normalising J by an unforced run with the same seed and stepping.
#[derive(Clone, Debug)]
pub struct UnforcedLaw {
    n_inputs: usize,
    values: Vec<f64>,
}

impl UnforcedLaw {
    /// For `plant`, with `n_inputs` matching the loop's layout.
    pub fn for_plant<P: Plant + ?Sized>(plant: &P, n_inputs: usize) -> UnforcedLaw {
        let mut values = vec![0.0; plant.n_actuators()];
        plant.safe_command(&mut values);
        if plant.actuator_kind() == ActuatorKind::OnOff {
            // Heaviside: anything <= 0 is off, whatever the safe command is
            values
                .iter_mut()
                .for_each(|v| *v = if *v > 0.5 { 1.0 } else { -1.0 });
        }
        UnforcedLaw { n_inputs, values }
    }
}

impl Law for UnforcedLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }
    fn n_outputs(&self) -> usize {
        self.values.len()
    }
    fn eval(&self, _inputs: &[f64], outputs: &mut [f64]) {
        outputs[..self.values.len()].copy_from_slice(&self.values);
    }
}

/// Evaluate one law on one plant with one seed (builds a runner; campaigns should keep one
/// [`EpisodeRunner`] per thread instead).
pub fn run_episode<L, P>(
    law: &L,
    plant: &mut P,
    cfg: &EpisodeConfig,
    seed: u64,
) -> Result<Episode, RtError>
where
    L: Law + ?Sized,
    P: Plant + ?Sized,
{
    EpisodeRunner::new(plant, cfg.clone())?.run(law, plant, seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rt::oscillator::Oscillator;

    struct Const(Vec<f64>);
    impl Law for Const {
        fn n_inputs(&self) -> usize {
            0
        }
        fn n_outputs(&self) -> usize {
            self.0.len()
        }
        fn eval(&self, _: &[f64], out: &mut [f64]) {
            out.copy_from_slice(&self.0);
        }
    }

    #[test]
    fn unforced_sends_the_safe_command() {
        for kind in [
            ActuatorKind::OnOff,
            ActuatorKind::Continuous {
                min: -1.0,
                max: 1.0,
            },
        ] {
            let mut plant = Oscillator::new(kind);
            let cfg = EpisodeConfig {
                settle: 0.0,
                duration: 0.05,
                traces: true,
                ..Default::default()
            };
            let u = UnforcedLaw::for_plant(&plant, 3);
            let ep = run_episode(&u, &mut plant, &cfg, 1).unwrap();
            assert!(ep.traces.unwrap().commands.iter().all(|&c| c == 0.0));
            assert_eq!(ep.counters.safe_ticks, 0);
        }
    }

    #[test]
    fn heaviside_and_clamp() {
        let mut c = [9.0; 4];
        map_actuation(
            ActuatorKind::OnOff,
            &[0.5, 0.0, -1.0, 1e-300],
            &[0.0; 4],
            &mut c,
        );
        assert_eq!(c, [1.0, 0.0, 0.0, 1.0]);
        map_actuation(
            ActuatorKind::Continuous {
                min: -1.0,
                max: 2.0,
            },
            &[5.0, -5.0, 0.25, f64::NAN],
            &[0.0, 0.0, 0.0, 0.5],
            &mut c,
        );
        assert_eq!(c, [2.0, -1.0, 0.25, 0.5]);
    }

    #[test]
    fn nonfinite_output_sends_the_safe_command_and_is_counted() {
        let mut plant = Oscillator::new(ActuatorKind::Continuous {
            min: -1.0,
            max: 1.0,
        });
        let cfg = EpisodeConfig {
            settle: 0.0,
            duration: 0.05,
            probe_costs: false,
            traces: true,
            ..Default::default()
        };
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let ep = run_episode(&Const(vec![bad]), &mut plant, &cfg, 1).unwrap();
            assert_eq!(ep.counters.nonfinite, ep.ticks);
            assert_eq!(ep.counters.safe_ticks, ep.ticks);
            assert!(ep.valid, "a bad law is not a bad measurement");
            let t = ep.traces.unwrap();
            assert!(t.commands.iter().all(|&c| c == 0.0));
        }
        let ep = run_episode(&Const(vec![0.3]), &mut plant, &cfg, 1).unwrap();
        assert_eq!(ep.counters.nonfinite, 0);
        assert!(ep.traces.unwrap().commands.iter().all(|&c| c == 0.3));
    }

    #[test]
    fn duty_cycle_of_an_always_on_law() {
        let mut plant = Oscillator::new(ActuatorKind::OnOff);
        let cfg = EpisodeConfig {
            settle: 0.1,
            duration: 0.2,
            ..Default::default()
        };
        let ep = run_episode(&Const(vec![1.0]), &mut plant, &cfg, 3).unwrap();
        assert_eq!(ep.duty_cycle, vec![1.0]);
        assert_eq!(ep.ticks, 300);
        assert_eq!(ep.actuation.len(), 200);
        let on = ep;
        let ep = run_episode(&Const(vec![-1.0]), &mut plant, &cfg, 3).unwrap();
        assert_eq!(ep.duty_cycle, vec![0.0]);
        assert_eq!(ep.normalised(&ep), Some((1.0, 1.0)));
        let (jk, _) = on.normalised(&ep).unwrap();
        assert!(jk.is_finite() && jk != 1.0);
        assert!(ep.costs.unwrap().k > 0.0);
    }

    #[test]
    fn unpaced_episodes_sample_their_timing_with_the_stride() {
        let mut plant = Oscillator::new(ActuatorKind::OnOff);
        let law = Const(vec![1.0]);
        for (stride, calls, periods) in [(1u64, 300u64, 299u64), (64, 5, 5), (7, 43, 43)] {
            let cfg = EpisodeConfig {
                settle: 0.1,
                duration: 0.2,
                timing_stride: stride,
                ..Default::default()
            };
            let ep = run_episode(&law, &mut plant, &cfg, 3).unwrap();
            assert_eq!(ep.ticks, 300);
            // timed ticks 0, s, 2s, ...; each closes its period at the next tick's start
            assert_eq!(ep.timing.law_call_ns.calls, calls, "stride {stride}");
            assert_eq!(ep.timing.periods, periods, "stride {stride}");
            assert!(ep.timing.wall_s > 0.0);
        }
        let bad = EpisodeConfig {
            timing_stride: 0,
            ..Default::default()
        };
        assert!(
            EpisodeRunner::new(&plant, bad)
                .err()
                .is_some_and(|e| e.to_string().contains("timing_stride"))
        );
    }

    /// u' of S0 minus u' of S2: switches the jets on the fluctuations the inputs see.
    struct Switch;
    impl Law for Switch {
        fn n_inputs(&self) -> usize {
            3
        }
        fn n_outputs(&self) -> usize {
            1
        }
        fn eval(&self, x: &[f64], out: &mut [f64]) {
            out[0] = x[0] - x[1] + 0.3 * x[2];
        }
    }

    #[test]
    fn inputs_from_the_shared_moving_mean_are_the_inputs_own() {
        // The oscillator's feedback sensors are cost probes: the runner with costs reads the
        // inputs' moving mean from the accumulator; without costs the builder keeps its own.
        // The inputs, hence the whole closed loop, must be the same bits; K the same up to
        // rounding (the accumulator's mean is fed one sample more at the start).
        // settle = tau: the scored windows are full, without the reset sample
        let cfg = |probe_costs| EpisodeConfig {
            settle: 2.0,
            duration: 1.0,
            probe_costs,
            traces: true,
            ..Default::default()
        };
        let mut plant = Oscillator::new(ActuatorKind::OnOff);
        let mut shared = EpisodeRunner::new(&plant, cfg(true)).unwrap();
        assert!(shared.shared.is_some());
        let mut own = EpisodeRunner::new(&plant, cfg(false)).unwrap();
        assert!(own.shared.is_none());
        let a = shared.run(&Switch, &mut plant, 5).unwrap();
        let b = own.run(&Switch, &mut plant, 5).unwrap();
        let (ta, tb) = (a.traces.unwrap(), b.traces.unwrap());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(
            ta.commands.iter().any(|&c| c != ta.commands[0]),
            "the law switches"
        );
        assert_eq!(bits(&ta.commands), bits(&tb.commands));
        assert_eq!(bits(&ta.sensors), bits(&tb.sensors));
        // K from the record, through the accumulator's own (unprimed) mean
        let record: Vec<f64> = ta.sensors[5..].to_vec();
        let spec = CostSpec {
            dt: 1e-3,
            tau: 2.0,
            settle: 2.0,
            t_eval: 1.0,
        };
        let k = crate::analysis::costs_of_record(&record, 5, spec)
            .unwrap()
            .k;
        let ka = a.costs.unwrap().k;
        assert!((ka - k).abs() <= 1e-12 * k, "{ka} vs {k}");
    }

    #[test]
    fn a_law_of_the_wrong_shape_is_an_error() {
        let plant = Oscillator::new(ActuatorKind::OnOff);
        let lp = Loop::new(&plant, &InputConfig::default()).unwrap();
        let e = lp.check_law(&Const(vec![1.0, 2.0])).unwrap_err();
        assert!(e.to_string().contains("2 outputs"), "{e}");
    }
}
