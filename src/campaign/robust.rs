//! Robustness (paper §5): a law or a periodic forcing found in one flow condition, run in others
//! (e.g. trained at low speed, tested at high speed), each condition with the same number of
//! evaluations, and J reported in each with its mean and rms, and their average `<J>`.
//!
//! Every condition's J is normalised by a pooled unforced reference of that condition: the mean
//! K and W of as many unforced runs as there are evaluations, with their standard error, so the
//! reference's own noise is stated beside the J it normalises (one unforced run scatters by a
//! few per cent). Seeds derive from (seed, condition-independent index), so the law and the
//! forcing see the same noise realisations and a report is reproducible. A caller may watch the
//! runs and stop a study early ([`Observer`]). Nothing here writes the store.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::Serialize;

use crate::gp::random::{Purpose, derive_seed};
use crate::gp::{Expr, Interpreter};
use crate::law::Law;
use crate::store::Store;

use super::config::{CampaignConfig, FlowCondition, OpenLoopSource, PlantKind};
use super::evaluate::{ConstantLaw, Outcome, UnforcedCosts, Worker};
use super::open_loop_reference;
use super::summary::{mean_rms, summary};
use super::{CampaignError, WorkerError};

/// Seed tags of the robustness runs (disjoint from the campaign's own tags).
const TAG_ROBUST_LAW: u64 = u64::MAX - 10;
const TAG_ROBUST_REFERENCE: u64 = u64::MAX - 11;

/// Most evaluations per condition (each is one settle + T run).
pub const MAX_EVALUATIONS: usize = 1000;

/// What is run in every condition.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Subject {
    /// A law in LISP over the config's inputs, run as written.
    Law { lisp: String },
    /// Periodic on/off forcing (Hz, duty cycle), stepped as the open-loop reference is.
    Forcing { f: f64, dc: f64 },
}

/// One robustness study: `subject` in every flow condition of `config.mixing_layer.flow`.
#[derive(Clone, Debug)]
pub struct RobustRequest {
    /// The plant (mixing layer), station, goal, inputs, T and settle; its flow list is the set of
    /// conditions (the first is the training condition by convention).
    pub config: CampaignConfig,
    pub subject: Subject,
    /// Evaluations per condition (and unforced runs pooled for its reference).
    pub evaluations: usize,
    pub seed: u64,
}

/// The pooled unforced reference of one condition.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PooledReference {
    pub runs: usize,
    pub k_u: f64,
    pub w_u: f64,
    /// Standard errors of the two means (rms / sqrt(runs)).
    pub k_u_se: f64,
    pub w_u_se: f64,
}

/// One condition's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ConditionResult {
    pub flow: FlowCondition,
    /// Mean and rms of the goal's J over the good evaluations.
    pub j_mean: f64,
    pub j_rms: f64,
    /// The relative standard error the pooled reference puts on every J of this condition.
    pub reference_rel_se: f64,
    pub evaluations: usize,
    pub bad: usize,
    /// Every evaluation's J, in seed order.
    pub j: Vec<f64>,
    pub reference: PooledReference,
}

/// The whole study.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobustReport {
    pub subject: Subject,
    pub goal: super::Objective,
    pub station_mm: f64,
    pub seed: u64,
    pub conditions: Vec<ConditionResult>,
    /// `<J>`: the mean over the conditions of each condition's mean J.
    pub mean_j: f64,
}

fn single_condition(cfg: &CampaignConfig, flow: FlowCondition) -> CampaignConfig {
    let mut c = cfg.clone();
    c.mixing_layer.flow = vec![flow];
    // The robustness runs are their own references; no map is run.
    c.references.open_loop = OpenLoopSource::None;
    c
}

/// Runs of one study: an unforced run and a run of the subject per evaluation and condition.
pub fn runs_of(req: &RobustRequest) -> usize {
    2 * req.evaluations * req.config.mixing_layer.flow.len()
}

/// Run `req.subject` in every condition.
pub fn robustness(req: &RobustRequest) -> Result<RobustReport, CampaignError> {
    robustness_observed(req, &Observer::silent())
}

/// Who watches a study: `progress(done, total)` after every run (from worker threads), and a
/// flag that ends it early (the study then fails with [`stopped`]).
pub struct Observer<'a> {
    pub progress: &'a (dyn Fn(usize, usize) + Sync),
    pub stop: &'a AtomicBool,
    /// Runs done before this study and runs in all (several studies reported as one).
    pub offset: usize,
    pub total: Option<usize>,
}

impl Observer<'_> {
    pub fn silent() -> Observer<'static> {
        static NEVER: AtomicBool = AtomicBool::new(false);
        fn nothing(_: usize, _: usize) {}
        Observer {
            progress: &nothing,
            stop: &NEVER,
            offset: 0,
            total: None,
        }
    }
}

/// The error of a study ended by its observer's stop flag.
pub fn stopped() -> CampaignError {
    CampaignError::Conflict("the robustness study was stopped".into())
}

/// [`robustness`] with progress and an early stop.
pub fn robustness_observed(
    req: &RobustRequest,
    obs: &Observer<'_>,
) -> Result<RobustReport, CampaignError> {
    let cfg = &req.config;
    cfg.validate()?;
    if cfg.plant != PlantKind::MixingLayer {
        return Err(CampaignError::NotSimulated(
            "robustness runs the simulated mixing layer in several flow conditions",
        ));
    }
    if cfg.goal.goal().is_none() {
        return Err(CampaignError::NotSimulated(
            "robustness needs a K or W goal (max_k, max_w, min_k, min_w)",
        ));
    }
    if !(1..=MAX_EVALUATIONS).contains(&req.evaluations) {
        return Err(CampaignError::Config(super::Violations(vec![
            super::Violation {
                field: "evaluations".into(),
                message: format!("must be in [1, {MAX_EVALUATIONS}], got {}", req.evaluations),
            },
        ])));
    }
    let layout = cfg.gp_config().inputs;
    let expr = match &req.subject {
        Subject::Law { lisp } => Some(Expr::parse_with_layout(lisp, &layout)?),
        Subject::Forcing { .. } => None,
    };
    let seeds: Vec<(u64, u64)> = (0..req.evaluations as u64)
        .map(|i| {
            (
                derive_seed(req.seed, Purpose::Evaluation, &[TAG_ROBUST_REFERENCE, i]),
                derive_seed(req.seed, Purpose::Evaluation, &[TAG_ROBUST_LAW, i]),
            )
        })
        .collect();
    let done = AtomicUsize::new(obs.offset);
    let total = obs.total.unwrap_or(obs.offset + runs_of(req));
    // Checked before every run and counted after it.
    let step = || -> Result<(), CampaignError> {
        if obs.stop.load(Ordering::Relaxed) {
            return Err(stopped());
        }
        Ok(())
    };
    let ran = || (obs.progress)(done.fetch_add(1, Ordering::Relaxed) + 1, total);
    let mut conditions = Vec::with_capacity(cfg.mixing_layer.flow.len());
    for &flow in &cfg.mixing_layer.flow {
        let one = single_condition(cfg, flow);
        let zero = ConstantLaw {
            n_inputs: layout.len(),
            value: 0.0,
        };
        // Unforced runs and evaluations of this condition, in parallel (one worker per task
        // chunk: a worker builds its plant once).
        let unforced: Vec<UnforcedCosts> = seeds
            .par_iter()
            .map_init(
                || Worker::new(&one, false).map_err(Arc::new),
                |w, &(s, _)| -> Result<UnforcedCosts, CampaignError> {
                    step()?;
                    let w = w.as_mut().map_err(|e| WorkerError::Setup(e.clone()))?;
                    let u = w
                        .unforced(&zero, s)?
                        .into_iter()
                        .next()
                        .ok_or(CampaignError::Internal("a worker without a plant"))?;
                    ran();
                    Ok(u)
                },
            )
            .collect::<Result<_, _>>()?;
        let reference = pool(&unforced);
        let pooled = [UnforcedCosts {
            k: reference.k_u,
            w: reference.w_u,
            own: f64::NAN,
        }];
        let outcomes: Vec<Outcome> = match (&req.subject, &expr) {
            (Subject::Law { .. }, Some(expr)) => seeds
                .par_iter()
                .map_init(
                    || -> Result<_, Arc<CampaignError>> {
                        let w = Worker::new(&one, false)?;
                        // Each thread its own law: the reference interpreter is the JIT's
                        // bit-identical twin and needs no code memory per thread.
                        let law = Interpreter::new(expr, &layout).map_err(CampaignError::from)?;
                        Ok((w, law))
                    },
                    |state, &(_, s)| -> Result<Outcome, CampaignError> {
                        step()?;
                        let (w, law) = state.as_mut().map_err(|e| WorkerError::Setup(e.clone()))?;
                        let o = w.evaluate(law as &dyn Law, s, &pooled)?;
                        ran();
                        Ok(o)
                    },
                )
                .collect::<Result<_, _>>()?,
            (&Subject::Forcing { f, dc }, _) => seeds
                .par_iter()
                .map(|&(_, s)| -> Result<Outcome, CampaignError> {
                    step()?;
                    let o = open_loop_reference::measure(&one, f, dc, s, &pooled)?;
                    ran();
                    Ok(o)
                })
                .collect::<Result<_, _>>()?,
            (Subject::Law { .. }, None) => {
                return Err(CampaignError::Internal("a law without its expression"));
            }
        };
        let j: Vec<f64> = outcomes.iter().map(|o| o.j).collect();
        let good: Vec<f64> = outcomes.iter().filter(|o| !o.bad).map(|o| o.j).collect();
        let (j_mean, j_rms) = mean_rms(good.iter().copied());
        let reference_rel_se = match cfg.goal.goal() {
            Some(crate::analysis::Goal::MaxK | crate::analysis::Goal::MinK) => {
                reference.k_u_se / reference.k_u
            }
            _ => reference.w_u_se / reference.w_u,
        };
        conditions.push(ConditionResult {
            flow,
            j_mean,
            j_rms,
            reference_rel_se,
            evaluations: outcomes.len(),
            bad: outcomes.len() - good.len(),
            j,
            reference,
        });
    }
    let mean_j = conditions.iter().map(|c| c.j_mean).sum::<f64>() / conditions.len() as f64;
    Ok(RobustReport {
        subject: req.subject.clone(),
        goal: cfg.goal,
        station_mm: cfg.mixing_layer.station_mm,
        seed: req.seed,
        conditions,
        mean_j,
    })
}

/// Mean K and W of the unforced runs with their standard errors.
fn pool(runs: &[UnforcedCosts]) -> PooledReference {
    let (k, k_rms) = mean_rms(runs.iter().map(|u| u.k));
    let (w, w_rms) = mean_rms(runs.iter().map(|u| u.w));
    let n = runs.len().max(1) as f64;
    PooledReference {
        runs: runs.len(),
        k_u: k,
        w_u: w,
        k_u_se: k_rms / n.sqrt(),
        w_u_se: w_rms / n.sqrt(),
    }
}

/// A stored campaign's best law and its open-loop reference forcing, each run in the
/// campaign's own conditions followed by `test` ones.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignRobustness {
    pub campaign_id: i64,
    pub best_law: RobustReport,
    pub open_loop: Option<RobustReport>,
}

/// Robustness of campaign `id`'s best law and open-loop reference, trained in the campaign's
/// conditions and tested in `test` (appended to them).
pub fn campaign_robustness(
    store: &Store,
    id: i64,
    test: &[FlowCondition],
    evaluations: usize,
    seed: u64,
) -> Result<CampaignRobustness, CampaignError> {
    campaign_robustness_observed(store, id, test, evaluations, seed, &Observer::silent())
}

/// [`campaign_robustness`] with progress over both studies and an early stop.
pub fn campaign_robustness_observed(
    store: &Store,
    id: i64,
    test: &[FlowCondition],
    evaluations: usize,
    seed: u64,
    obs: &Observer<'_>,
) -> Result<CampaignRobustness, CampaignError> {
    let row = store.campaign(id)?.ok_or(CampaignError::NoCampaign(id))?;
    let mut cfg: CampaignConfig = serde_json::from_str(&row.config_json)
        .map_err(|e| CampaignError::StoredConfig { id, source: e })?;
    let s = summary(store, id, std::time::Duration::ZERO)?;
    for f in test {
        if !cfg.mixing_layer.flow.contains(f) {
            cfg.mixing_layer.flow.push(*f);
        }
    }
    let request = |subject| RobustRequest {
        config: cfg.clone(),
        subject,
        evaluations,
        seed,
    };
    let law = request(Subject::Law {
        lisp: s.best.lisp.clone(),
    });
    let forcing = s
        .open_loop
        .map(|o| request(Subject::Forcing { f: o.f, dc: o.dc }));
    let per_study = runs_of(&law);
    let total = per_study * if forcing.is_some() { 2 } else { 1 };
    let observe = |offset| Observer {
        progress: obs.progress,
        stop: obs.stop,
        offset: obs.offset + offset,
        total: Some(obs.total.unwrap_or(obs.offset + total)),
    };
    Ok(CampaignRobustness {
        campaign_id: id,
        best_law: robustness_observed(&law, &observe(0))?,
        open_loop: forcing
            .map(|r| robustness_observed(&r, &observe(per_study)))
            .transpose()?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooling_averages_and_states_the_standard_error() {
        let u = |k, w| UnforcedCosts {
            k,
            w,
            own: f64::NAN,
        };
        let p = pool(&[u(1.0, 4.0), u(3.0, 4.0), u(2.0, 4.0), u(2.0, 4.0)]);
        assert_eq!((p.runs, p.k_u, p.w_u), (4, 2.0, 4.0));
        // Population rms of {1, 3, 2, 2} is sqrt(0.5); over sqrt(4).
        assert!((p.k_u_se - 0.5f64.sqrt() / 2.0).abs() < 1e-15);
        assert_eq!(p.w_u_se, 0.0);
    }
}
