//! The end-of-campaign summary (the paper's Table 3 columns), computed from the store alone so
//! it is the same for a campaign that just finished, one resumed after a crash, and one read
//! back later. It never runs anything.

use std::time::Duration;

use serde::Serialize;

use crate::gp::Expr;
use crate::store::Store;

use super::CampaignError;

/// The best law of a campaign and the statistics of all its evaluations.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BestSummary {
    pub lisp: String,
    pub infix: String,
    /// The campaign's J of this law: the mean over all its evaluations when the final
    /// statistics chose it (`chosen_by: "mean"`), else the estimator's J of the last generation
    /// (cumulative mean of the costs, as GP ranked it).
    pub j: f64,
    /// `"mean"` (the best mean J among the final candidates) or `"estimator"` (no final
    /// statistics: the last generation's best as GP ranked it).
    pub chosen_by: &'static str,
    /// Mean of J over every good evaluation of this law (all generations).
    pub j_mean: f64,
    /// Standard deviation of those J about their mean (the paper's "rms").
    pub j_rms: f64,
    /// Standard error of `j_mean`: the evaluations' own (`j_rms / sqrt(n)`) and the unforced
    /// reference's relative standard error, added in quadrature, so it is never smaller than
    /// the reference's. NaN while the reference's scatter is unknown (one unforced run in all).
    pub j_se: f64,
    pub evaluations: usize,
}

/// One candidate of the final statistics.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CandidateSummary {
    pub lisp: String,
    pub j_mean: f64,
    pub j_rms: f64,
    /// Good evaluations (bad values are not in the mean).
    pub evaluations: usize,
}

/// The open-loop reference: its forcing and J over every generation's re-measurement.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OpenLoopSummary {
    pub f: f64,
    pub dc: f64,
    /// J at the first measurement (generation 1).
    pub j: f64,
    pub j_mean: f64,
    pub j_rms: f64,
    /// Standard error of `j_mean`, the reference's included (as [`BestSummary::j_se`]).
    pub j_se: f64,
    /// Measurements the mean and rms run over (one per generation).
    pub evaluations: usize,
}

/// The unforced reference that the final J are normalised by (the last generation's estimate).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReferenceSummary {
    /// `"every_generation"`, `"once"` or `"pooled"`.
    pub policy: &'static str,
    /// Unforced runs per measurement.
    pub runs_per_measurement: usize,
    /// Unforced runs the estimate averages.
    pub runs: u32,
    pub k: f64,
    pub w: f64,
    pub k_se: f64,
    pub w_se: f64,
    /// Relative standard error of the goal's reference quantity (W_u for the W goals, K_u for
    /// the K goals; 0 for a plant's own cost, which no reference normalises).
    pub rel_se: f64,
    /// Relative sample standard deviation of one unforced run over every run of the campaign
    /// (what one reference run is worth; NaN below two runs).
    pub single_run_rel_sd: f64,
}

/// `{"campaign_id", "best": {..}, "open_loop": {..} | null, "dominant_hz", "duty", "c_mu",
/// "wall_s"}`: the JSON the CLI prints with `--json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub campaign_id: i64,
    pub best: BestSummary,
    pub open_loop: Option<OpenLoopSummary>,
    pub reference: ReferenceSummary,
    /// The final statistics' candidates, best mean first (empty without final statistics).
    pub candidates: Vec<CandidateSummary>,
    /// Dominant actuation frequency of the best law (mean over its evaluations), Hz.
    pub dominant_hz: f64,
    /// Duty cycle of the best law (mean over its evaluations).
    pub duty: f64,
    /// Momentum coefficient of the best law (mean over its evaluations).
    pub c_mu: f64,
    /// Wall time of this run (a resumed run counts from its restart).
    pub wall_s: f64,
}

/// Mean and standard deviation of the finite values.
pub fn mean_rms(xs: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = xs.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

fn mean(xs: impl IntoIterator<Item = f64>) -> f64 {
    mean_rms(xs).0
}

/// The summary of campaign `id` from its stored rows (its last complete generation's best).
pub fn summary(store: &Store, id: i64, wall: Duration) -> Result<Summary, CampaignError> {
    let gens = store.generations(id)?;
    let last = gens
        .iter()
        .rev()
        .find(|g| g.complete)
        .ok_or(CampaignError::NothingYet(id))?;
    let cfg = store
        .campaign(id)?
        .and_then(|c| serde_json::from_str::<super::CampaignConfig>(&c.config_json).ok())
        .ok_or(CampaignError::Internal("campaign config unreadable"))?;
    let is_max = cfg.goal.is_max();
    let reference = reference_summary(store, id, &cfg, last)?;
    let with_reference = |j_mean: f64, j_rms: f64, n: usize| {
        let own = j_rms / (n as f64).sqrt();
        let refs = j_mean * reference.rel_se;
        own.hypot(refs)
    };
    // The final statistics' candidates: the individuals re-evaluated after the last generation.
    let mut candidates: Vec<(u64, CandidateSummary)> = Vec::new();
    for e in store.evaluations_in_generation(id, last.generation + 1)? {
        if e.slot < super::evaluate::FINAL_SLOT
            || candidates.iter().any(|(h, _)| *h == e.individual)
        {
            continue;
        }
        let evals = store.evaluations_of(id, e.individual)?;
        let good: Vec<f64> = evals.iter().filter(|e| !e.bad).map(|e| e.j).collect();
        let (j_mean, j_rms) = mean_rms(good.iter().copied());
        let lisp = store
            .individual(id, e.individual)?
            .map(|i| i.lisp)
            .unwrap_or_default();
        candidates.push((
            e.individual,
            CandidateSummary {
                lisp,
                j_mean,
                j_rms,
                evaluations: good.len(),
            },
        ));
    }
    // Best mean first; a NaN mean (no good evaluation) last.
    candidates.sort_by(|a, b| {
        let key = |c: &CandidateSummary| {
            if c.j_mean.is_nan() {
                f64::INFINITY
            } else if is_max {
                -c.j_mean
            } else {
                c.j_mean
            }
        };
        key(&a.1).total_cmp(&key(&b.1))
    });
    let (hash, chosen_by) = match candidates.first() {
        Some((h, _)) => (*h, "mean"),
        None => (last.best.ok_or(CampaignError::NothingYet(id))?, "estimator"),
    };
    let ind = store
        .individual(id, hash)?
        .ok_or(CampaignError::Internal("best individual not stored"))?;
    let evals = store.evaluations_of(id, hash)?;
    let good: Vec<_> = evals.iter().filter(|e| !e.bad).collect();
    let (j_mean, j_rms) = mean_rms(good.iter().map(|e| e.j));
    let infix = Expr::parse(&ind.lisp)
        .map(|e| e.to_infix())
        .unwrap_or_else(|_| ind.lisp.clone());
    let open_loop = gens.first().and_then(|g0| g0.open_loop).map(|o| {
        let js: Vec<f64> = gens
            .iter()
            .filter_map(|g| g.open_loop.map(|o| o.measured.j))
            .collect();
        let (m, r) = mean_rms(js.iter().copied());
        OpenLoopSummary {
            f: o.f,
            dc: o.dc,
            j: o.measured.j,
            j_mean: m,
            j_rms: r,
            j_se: with_reference(m, r, js.len()),
            evaluations: js.len(),
        }
    });
    Ok(Summary {
        campaign_id: id,
        best: BestSummary {
            lisp: ind.lisp,
            infix,
            j: if chosen_by == "mean" {
                j_mean
            } else {
                last.best_j
            },
            chosen_by,
            j_mean,
            j_rms,
            j_se: with_reference(j_mean, j_rms, good.len()),
            evaluations: evals.len(),
        },
        open_loop,
        reference,
        candidates: candidates.into_iter().map(|(_, c)| c).collect(),
        dominant_hz: mean(good.iter().map(|e| e.dominant_hz)),
        duty: mean(good.iter().map(|e| e.duty)),
        c_mu: mean(good.iter().map(|e| e.c_mu)),
        wall_s: wall.as_secs_f64(),
    })
}

/// The reference of generation `last` (the final statistics are normalised by it) and the
/// scatter of the campaign's single unforced runs.
fn reference_summary(
    store: &Store,
    id: i64,
    cfg: &super::CampaignConfig,
    last: &crate::store::GenerationRow,
) -> Result<ReferenceSummary, CampaignError> {
    let (u, unc) = (last.unforced, last.unforced_uncertainty);
    let rel_se = match cfg.goal.goal() {
        Some(goal) => goal.j(unc.k_se / u.k, unc.w_se / u.w),
        None => 0.0,
    };
    let goal = cfg.goal.goal();
    let single_run_rel_sd =
        super::references::single_run_rel_sd(&store.reference_runs(id)?, |u| match goal {
            Some(goal) => goal.j(u.k, u.w),
            None => u.own,
        });
    Ok(ReferenceSummary {
        policy: cfg.reference_policy().name(),
        runs_per_measurement: cfg.references.runs,
        runs: unc.runs,
        k: u.k,
        w: u.w,
        k_se: unc.k_se,
        w_se: unc.w_se,
        rel_se,
        single_run_rel_sd,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_rms_ignores_non_finite() {
        let (m, r) = mean_rms([1.0, 3.0, f64::NAN, f64::INFINITY]);
        assert_eq!((m, r), (2.0, 1.0));
        assert!(mean_rms([]).0.is_nan());
    }
}
