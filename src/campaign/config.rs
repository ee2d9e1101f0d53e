//! The campaign configuration: one serde struct for the config file, REST and the browser form
//! (`deny_unknown_fields`, paper defaults in one `Default`), and [`CampaignConfig::validate`]
//! which reports every violation at once with its field path and the allowed range. Upper bounds
//! are part of validation so nobody can ask for a 10^9 population or a year-long evaluation.
//!
//! It describes what to run; it must never run anything or touch the store.

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::gp::GpConfig;
use crate::rt::InputConfig;
use crate::validate::Check;

/// Upper bounds of validation.
pub const MAX_T: f64 = 3600.0;
pub const MAX_SETTLE: f64 = 600.0;
pub const MAX_PARALLELISM: usize = 256;
pub const MAX_FLOW_CONDITIONS: usize = 8;
pub const MAX_MAP_FREQUENCIES: usize = 400;
pub const MAX_MAP_DUTY_CYCLES: usize = 20;
/// The valves switch at most at 500 Hz (paper §2).
pub const MAX_FORCING_HZ: f64 = 500.0;
pub const MAX_HARMONICS: usize = 16;
/// Upper bound of `retry.max_attempts`.
pub const MAX_ATTEMPTS: u32 = 10;

/// Which plant a campaign drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlantKind {
    /// The simulated mixing layer (docs/plant.md): goals on K and W.
    MixingLayer,
    /// The generalized mean-field model: its own cost.
    Gmfm,
    /// The forced Lorenz system: its own cost.
    Lorenz,
    /// A mixing-layer experiment reached over UDP (docs/rig-protocol.md, `rig`): goals on K and
    /// W from the rig's probes, evaluations one at a time, references measured on the rig.
    Rig,
    /// The user's own program, run once per evaluation (docs/external-plant.md, `command`): its
    /// own cost, or K and W scored from the time series it writes.
    Command,
}

impl PlantKind {
    pub fn name(self) -> &'static str {
        match self {
            PlantKind::MixingLayer => "mixing_layer",
            PlantKind::Gmfm => "gmfm",
            PlantKind::Lorenz => "lorenz",
            PlantKind::Rig => "rig",
            PlantKind::Command => "command",
        }
    }

    /// Control period of the plant's loop, in the plant's time unit (a command plant's is its
    /// config's `command.dt`, see [`CampaignConfig::dt`]; 1 ms here).
    pub fn dt(self) -> f64 {
        match self {
            PlantKind::MixingLayer | PlantKind::Rig | PlantKind::Command => 1e-3,
            PlantKind::Gmfm => crate::sim::gmfm::GMFM_DT,
            PlantKind::Lorenz => crate::sim::lorenz::LORENZ_DT,
        }
    }
}

/// A flow condition of the mixing layer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowCondition {
    /// Low speed: U1 = 4.7, U2 = 1.3 m/s, laminar boundary layer.
    Ls,
    /// High speed: U1 = 9, U2 = 1.7 m/s, turbulent boundary layer.
    Hs,
    /// Any other pair of speeds and trailing-edge momentum thickness.
    Custom(CustomFlow),
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CustomFlow {
    /// Upper (fast) stream velocity, m/s.
    pub u1: f64,
    /// Lower (slow) stream velocity, m/s.
    pub u2: f64,
    /// Momentum thickness of the upper boundary layer at the trailing edge, mm.
    pub theta_mm: f64,
}

/// Gain setting of the plenum-pressure PI controller.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PiGain {
    /// Well damped (the paper's standard experiments).
    #[default]
    Nominal,
    /// Ten times more sensitive: over- and undershoots because of the tubing delay.
    HighGain,
}

/// The mixing layer's settings (ignored by the verification plants).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MixingLayerConfig {
    /// Flow conditions; with several, a law's J is the mean over them (robustness).
    pub flow: Vec<FlowCondition>,
    /// Station of the sensor rake downstream of the trailing edge, mm.
    pub station_mm: f64,
    /// Plenum pressure set point, mbar (15 nominal, 25 in the high-gain experiment).
    pub plenum_mbar: f64,
    pub pi: PiGain,
}

impl Default for MixingLayerConfig {
    fn default() -> Self {
        MixingLayerConfig {
            flow: vec![FlowCondition::Ls],
            station_mm: 200.0,
            plenum_mbar: 15.0,
            pi: PiGain::Nominal,
        }
    }
}

/// Where the rig is and how long to wait for it (`plant: "rig"` only).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigSettings {
    /// The rig's `IP:port` (a real rig is on the lab network; tests use 127.0.0.1).
    pub addr: String,
    /// Watchdog of each step: no sensor frame within this many ms is a plant fault, which makes
    /// the evaluation a bad value.
    pub timeout_ms: u64,
    /// How long the connection and each episode's RESET wait for the rig; a rig that does not
    /// answer within it stops the campaign with an error (it resumes when the rig is back).
    pub handshake_timeout_ms: u64,
}

impl Default for RigSettings {
    fn default() -> Self {
        RigSettings {
            addr: "127.0.0.1:7700".into(),
            timeout_ms: 50,
            handshake_timeout_ms: 2000,
        }
    }
}

impl RigSettings {
    /// The parsed address (validated by [`CampaignConfig::validate`]).
    pub fn socket_addr(&self) -> Option<std::net::SocketAddr> {
        self.addr.parse().ok()
    }
}

/// What the campaign optimises. K and W goals are normalised by the unforced flow of the same
/// generation; `plant_cost` is the verification plant's own cost as it is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    MaxK,
    MaxW,
    MinK,
    MinW,
    PlantCost,
}

impl Objective {
    pub fn name(self) -> &'static str {
        match self {
            Objective::MaxK => "max_k",
            Objective::MaxW => "max_w",
            Objective::MinK => "min_k",
            Objective::MinW => "min_w",
            Objective::PlantCost => "plant_cost",
        }
    }

    /// The K/W goal of the costs module, `None` for a plant's own cost.
    pub fn goal(self) -> Option<crate::analysis::Goal> {
        use crate::analysis::Goal;
        match self {
            Objective::MaxK => Some(Goal::MaxK),
            Objective::MaxW => Some(Goal::MaxW),
            Objective::MinK => Some(Goal::MinK),
            Objective::MinW => Some(Goal::MinW),
            Objective::PlantCost => None,
        }
    }

    /// True when a larger J is better.
    pub fn is_max(self) -> bool {
        matches!(self, Objective::MaxK | Objective::MaxW)
    }
}

/// How the unforced reference that normalises J is estimated. Every policy measures
/// `references.runs` unforced runs per measurement; they differ in which runs the estimate of a
/// generation averages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferencePolicy {
    /// The paper's (§3.3): measured at the start of every generation and used for that
    /// generation alone, because a wind tunnel drifts. With `runs` > 1, the mean of that
    /// generation's runs.
    EveryGeneration,
    /// Measured once, at the start of the campaign.
    Once,
    /// Measured every generation, and the estimate is the mean of every run of the campaign so
    /// far: right for a stationary plant, where one run per generation is only noise (one 10 s
    /// unforced run of the mixing layer scatters by about 4 % in W). The default for simulated
    /// plants.
    Pooled,
}

impl ReferencePolicy {
    pub fn name(self) -> &'static str {
        match self {
            ReferencePolicy::EveryGeneration => "every_generation",
            ReferencePolicy::Once => "once",
            ReferencePolicy::Pooled => "pooled",
        }
    }
}

/// Most unforced runs per reference measurement.
pub const MAX_REFERENCE_RUNS: usize = 100;

/// The grid of an open-loop map: log-spaced frequencies times duty cycles.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapGrid {
    pub f_min: f64,
    pub f_max: f64,
    pub frequencies: usize,
    /// Duty cycles as fractions in (0, 1).
    pub duty_cycles: Vec<f64>,
}

impl Default for MapGrid {
    /// The paper's map: 60 log-spaced frequencies 1..400 Hz x duty cycles 15/30/50/70 %.
    fn default() -> Self {
        MapGrid {
            f_min: 1.0,
            f_max: 400.0,
            frequencies: 60,
            duty_cycles: vec![0.15, 0.30, 0.50, 0.70],
        }
    }
}

impl MapGrid {
    /// The grid frequencies, log-spaced from `f_min` to `f_max` inclusive.
    pub fn frequency_list(&self) -> Vec<f64> {
        let n = self.frequencies;
        if n <= 1 {
            return vec![self.f_min];
        }
        let (a, b) = (self.f_min.ln(), self.f_max.ln());
        (0..n)
            .map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp())
            .collect()
    }
}

/// Where the open-loop reference forcing comes from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OpenLoopSource {
    /// No open-loop reference (verification plants).
    None,
    /// Run the open-loop map at the start of the campaign and take its best point for the goal.
    Map(MapGrid),
    /// A forcing chosen beforehand (e.g. from an earlier map).
    Given { f: f64, dc: f64 },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferencesConfig {
    /// `None`: the plant's default, [`ReferencePolicy::Pooled`] for simulated plants and
    /// [`ReferencePolicy::EveryGeneration`] for a rig (see [`CampaignConfig::reference_policy`]).
    /// A stored campaign records the policy it runs with.
    pub policy: Option<ReferencePolicy>,
    /// Unforced runs per measurement (1..=[`MAX_REFERENCE_RUNS`]); the estimate averages them.
    pub runs: usize,
    pub open_loop: OpenLoopSource,
}

impl Default for ReferencesConfig {
    fn default() -> Self {
        ReferencesConfig {
            policy: None,
            runs: 1,
            open_loop: OpenLoopSource::Map(MapGrid::default()),
        }
    }
}

/// Early stop: no improvement of the best J by more than `min_improvement` (relative) for
/// `patience` generations, or the best J reached `target_j`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopRule {
    pub patience: Option<usize>,
    pub min_improvement: f64,
    pub target_j: Option<f64>,
}

/// Most candidates and evaluations of the final statistics.
pub const MAX_FINAL_CANDIDATES: usize = 100;
pub const MAX_FINAL_EVALUATIONS: usize = 1000;

/// The final statistics (the paper's Table 3): when the search ends, the best `candidates`
/// individuals of the last generation are re-evaluated until each has `min_evaluations`
/// evaluations, or as many as the open-loop reference has measurements when that is more (at
/// least once each, so the store records the candidates), and
/// the campaign's best law is the candidate with the best mean J over all its evaluations, not
/// the luckiest single draw. `candidates: 0` reports the last generation's best as it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FinalStatistics {
    pub candidates: usize,
    pub min_evaluations: usize,
}

impl Default for FinalStatistics {
    fn default() -> Self {
        FinalStatistics {
            candidates: 5,
            min_evaluations: 10,
        }
    }
}

/// What a command plant's program writes as its result.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CommandResult {
    /// `{"cost": J, ...}`: the program's own cost (goal `plant_cost`).
    #[default]
    Cost,
    /// `{"sensors": [[...], ...], "actuation": [[...], ...]}`: one row per control period; the
    /// campaign scores K and W of the sensors with its own cost code (a K or W goal).
    TimeSeries,
}

/// The user's plant program (`plant: "command"`; docs/external-plant.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandSettings {
    /// The program (a path, or a name looked up in PATH).
    pub program: String,
    /// Its arguments; it also finds its request through `MLC_REQUEST` and its work directory as
    /// its current directory.
    pub args: Vec<String>,
    /// Longest run of one evaluation, seconds; the program's process group is killed after it.
    pub timeout_s: f64,
    /// Sensors the program feeds the law (`S0..`).
    pub sensors: usize,
    /// Actuation commands it reads from the law (campaigns breed one output).
    pub actuators: usize,
    /// The program's control period, in its time unit.
    pub dt: f64,
    pub result: CommandResult,
    /// Where the per-evaluation work directories go; `None`: `mlc-command` in the system's
    /// temporary directory.
    pub work_dir: Option<String>,
    /// Keep each work directory after a successful evaluation (a failed one is always kept).
    pub keep_work_dirs: bool,
    /// Also give the program the law compiled: `law.o` (a relocatable object exporting
    /// `void law(const double *in, double *out)`) and `law.so` linked from it by `linker`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub shared_object: bool,
    /// The C compiler driver that links `law.so` (`<linker> -shared -o law.so law.o -lm`): a
    /// path or a name in PATH. Checked when a campaign with `shared_object` starts.
    #[serde(skip_serializing_if = "is_default_linker")]
    pub linker: String,
}

/// The default of `command.linker`.
pub const DEFAULT_LINKER: &str = "cc";

fn is_default_linker(s: &str) -> bool {
    s == DEFAULT_LINKER
}

/// Upper bounds of a command plant's settings.
pub const MAX_COMMAND_TIMEOUT_S: f64 = 86_400.0;
pub const MAX_COMMAND_SENSORS: usize = 64;

impl Default for CommandSettings {
    fn default() -> Self {
        CommandSettings {
            program: String::new(),
            args: Vec::new(),
            timeout_s: 60.0,
            sensors: 1,
            actuators: 1,
            dt: 1e-3,
            result: CommandResult::Cost,
            work_dir: None,
            keep_work_dirs: false,
            shared_object: false,
            linker: DEFAULT_LINKER.to_string(),
        }
    }
}

impl CommandSettings {
    pub fn is_default(&self) -> bool {
        *self == CommandSettings::default()
    }
}

/// Which evaluator a campaign uses (`evaluator` in the config). It changes where the work runs,
/// never a result.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind", deny_unknown_fields)]
pub enum EvaluatorConfig {
    /// Threads of this process (`parallelism`), the default.
    #[default]
    InProcess,
    /// Slurm job arrays (`campaign::evaluator::slurm`).
    Slurm(SlurmSettings),
}

impl EvaluatorConfig {
    pub fn is_default(&self) -> bool {
        *self == EvaluatorConfig::InProcess
    }
}

/// Settings of the Slurm evaluator (`evaluator: {"kind": "slurm", ...}`), with the evaluator.
pub use super::evaluator::slurm::SlurmSettings;

/// How often a retryable failure is tried again before it becomes a bad value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RetryPolicy {
    /// Attempts per request, the first included (1 = never retry).
    pub max_attempts: u32,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy { max_attempts: 2 }
    }
}

impl RetryPolicy {
    pub fn is_default(&self) -> bool {
        *self == RetryPolicy::default()
    }
}

/// Everything a campaign needs. `Default` is the paper's standard experiment (MaxW, LS,
/// x = 200 mm, Table 1's GP parameters).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CampaignConfig {
    pub name: String,
    pub plant: PlantKind,
    pub mixing_layer: MixingLayerConfig,
    /// The rig (`plant: "rig"`; ignored otherwise).
    pub rig: RigSettings,
    /// The plant program (`plant: "command"`; ignored otherwise, and left out of the stored
    /// config when default).
    #[serde(skip_serializing_if = "CommandSettings::is_default")]
    pub command: CommandSettings,
    pub goal: Objective,
    /// Law inputs besides the plant's feedback sensors (S are always present).
    pub inputs: InputConfig,
    /// Evaluation time T in the plant's time unit; `None`: the plant's (10 s for the mixing
    /// layer, 25 slow periods for the mean-field model, 200 for Lorenz).
    pub t: Option<f64>,
    /// Settle time before accumulation; `None`: the plant's (2 s = one moving-mean window for
    /// the mixing layer, 0 for the verification plants).
    pub settle: Option<f64>,
    /// GP parameters. Its `seed`, `inputs` and `outputs` are set by the campaign.
    pub gp: GpConfig,
    pub references: ReferencesConfig,
    pub seed: u64,
    /// Worker threads for simulated plants; 0 = every core.
    pub parallelism: usize,
    pub stop: StopRule,
    /// A law output that is not finite (the loop sends the safe command instead) makes the
    /// evaluation a bad value (cost 1e36).
    pub nonfinite_is_bad: bool,
    /// Seconds of signals stored for the figures of the references (first generation) and of
    /// each generation's best: the end of the scoring window. 0 stores none.
    pub trace_seconds: f64,
    pub final_statistics: FinalStatistics,
    /// Where evaluations run (`campaign::evaluator`); never changes a result. Left out of the
    /// stored config when it is the default, so campaigns stored before it keep their hash.
    #[serde(skip_serializing_if = "EvaluatorConfig::is_default")]
    pub evaluator: EvaluatorConfig,
    /// How often a failed evaluation an evaluator may retry is tried before it becomes a bad
    /// value. Left out of the stored config when it is the default.
    #[serde(skip_serializing_if = "RetryPolicy::is_default")]
    pub retry: RetryPolicy,
}

impl Default for CampaignConfig {
    fn default() -> Self {
        CampaignConfig {
            name: String::new(),
            plant: PlantKind::MixingLayer,
            mixing_layer: MixingLayerConfig::default(),
            rig: RigSettings::default(),
            command: CommandSettings::default(),
            goal: Objective::MaxW,
            inputs: InputConfig::default(),
            t: None,
            settle: None,
            gp: GpConfig::default(),
            references: ReferencesConfig::default(),
            seed: 1,
            parallelism: 0,
            stop: StopRule::default(),
            nonfinite_is_bad: true,
            trace_seconds: 1.0,
            final_statistics: FinalStatistics::default(),
            evaluator: EvaluatorConfig::default(),
            retry: RetryPolicy::default(),
        }
    }
}

pub use crate::validate::Violation;

/// Every violation of a campaign config (never empty when returned as an error).
#[derive(Clone, Debug, PartialEq, Eq, Error, Serialize, Deserialize)]
pub struct Violations(pub Vec<Violation>);

impl fmt::Display for Violations {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        crate::validate::write_list(f, "invalid campaign configuration", &self.0)
    }
}

impl Violations {
    /// The field paths, in order (handy for forms and tests).
    pub fn fields(&self) -> Vec<&str> {
        crate::validate::fields(&self.0)
    }
}

impl CampaignConfig {
    /// Evaluation time T actually used.
    pub fn t_eval(&self) -> f64 {
        self.t.unwrap_or(match self.plant {
            PlantKind::MixingLayer | PlantKind::Rig => crate::analysis::costs::PAPER_T,
            PlantKind::Gmfm => crate::sim::gmfm::GMFM_STEPS as f64 * crate::sim::gmfm::GMFM_DT,
            PlantKind::Lorenz => {
                crate::sim::lorenz::LORENZ_STEPS as f64 * crate::sim::lorenz::LORENZ_DT
            }
            // Validation requires `t` for a command plant.
            PlantKind::Command => 1000.0 * self.command.dt,
        })
    }

    /// The control period: the plant's, or a command plant's `command.dt`.
    pub fn dt(&self) -> f64 {
        match self.plant {
            PlantKind::Command => self.command.dt,
            p => p.dt(),
        }
    }

    /// Whether signals are stored for figures (a command plant's run has no traces here).
    pub fn stores_traces(&self) -> bool {
        self.trace_seconds > 0.0 && self.plant != PlantKind::Command
    }

    /// Settle time actually used.
    pub fn settle_time(&self) -> f64 {
        self.settle.unwrap_or(match self.plant {
            PlantKind::MixingLayer | PlantKind::Rig => crate::analysis::costs::PAPER_SETTLE,
            PlantKind::Gmfm | PlantKind::Lorenz | PlantKind::Command => 0.0,
        })
    }

    /// Every violation, each with its field path and the allowed range.
    pub fn validate(&self) -> Result<(), Violations> {
        let mut c = Check::new();
        if self.name.len() > 200 {
            c.fail(
                "name",
                format!("at most 200 bytes, got {}", self.name.len()),
            );
        }
        let dt = self.dt();
        let ml = self.plant == PlantKind::MixingLayer;
        if self.plant == PlantKind::Command {
            self.validate_command(&mut c);
        }
        if !(1..=MAX_ATTEMPTS).contains(&self.retry.max_attempts) {
            c.fail(
                "retry.max_attempts",
                format!(
                    "must be in [1, {MAX_ATTEMPTS}], got {}",
                    self.retry.max_attempts
                ),
            );
        }
        if let EvaluatorConfig::Slurm(slurm) = &self.evaluator {
            if self.plant == PlantKind::Rig {
                c.fail(
                    "evaluator.kind",
                    "a rig campaign runs its laws on the machine connected to the rig: use \
                     in_process",
                );
            }
            for (field, message) in slurm.violations("evaluator") {
                c.fail(field, message);
            }
        }

        if ml {
            let m = &self.mixing_layer;
            if m.flow.is_empty() || m.flow.len() > MAX_FLOW_CONDITIONS {
                c.fail(
                    "mixing_layer.flow",
                    format!(
                        "must list 1 to {MAX_FLOW_CONDITIONS} flow conditions, got {}",
                        m.flow.len()
                    ),
                );
            }
            for (i, f) in m.flow.iter().enumerate() {
                if let FlowCondition::Custom(cf) = f {
                    let p = format!("mixing_layer.flow[{i}].custom");
                    c.real(&format!("{p}.u1"), cf.u1, 0.0, 50.0, true);
                    if !(cf.u2.is_finite() && cf.u2 >= 0.0 && cf.u2 < cf.u1) {
                        c.fail(
                            format!("{p}.u2"),
                            format!("must be in [0, u1 = {}), got {}", cf.u1, cf.u2),
                        );
                    }
                    c.real(&format!("{p}.theta_mm"), cf.theta_mm, 0.0, 10.0, true);
                }
            }
            c.real("mixing_layer.station_mm", m.station_mm, 0.0, 2000.0, true);
            c.real("mixing_layer.plenum_mbar", m.plenum_mbar, 0.0, 100.0, true);
        }

        let rig = self.plant == PlantKind::Rig;
        if rig {
            let r = &self.rig;
            if r.socket_addr().is_none() {
                c.fail(
                    "rig.addr",
                    format!(
                        "must be an IP:port such as 127.0.0.1:7700, got {:?}",
                        r.addr
                    ),
                );
            }
            if !(1..=60_000).contains(&r.timeout_ms) {
                c.fail(
                    "rig.timeout_ms",
                    format!("must be between 1 and 60000, got {}", r.timeout_ms),
                );
            }
            if !(1..=600_000).contains(&r.handshake_timeout_ms) {
                c.fail(
                    "rig.handshake_timeout_ms",
                    format!(
                        "must be between 1 and 600000, got {}",
                        r.handshake_timeout_ms
                    ),
                );
            }
            if self.parallelism > 1 {
                c.fail(
                    "parallelism",
                    format!(
                        "a rig evaluates one law at a time: 0 or 1, got {}",
                        self.parallelism
                    ),
                );
            }
        }

        match (self.plant, self.goal) {
            (PlantKind::MixingLayer | PlantKind::Rig, Objective::PlantCost) => c.fail(
                "goal",
                "the mixing layer has no own cost: one of max_k, max_w, min_k, min_w",
            ),
            (PlantKind::Command, g) => match (self.command.result, g) {
                (CommandResult::Cost, Objective::PlantCost) => {}
                (CommandResult::Cost, _) => c.fail(
                    "goal",
                    "a command plant that returns a cost is scored by it: plant_cost",
                ),
                (CommandResult::TimeSeries, Objective::PlantCost) => c.fail(
                    "goal",
                    "a command plant that returns a time series is scored on K and W: one of \
                     max_k, max_w, min_k, min_w",
                ),
                (CommandResult::TimeSeries, _) => {}
            },
            (PlantKind::Gmfm | PlantKind::Lorenz, g) if g != Objective::PlantCost => c.fail(
                "goal",
                format!(
                    "the {} plant is scored by its own cost: plant_cost",
                    self.plant.name()
                ),
            ),
            _ => {}
        }

        if let Some(t) = self.t {
            c.real("t", t, dt, MAX_T, false);
        }
        if let Some(s) = self.settle {
            c.real("settle", s, 0.0, MAX_SETTLE, false);
        }

        let nyquist = 0.5 / dt;
        c.real("inputs.tau", self.inputs.tau, dt, 60.0, false);
        if self.inputs.harmonics_hz.len() > MAX_HARMONICS {
            c.fail(
                "inputs.harmonics_hz",
                format!(
                    "at most {MAX_HARMONICS} harmonic inputs, got {}",
                    self.inputs.harmonics_hz.len()
                ),
            );
        }
        for (i, &f) in self.inputs.harmonics_hz.iter().enumerate() {
            c.real(&format!("inputs.harmonics_hz[{i}]"), f, 0.0, nyquist, true);
        }
        if let Some(fc) = self.inputs.filtered_cutoff_hz {
            c.real("inputs.filtered_cutoff_hz", fc, 0.0, nyquist, true);
        }

        // The campaign sets these three itself; a user value would be silently replaced.
        if self.gp.seed != 0 {
            c.fail("gp.seed", "is set by the campaign from `seed`; leave it 0");
        }
        if self.gp.inputs != GpConfig::default().inputs {
            c.fail(
                "gp.inputs",
                "is set by the campaign from `inputs`; leave it out",
            );
        }
        if self.gp.outputs != 1 {
            c.fail("gp.outputs", "the plants have one actuator: must be 1");
        }
        if let Err(e) = self.gp_config().validate() {
            c.extend(e.0);
        }

        let runs = self.references.runs;
        if !(1..=MAX_REFERENCE_RUNS).contains(&runs) {
            c.fail(
                "references.runs",
                format!("must be in 1..={MAX_REFERENCE_RUNS}, got {runs}"),
            );
        }
        match (&self.references.open_loop, ml || rig) {
            (OpenLoopSource::None, _) => {}
            (OpenLoopSource::Map(_), true) if rig => c.fail(
                "references.open_loop",
                "a rig cannot run the simulated open-loop map: use {\"given\": {\"f\", \"dc\"}} \
                 (e.g. from a map measured on the rig) or \"none\"",
            ),
            (_, false) => c.fail(
                "references.open_loop",
                format!(
                    "open-loop on/off forcing exists for the mixing layer only; use \"none\" for {}",
                    self.plant.name()
                ),
            ),
            (OpenLoopSource::Map(g), true) => {
                let p = "references.open_loop.map";
                c.real(&format!("{p}.f_min"), g.f_min, 0.0, MAX_FORCING_HZ, true);
                c.real(&format!("{p}.f_max"), g.f_max, 0.0, MAX_FORCING_HZ, true);
                if g.f_min.is_finite() && g.f_max.is_finite() && g.f_min > g.f_max {
                    c.fail(
                        format!("{p}.f_max"),
                        format!("must be >= f_min = {}, got {}", g.f_min, g.f_max),
                    );
                }
                if !(1..=MAX_MAP_FREQUENCIES).contains(&g.frequencies) {
                    c.fail(
                        format!("{p}.frequencies"),
                        format!(
                            "must be between 1 and {MAX_MAP_FREQUENCIES}, got {}",
                            g.frequencies
                        ),
                    );
                }
                if g.duty_cycles.is_empty() || g.duty_cycles.len() > MAX_MAP_DUTY_CYCLES {
                    c.fail(
                        format!("{p}.duty_cycles"),
                        format!(
                            "must list 1 to {MAX_MAP_DUTY_CYCLES} duty cycles, got {}",
                            g.duty_cycles.len()
                        ),
                    );
                }
                for (i, &d) in g.duty_cycles.iter().enumerate() {
                    if !(d.is_finite() && d > 0.0 && d < 1.0) {
                        c.fail(
                            format!("{p}.duty_cycles[{i}]"),
                            format!("must be in (0, 1), got {d}"),
                        );
                    }
                }
            }
            (OpenLoopSource::Given { f, dc }, true) => {
                c.real("references.open_loop.given.f", *f, 0.0, MAX_FORCING_HZ, true);
                if !(dc.is_finite() && *dc > 0.0 && *dc < 1.0) {
                    c.fail(
                        "references.open_loop.given.dc",
                        format!("must be in (0, 1), got {dc}"),
                    );
                }
            }
        }

        if self.parallelism > MAX_PARALLELISM {
            c.fail(
                "parallelism",
                format!(
                    "must be between 0 (every core) and {MAX_PARALLELISM}, got {}",
                    self.parallelism
                ),
            );
        }
        if let Some(p) = self.stop.patience
            && !(1..=10_000).contains(&p)
        {
            c.fail(
                "stop.patience",
                format!("must be between 1 and 10000, got {p}"),
            );
        }
        c.real(
            "stop.min_improvement",
            self.stop.min_improvement,
            0.0,
            1.0,
            false,
        );
        if let Some(t) = self.stop.target_j
            && !(t.is_finite() && t > 0.0)
        {
            c.fail("stop.target_j", format!("must be finite and > 0, got {t}"));
        }

        let t = self.t_eval();
        if t.is_finite() && (dt..=MAX_T).contains(&t) {
            c.real("trace_seconds", self.trace_seconds, 0.0, t, false);
        }
        let fs = &self.final_statistics;
        if fs.candidates > MAX_FINAL_CANDIDATES {
            c.fail(
                "final_statistics.candidates",
                format!(
                    "must be between 0 and {MAX_FINAL_CANDIDATES}, got {}",
                    fs.candidates
                ),
            );
        }
        if !(1..=MAX_FINAL_EVALUATIONS).contains(&fs.min_evaluations) {
            c.fail(
                "final_statistics.min_evaluations",
                format!(
                    "must be between 1 and {MAX_FINAL_EVALUATIONS}, got {}",
                    fs.min_evaluations
                ),
            );
        }

        c.finish().map_err(Violations)
    }

    /// The reference policy this campaign runs with: the configured one, else the plant's
    /// default (a rig drifts, a simulation is stationary).
    pub fn reference_policy(&self) -> ReferencePolicy {
        match (self.references.policy, self.plant) {
            (Some(p), _) => p,
            (None, PlantKind::Rig) => ReferencePolicy::EveryGeneration,
            (None, _) => ReferencePolicy::Pooled,
        }
    }

    /// This config with every plant default that changes results made explicit, as a campaign
    /// stores it (so a later change of a default cannot change a stored campaign).
    pub fn resolved(&self) -> CampaignConfig {
        let mut c = self.clone();
        c.references.policy = Some(self.reference_policy());
        c
    }

    /// The GP config the engine runs: the user's with the campaign's seed, inputs and one
    /// output filled in.
    pub fn gp_config(&self) -> GpConfig {
        let mut gp = self.gp.clone();
        gp.seed = self.seed;
        gp.outputs = 1;
        gp.inputs = self.inputs.layout(self.n_feedback(), 1);
        gp
    }

    /// Number of feedback sensors the plant gives a law (`S0..`).
    pub fn n_feedback(&self) -> usize {
        match self.plant {
            // Every third of the 21 rake probes (paper §2); a rig must describe the same 7.
            PlantKind::MixingLayer | PlantKind::Rig => 7,
            PlantKind::Gmfm => 4,
            PlantKind::Lorenz => 3,
            PlantKind::Command => self.command.sensors,
        }
    }

    fn validate_command(&self, c: &mut Check) {
        let s = &self.command;
        if s.program.trim().is_empty() {
            c.fail(
                "command.program",
                "the plant program to run: a path or a name in PATH",
            );
        }
        if s.args.len() > 256 {
            c.fail(
                "command.args",
                format!("at most 256 arguments, got {}", s.args.len()),
            );
        }
        c.real(
            "command.timeout_s",
            s.timeout_s,
            0.0,
            MAX_COMMAND_TIMEOUT_S,
            true,
        );
        if !(1..=MAX_COMMAND_SENSORS).contains(&s.sensors) {
            c.fail(
                "command.sensors",
                format!("must be in [1, {MAX_COMMAND_SENSORS}], got {}", s.sensors),
            );
        }
        if s.actuators != 1 {
            c.fail(
                "command.actuators",
                format!(
                    "must be 1 (a campaign breeds one output), got {}",
                    s.actuators
                ),
            );
        }
        c.real("command.dt", s.dt, 0.0, 3600.0, true);
        if s.shared_object && s.linker.trim().is_empty() {
            c.fail(
                "command.linker",
                "the C compiler that links law.so (e.g. cc), since shared_object is on",
            );
        }
        if self.t.is_none() {
            c.fail(
                "t",
                "required for a command plant (the evaluation time in its time unit)",
            );
        }
        if self.references.open_loop != OpenLoopSource::None {
            c.fail(
                "references.open_loop",
                "a command plant has no open-loop reference: none",
            );
        }
    }

    /// Parse a config from JSON text (a file, a REST body), then validate it.
    pub fn from_json(text: &str) -> Result<CampaignConfig, ConfigError> {
        let cfg: CampaignConfig = serde_json::from_str(text).map_err(ConfigError::Parse)?;
        cfg.validate().map_err(ConfigError::Invalid)?;
        Ok(cfg)
    }
}

/// Why a config text was rejected.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("campaign config: {0}")]
    Parse(serde_json::Error),
    #[error("{0}")]
    Invalid(Violations),
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Value, json};

    /// Apply a JSON merge patch (RFC 7386: objects merge, null removes, anything else
    /// replaces) to the default config.
    fn patched(patch: Value) -> Result<CampaignConfig, ConfigError> {
        fn merge(base: &mut Value, patch: Value) {
            match (base, patch) {
                (Value::Object(b), Value::Object(p)) => {
                    for (k, v) in p {
                        if v.is_null() {
                            b.remove(&k);
                        } else {
                            merge(b.entry(k).or_insert(Value::Null), v);
                        }
                    }
                }
                (b, p) => *b = p,
            }
        }
        let mut v = serde_json::to_value(CampaignConfig::default()).unwrap();
        merge(&mut v, patch);
        CampaignConfig::from_json(&v.to_string())
    }

    #[test]
    fn default_is_valid_and_the_standard_experiment() {
        let c = CampaignConfig::default();
        c.validate().unwrap();
        assert_eq!(c.goal, Objective::MaxW);
        assert_eq!(c.t_eval(), 10.0);
        assert_eq!(c.settle_time(), 2.0);
        let gp = c.gp_config();
        assert_eq!(gp.seed, c.seed);
        assert_eq!(gp.inputs.sensors, 7);
        // A rig campaign with a given open-loop forcing.
        let r = CampaignConfig::from_json(
            r#"{"plant": "rig", "rig": {"addr": "10.0.0.5:7700"}, "parallelism": 1,
                "references": {"open_loop": {"given": {"f": 40.0, "dc": 0.5}}}}"#,
        )
        .unwrap();
        assert_eq!(r.rig.socket_addr(), Some("10.0.0.5:7700".parse().unwrap()));
        assert_eq!(r.n_feedback(), 7);
        // A minimal file is enough: everything else defaults.
        let m = CampaignConfig::from_json(r#"{"goal": "max_k", "seed": 9}"#).unwrap();
        assert_eq!(m.goal, Objective::MaxK);
        assert_eq!(m.seed, 9);
    }

    #[test]
    fn bad_configs_are_rejected_with_their_field_paths() {
        let table: Vec<(Value, &[&str])> = vec![
            (
                json!({"mixing_layer": {"flow": []}}),
                &["mixing_layer.flow"],
            ),
            (
                json!({"mixing_layer": {"flow": [{"custom": {"u1": 5.0, "u2": 6.0, "theta_mm": 0.7}}]}}),
                &["mixing_layer.flow[0].custom.u2"],
            ),
            (
                json!({"mixing_layer": {"flow": ["ls", {"custom": {"u1": -1.0, "u2": 0.0, "theta_mm": 0.0}}]}}),
                &[
                    "mixing_layer.flow[1].custom.u1",
                    "mixing_layer.flow[1].custom.u2",
                    "mixing_layer.flow[1].custom.theta_mm",
                ],
            ),
            (
                json!({"mixing_layer": {"station_mm": 0.0}}),
                &["mixing_layer.station_mm"],
            ),
            (
                json!({"mixing_layer": {"plenum_mbar": 1000.0}}),
                &["mixing_layer.plenum_mbar"],
            ),
            (json!({"goal": "plant_cost"}), &["goal"]),
            (
                json!({"plant": "gmfm"}),
                // max_w on the mean-field model, and an open-loop map it cannot run.
                &["goal", "references.open_loop"],
            ),
            (json!({"t": 0.0}), &["t"]),
            (json!({"t": 1e9}), &["t"]),
            (json!({"settle": -1.0}), &["settle"]),
            (json!({"inputs": {"tau": 0.0}}), &["inputs.tau"]),
            (
                json!({"inputs": {"harmonics_hz": [20.0, 900.0]}}),
                &["inputs.harmonics_hz[1]"],
            ),
            (
                json!({"inputs": {"filtered_cutoff_hz": -3.0}}),
                &["inputs.filtered_cutoff_hz"],
            ),
            (json!({"gp": {"seed": 5}}), &["gp.seed"]),
            (json!({"gp": {"outputs": 2}}), &["gp.outputs"]),
            (json!({"gp": {"generations": 0}}), &["gp.generations"]),
            (
                json!({"gp": {"population": {"first": 1000000000, "rest": 100}}}),
                &["gp.population.first"],
            ),
            (
                json!({"references": {"open_loop": {"map": {"f_min": 300.0, "f_max": 10.0}}}}),
                &["references.open_loop.map.f_max"],
            ),
            (
                json!({"references": {"open_loop": {"map": {"frequencies": 0, "duty_cycles": [0.5, 1.0]}}}}),
                &[
                    "references.open_loop.map.frequencies",
                    "references.open_loop.map.duty_cycles[1]",
                ],
            ),
            (
                json!({"references": {"open_loop": {"map": null, "given": {"f": 900.0, "dc": 0.0}}}}),
                &[
                    "references.open_loop.given.f",
                    "references.open_loop.given.dc",
                ],
            ),
            (json!({"parallelism": 100000}), &["parallelism"]),
            (
                // the default open-loop source is the simulated map
                json!({"plant": "rig", "rig": {"addr": "localhost"}, "parallelism": 2}),
                &["rig.addr", "parallelism", "references.open_loop"],
            ),
            (
                json!({"plant": "rig", "rig": {"timeout_ms": 0, "handshake_timeout_ms": 0},
                       "references": {"open_loop": "none"}, "goal": "plant_cost"}),
                &["rig.timeout_ms", "rig.handshake_timeout_ms", "goal"],
            ),
            (json!({"stop": {"patience": 0}}), &["stop.patience"]),
            (json!({"stop": {"target_j": -1.0}}), &["stop.target_j"]),
            (
                json!({"stop": {"min_improvement": 2.0}}),
                &["stop.min_improvement"],
            ),
        ];
        for (patch, expected) in table {
            match patched(patch.clone()) {
                Err(ConfigError::Invalid(v)) => {
                    let mut got = v.fields();
                    got.sort_unstable();
                    got.dedup();
                    let mut want = expected.to_vec();
                    want.sort_unstable();
                    assert_eq!(got, want, "patch {patch}: {v}");
                    // Every message says what is allowed.
                    assert!(v.0.iter().all(|x| !x.message.is_empty()));
                }
                other => panic!("patch {patch} was not rejected as invalid: {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_fields_and_wrong_types_fail_to_parse() {
        for text in [
            r#"{"gaol": "max_w"}"#,
            r#"{"mixing_layer": {"station": 200}}"#,
            r#"{"goal": "max_z"}"#,
            r#"{"plant": "tunnel"}"#,
            r#"{"references": {"open_loop": {"map": {"fmin": 1}}}}"#,
            r#"{"gp": {"populaton": 5}}"#,
            r#"{"seed": -1}"#,
        ] {
            assert!(
                matches!(CampaignConfig::from_json(text), Err(ConfigError::Parse(_))),
                "{text} parsed"
            );
        }
    }

    #[test]
    fn map_grid_is_log_spaced_end_to_end() {
        let f = MapGrid::default().frequency_list();
        assert_eq!(f.len(), 60);
        assert!((f[0] - 1.0).abs() < 1e-12 && (f[59] - 400.0).abs() < 1e-9);
        let r = f[1] / f[0];
        assert!(f.windows(2).all(|w| (w[1] / w[0] - r).abs() < 1e-9));
    }
}
