//! One law, one forcing or the unforced flow on a campaign's plant, as an evaluation of a
//! campaign would run it, with its costs and, on request, its figures. The command line
//! (`mlc law`) and the server (`/laws/run`, the figures routes) both call this, so a number
//! means the same wherever it is shown.
//!
//! The simulation is deterministic: an evaluation stored by a campaign is re-simulated from its
//! (law, config, seed) and gives the stored J, K and W bit for bit ([`evaluation_figures`]
//! checks and says so), which is why the store keeps no large traces. Nothing here writes the
//! store; a rig cannot be re-run, so rig campaigns have no re-simulated figures.

use serde::Serialize;

use crate::analysis::figures::figures as make_figures;
use crate::analysis::{FigureWindow, Figures, RunRecord};
use crate::gp::{Expr, Interpreter};
use crate::jit::Compiler;
use crate::law::Law;
use crate::plant::{PLENUM_AUX, Plant};
use crate::rt::EpisodeStatus;
use crate::sim::mixing_layer::{NP, SUBSTEPS};
use crate::sim::openloop::Forcing;
use crate::store::{EvaluationRow, Store};

use super::config::{CampaignConfig, FlowCondition, Objective, PlantKind};
use super::evaluate::{ConstantLaw, Outcome, Recorded, UnforcedCosts, Worker};
use super::plants;
use super::{CampaignError, PlantError};

/// One law on a campaign's plant.
#[derive(Clone, Debug)]
pub struct LawRunRequest {
    /// The plant, its flow conditions, T, settle, inputs and goal (the GP part is not used).
    pub config: CampaignConfig,
    /// The law in LISP over the config's inputs (`S0..`, `H0..`, ...), run exactly as written.
    pub lisp: String,
    /// The noise seed of the law's run and of its unforced reference run.
    pub seed: u64,
    /// Run the reference interpreter instead of the JIT (the same numbers, slower).
    pub interpreter: bool,
    /// Make the figures (of the first flow condition) over this window.
    pub figures: Option<FigureWindow>,
}

/// One flow condition of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConditionReport {
    /// The mixing layer's flow condition; `None` for the verification plants.
    pub flow: Option<FlowCondition>,
    pub j_k: f64,
    pub j_w: f64,
    pub k: f64,
    pub w: f64,
    /// K and W of the unforced run with the same seed (the normalisation).
    pub k_u: f64,
    pub w_u: f64,
    pub c_mu: f64,
    pub duty: f64,
    pub dominant_hz: f64,
    /// `<u'^2>` per cost probe.
    pub profile: Vec<f64>,
    /// The plant's own cost (verification plants).
    pub own_cost: f64,
    /// Ticks on which the law's output was not finite (the safe command was sent).
    pub nonfinite: u64,
    pub valid: bool,
    pub status: EpisodeStatus,
}

/// What [`run_law`] measured: the goal's J over the conditions, as a campaign would score the
/// law against an unforced run of the same seed, and each condition's numbers.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LawReport {
    pub lisp: String,
    pub infix: String,
    /// 16 hex digits, as the store's seeds (JSON numbers lose bits above 2^53).
    #[serde(with = "crate::store::hex_u64")]
    pub seed: u64,
    pub goal: Objective,
    /// The goal's figure of merit, averaged over the conditions.
    pub j: f64,
    /// What GP would be told (`BAD_COST` for a bad value).
    pub cost: f64,
    pub bad: bool,
    pub settle_s: f64,
    pub t_s: f64,
    pub conditions: Vec<ConditionReport>,
    /// Figures of the first condition, when asked for.
    pub figures: Option<Figures>,
}

/// Run one law as written on the config's plant (every flow condition) with `seed`,
/// normalised by an unforced run with the same seed.
pub fn run_law(req: &LawRunRequest) -> Result<LawReport, CampaignError> {
    let cfg = &req.config;
    cfg.validate()?;
    simulated(cfg)?;
    let layout = cfg.gp_config().inputs;
    let expr = Expr::parse_with_layout(&req.lisp, &layout)?;
    let law: Box<dyn Law> = if req.interpreter {
        Box::new(Interpreter::new(&expr, &layout)?)
    } else {
        Box::new(Compiler::new()?.compile(&expr, &layout)?)
    };
    let mut worker = Worker::new(cfg, req.figures.is_some())?;
    let zero = ConstantLaw {
        n_inputs: layout.len(),
        value: 0.0,
    };
    let unforced = worker.unforced(&zero, req.seed)?;
    let (outcome, runs) = worker.evaluate_recorded(law.as_ref(), req.seed, &unforced)?;
    let figures = match (req.figures, runs.first()) {
        (Some(w), Some(r)) => Some(figures_of(r, w)?),
        _ => None,
    };
    Ok(LawReport {
        lisp: req.lisp.clone(),
        infix: expr.to_infix(),
        seed: req.seed,
        goal: cfg.goal,
        j: outcome.j,
        cost: outcome.cost,
        bad: outcome.bad,
        settle_s: cfg.settle_time(),
        t_s: cfg.t_eval(),
        conditions: runs
            .iter()
            .zip(&unforced)
            .enumerate()
            .map(|(c, (r, u))| condition_report(cfg, c, r, u))
            .collect(),
        figures,
    })
}

fn condition_report(
    cfg: &CampaignConfig,
    condition: usize,
    r: &Recorded,
    u: &UnforcedCosts,
) -> ConditionReport {
    let costs = r.episode.costs.as_ref();
    ConditionReport {
        flow: match cfg.plant {
            PlantKind::MixingLayer => cfg.mixing_layer.flow.get(condition).copied(),
            _ => None,
        },
        j_k: crate::analysis::j_k(r.raw.k, u.k),
        j_w: crate::analysis::j_w(r.raw.w, u.w),
        k: r.raw.k,
        w: r.raw.w,
        k_u: u.k,
        w_u: u.w,
        c_mu: r.raw.c_mu,
        duty: r.raw.duty,
        dominant_hz: r.raw.dominant_hz,
        profile: costs.map_or_else(Vec::new, |c| c.profile.clone()),
        own_cost: r.raw.own,
        nonfinite: r.episode.counters.nonfinite,
        valid: r.episode.valid,
        status: r.episode.status,
    }
}

/// A stored evaluation run again: the stored row, what the re-run measured, whether the two
/// agree bit for bit, and the figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvaluationFigures {
    pub campaign_id: i64,
    pub lisp: String,
    pub stored: EvaluationRow,
    pub recomputed: Recomputed,
    /// True when the re-run's cost, J, K and W equal the stored ones bit for bit (NaN as NaN).
    pub identical: bool,
    pub figures: Figures,
}

/// The numbers a re-run measured.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Recomputed {
    pub cost: f64,
    pub j: f64,
    pub k: f64,
    pub w: f64,
}

impl From<&Outcome> for Recomputed {
    fn from(o: &Outcome) -> Self {
        Recomputed {
            cost: o.cost,
            j: o.j,
            k: o.k,
            w: o.w,
        }
    }
}

fn same_bits(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// The config a stored campaign ran with.
fn stored_config(store: &Store, campaign: i64) -> Result<CampaignConfig, CampaignError> {
    let row = store
        .campaign(campaign)?
        .ok_or(CampaignError::NoCampaign(campaign))?;
    serde_json::from_str(&row.config_json).map_err(|e| CampaignError::StoredConfig {
        id: campaign,
        source: e,
    })
}

fn simulated(cfg: &CampaignConfig) -> Result<(), CampaignError> {
    if cfg.plant == PlantKind::Rig {
        return Err(CampaignError::NotSimulated(
            "a rig's runs cannot be re-run here: its laws run only inside its campaign",
        ));
    }
    Ok(())
}

fn not_found(what: String) -> CampaignError {
    CampaignError::NotFound(what)
}

/// Re-simulate evaluation (generation, slot, repetition) of a stored campaign and make its
/// figures (first flow condition). J is normalised by the generation's unforced estimate as
/// recomputed from the stored reference runs (for a campaign stored before they were kept:
/// re-measured with the generation's reference seed), so exactly as it was. The final
/// statistics' evaluations (after the last generation) use the last generation's.
pub fn evaluation_figures(
    store: &Store,
    campaign: i64,
    generation: u32,
    slot: u32,
    repetition: u32,
    window: FigureWindow,
) -> Result<EvaluationFigures, CampaignError> {
    let cfg = stored_config(store, campaign)?;
    simulated(&cfg)?;
    let row = store
        .evaluations_in_generation(campaign, generation)?
        .into_iter()
        .find(|e| e.slot == slot && e.repetition == repetition)
        .ok_or_else(|| {
            not_found(format!(
                "campaign {campaign} has no evaluation (generation {generation}, slot {slot}, \
                 repetition {repetition})"
            ))
        })?;
    let individual = store
        .individual(campaign, row.individual)?
        .ok_or(CampaignError::Internal(
            "an evaluation without its individual",
        ))?;
    let ref_generation = if slot >= super::evaluate::FINAL_SLOT {
        generation.saturating_sub(1)
    } else {
        generation
    };
    let reference = store.generation(campaign, ref_generation)?.ok_or_else(|| {
        not_found(format!(
            "campaign {campaign} has no references for generation {ref_generation}"
        ))
    })?;
    let layout = cfg.gp_config().inputs;
    let expr = Expr::parse_with_layout(&individual.lisp, &layout)?;
    let law = Compiler::new()?.compile(&expr, &layout)?;
    let mut worker = Worker::new(&cfg, true)?;
    let zero = ConstantLaw {
        n_inputs: layout.len(),
        value: 0.0,
    };
    let unforced =
        match super::run::stored_unforced_estimate(store, campaign, &cfg, ref_generation)? {
            Some(u) => u,
            None => worker.unforced(&zero, reference.unforced.seed)?,
        };
    let (outcome, runs) = worker.evaluate_recorded(&law, row.seed, &unforced)?;
    let first = runs
        .first()
        .ok_or(CampaignError::Internal("a worker without a plant"))?;
    let identical = same_bits(outcome.cost, row.cost)
        && same_bits(outcome.j, row.j)
        && same_bits(outcome.k, row.k)
        && same_bits(outcome.w, row.w);
    Ok(EvaluationFigures {
        campaign_id: campaign,
        lisp: individual.lisp,
        recomputed: Recomputed::from(&outcome),
        identical,
        figures: figures_of(first, window)?,
        stored: row,
    })
}

/// Which reference of a generation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceKind {
    Unforced,
    OpenLoop,
}

/// A generation's reference run again, with its figures (first flow condition).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReferenceFigures {
    pub campaign_id: i64,
    pub generation: u32,
    pub which: ReferenceKind,
    /// 16 hex digits, as the store's seeds (JSON numbers lose bits above 2^53).
    #[serde(with = "crate::store::hex_u64")]
    pub seed: u64,
    /// The open-loop forcing (Hz, duty cycle), for the open-loop reference.
    pub forcing: Option<(f64, f64)>,
    /// K and W of the re-run, and whether they equal the stored reference's bit for bit.
    pub k: f64,
    pub w: f64,
    pub identical: bool,
    pub figures: Figures,
}

/// Re-run generation `generation`'s unforced or open-loop reference of a stored campaign.
pub fn reference_figures(
    store: &Store,
    campaign: i64,
    generation: u32,
    which: ReferenceKind,
    window: FigureWindow,
) -> Result<ReferenceFigures, CampaignError> {
    let cfg = stored_config(store, campaign)?;
    simulated(&cfg)?;
    let row = store.generation(campaign, generation)?.ok_or_else(|| {
        not_found(format!(
            "campaign {campaign} has no references for generation {generation}"
        ))
    })?;
    match which {
        ReferenceKind::Unforced => {
            // The generation's first unforced run (its seed is the row's): compared with that
            // stored run, or with the row for a campaign stored before the runs were kept (the
            // row was then that one run). Either averages over conditions: with one it is the
            // run's own.
            let seed = row.unforced.seed;
            let (k, w, figures) = unforced_figures(&cfg, seed, window)?;
            let runs = store.reference_runs(campaign)?;
            let stored = runs
                .iter()
                .find(|r| r.seed == seed && r.condition == 0)
                .map_or((row.unforced.k, row.unforced.w), |r| (r.k, r.w));
            Ok(ReferenceFigures {
                campaign_id: campaign,
                generation,
                which,
                seed,
                forcing: None,
                identical: plants::n_conditions(&cfg) == 1
                    && same_bits(k, stored.0)
                    && same_bits(w, stored.1),
                k,
                w,
                figures,
            })
        }
        ReferenceKind::OpenLoop => {
            let o = row.open_loop.ok_or_else(|| {
                not_found(format!(
                    "campaign {campaign} has no open-loop reference in generation {generation}"
                ))
            })?;
            let seed = o.measured.seed;
            let (k, w, figures) = open_loop_figures(&cfg, o.f, o.dc, seed, window)?;
            Ok(ReferenceFigures {
                campaign_id: campaign,
                generation,
                which,
                seed,
                forcing: Some((o.f, o.dc)),
                identical: plants::n_conditions(&cfg) == 1
                    && same_bits(k, o.measured.k)
                    && same_bits(w, o.measured.w),
                k,
                w,
                figures,
            })
        }
    }
}

/// K, W and the figures of the unforced flow (jets off) on the config's first condition.
pub fn unforced_figures(
    cfg: &CampaignConfig,
    seed: u64,
    window: FigureWindow,
) -> Result<(f64, f64, Figures), CampaignError> {
    simulated(cfg)?;
    let mut worker = Worker::new(cfg, true)?;
    let zero = ConstantLaw {
        n_inputs: cfg.gp_config().inputs.len(),
        value: 0.0,
    };
    let (_, runs) = worker.evaluate_recorded(&zero, seed, &[])?;
    let first = runs
        .first()
        .ok_or(CampaignError::Internal("a worker without a plant"))?;
    Ok((first.raw.k, first.raw.w, figures_of(first, window)?))
}

/// K, W and the figures of periodic forcing (f Hz, duty cycle dc) on the config's first
/// condition, stepped as the campaign's open-loop reference is (the exact on-fraction of every
/// valve sub-step), so its K and W are the reference's.
pub fn open_loop_figures(
    cfg: &CampaignConfig,
    f: f64,
    dc: f64,
    seed: u64,
    window: FigureWindow,
) -> Result<(f64, f64, Figures), CampaignError> {
    if cfg.plant != PlantKind::MixingLayer {
        return Err(CampaignError::NotSimulated(
            "open-loop forcing is simulated on the mixing layer only",
        ));
    }
    let mut plant = plants::mixing_layer(cfg, 0)?;
    let forcing = Forcing::Periodic { f, dc };
    forcing.validate().map_err(PlantError::from)?;
    let spec = crate::analysis::CostSpec {
        dt: cfg.plant.dt(),
        tau: cfg.inputs.tau,
        settle: cfg.settle_time(),
        t_eval: cfg.t_eval(),
    };
    let (total, settle) = (spec.total_ticks(), spec.settle_ticks());
    let mut s = [0.0; NP];
    plant.reset(seed, &mut s).map_err(PlantError::from)?;
    let mut sensors = Vec::with_capacity((total + 1) * NP);
    sensors.extend_from_slice(&s);
    let mut frac = [0.0; SUBSTEPS];
    let eval = total - settle;
    let (mut actuation, mut plenum) = (Vec::with_capacity(eval), Vec::with_capacity(eval));
    let mut mdot = 0.0;
    for tick in 0..total {
        forcing.fractions(tick, spec.dt, &mut frac);
        plant.step_fractions(&frac, &mut s);
        sensors.extend_from_slice(&s);
        if tick >= settle {
            mdot += plant.mass_flow();
            actuation.push(frac.iter().sum::<f64>() / SUBSTEPS as f64);
            plenum.push(plant.plenum_pressure() / 100.0);
        }
    }
    let probes: Vec<usize> = (0..NP).collect();
    let rec = RunRecord {
        spec,
        n_sensors: NP,
        sensors: &sensors,
        probes: &probes,
        // The open-loop run scores with a fresh accumulator, as `sim::openloop` does.
        primed: false,
        actuation: &actuation,
        plenum: Some((&plenum, "mbar")),
        c_mu: Some(plant.c_mu_of(mdot / eval.max(1) as f64)),
    };
    let mut fig = make_figures(&rec, window).map_err(PlantError::from)?;
    // The on-fraction per tick is the command here: its duty is the mean fraction.
    fig.duty = actuation.iter().sum::<f64>() / eval.max(1) as f64;
    let costs =
        crate::analysis::costs_of_record(&sensors[NP..], NP, spec).map_err(PlantError::from)?;
    Ok((costs.k, costs.w, fig))
}

/// The figures of one recorded condition.
fn figures_of(r: &Recorded, window: FigureWindow) -> Result<Figures, CampaignError> {
    let traces = r.episode.traces.as_ref().ok_or(CampaignError::Internal(
        "figures asked of a run without traces",
    ))?;
    let n_aux = r.aux_names.len();
    let plenum: Option<Vec<f64>> = r.aux_names.iter().position(|n| *n == PLENUM_AUX).map(|i| {
        r.episode
            .aux
            .iter()
            .skip(i)
            .step_by(n_aux.max(1))
            .copied()
            .collect()
    });
    // The first actuator's command (the paper's plant has one).
    let n_a = traces.n_actuators.max(1);
    let actuation: Vec<f64> = r.episode.actuation.iter().step_by(n_a).copied().collect();
    let rec = RunRecord {
        spec: r.spec,
        n_sensors: traces.n_sensors,
        sensors: &traces.sensors,
        probes: &r.probes,
        primed: r.primed,
        actuation: &actuation,
        plenum: plenum.as_deref().map(|p| (p, "mbar")),
        c_mu: Some(r.raw.c_mu),
    };
    Ok(make_figures(&rec, window).map_err(PlantError::from)?)
}
