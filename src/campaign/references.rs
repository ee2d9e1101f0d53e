//! The unforced reference a generation's J are normalised by, under the campaign's reference
//! policy: which runs the estimate averages, and how precise it is. Pure functions of the runs;
//! the runner measures them and the store keeps them.

use std::ops::RangeBounds;

use crate::store::{ReferenceRunRow, ReferenceUncertainty};

use crate::campaign::config::ReferencePolicy;
use crate::campaign::evaluate::UnforcedCosts;

/// One unforced run: one entry per flow condition.
pub(super) type UnforcedRun = Vec<UnforcedCosts>;

/// Index, among a generation's reference seeds, of its `i`-th unforced run. Index 1 is the
/// open-loop run's, so the first unforced run keeps the index it had before there were several.
pub(super) fn unforced_seed_index(i: usize) -> u64 {
    if i == 0 { 0 } else { i as u64 + 1 }
}

/// The estimate: per flow condition the mean of `runs`' K, W and own cost, summed in the order
/// of `runs` (so a resume that reads earlier runs back from the store gets the same bits), and
/// its uncertainty. The scatter of single runs comes from `runs` themselves when there are
/// several, else from `history` (every run of the campaign so far); unknown (NaN) with only
/// one run in all.
pub(super) fn estimate(
    runs: &[UnforcedRun],
    history: &[UnforcedRun],
) -> (Vec<UnforcedCosts>, ReferenceUncertainty) {
    let conditions = runs.first().map_or(0, Vec::len);
    let m = runs.len() as f64;
    let unforced = (0..conditions)
        .map(|c| {
            let sum = |f: fn(&UnforcedCosts) -> f64| runs.iter().map(|r| f(&r[c])).sum::<f64>() / m;
            UnforcedCosts {
                k: sum(|u| u.k),
                w: sum(|u| u.w),
                own: sum(|u| u.own),
            }
        })
        .collect();
    let scatter = |f: fn(&UnforcedCosts) -> f64| {
        let own = sample_std_dev(&condition_means(runs, f));
        if runs.len() >= 2 {
            own
        } else {
            sample_std_dev(&condition_means(history, f))
        }
    };
    let uncertainty = ReferenceUncertainty {
        runs: runs.len() as u32,
        k_se: scatter(|u| u.k) / m.sqrt(),
        w_se: scatter(|u| u.w) / m.sqrt(),
    };
    (unforced, uncertainty)
}

/// Each run's mean over its flow conditions of `f`.
fn condition_means(runs: &[UnforcedRun], f: impl Fn(&UnforcedCosts) -> f64) -> Vec<f64> {
    runs.iter()
        .map(|r| r.iter().map(&f).sum::<f64>() / r.len().max(1) as f64)
        .collect()
}

/// The sample standard deviation (n - 1 in the denominator); NaN below two values.
fn sample_std_dev(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (n - 1.0)).sqrt()
}

/// The relative sample standard deviation of `f` over every stored run (per run its mean over
/// the flow conditions): what one reference run is worth. NaN below two runs.
pub(super) fn single_run_rel_sd(
    rows: &[ReferenceRunRow],
    f: impl Fn(&UnforcedCosts) -> f64,
) -> f64 {
    let xs = condition_means(&runs_in(rows, ..), f);
    sample_std_dev(&xs) / (xs.iter().sum::<f64>() / xs.len() as f64)
}

/// The stored runs of generations before `g`, in order, each as one [`UnforcedRun`].
pub(super) fn runs_before(rows: &[ReferenceRunRow], g: u32) -> Vec<UnforcedRun> {
    runs_in(rows, ..g)
}

/// The stored runs of the generations in `gens`, in order (rows come ordered by generation,
/// run and condition).
fn runs_in(rows: &[ReferenceRunRow], gens: impl RangeBounds<u32>) -> Vec<UnforcedRun> {
    let mut runs: Vec<UnforcedRun> = Vec::new();
    let mut key = None;
    for r in rows.iter().filter(|r| gens.contains(&r.generation)) {
        if key != Some((r.generation, r.run)) {
            key = Some((r.generation, r.run));
            runs.push(Vec::new());
        }
        if let Some(run) = runs.last_mut() {
            run.push(UnforcedCosts {
                k: r.k,
                w: r.w,
                own: r.own,
            });
        }
    }
    runs
}

/// The runs generation `g`'s estimate averages under `policy`, from the stored `rows`: what
/// the runner averaged, in the same order, so the same bits.
pub(super) fn averaged_runs(
    rows: &[ReferenceRunRow],
    policy: ReferencePolicy,
    g: u32,
) -> Vec<UnforcedRun> {
    match policy {
        ReferencePolicy::Pooled => runs_in(rows, ..=g),
        ReferencePolicy::EveryGeneration => runs_in(rows, g..=g),
        ReferencePolicy::Once => runs_in(rows, 1..=1),
    }
}

/// Generation `g`'s runs as the store keeps them.
pub(super) fn run_rows(g: u32, seeds: &[u64], runs: &[UnforcedRun]) -> Vec<ReferenceRunRow> {
    let mut rows = Vec::new();
    for (i, (run, &seed)) in runs.iter().zip(seeds).enumerate() {
        for (c, u) in run.iter().enumerate() {
            rows.push(ReferenceRunRow {
                generation: g,
                run: i as u32,
                condition: c as u32,
                seed,
                k: u.k,
                w: u.w,
                own: u.own,
            });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(w: &[f64]) -> UnforcedRun {
        w.iter()
            .map(|&w| UnforcedCosts {
                k: 2.0 * w,
                w,
                own: 0.0,
            })
            .collect()
    }

    #[test]
    fn a_single_run_is_its_own_estimate_bit_for_bit() {
        let r = run(&[0.1 + 0.2]);
        let (u, unc) = estimate(std::slice::from_ref(&r), std::slice::from_ref(&r));
        assert_eq!(u[0].w.to_bits(), r[0].w.to_bits());
        assert_eq!(unc.runs, 1);
        assert!(unc.w_se.is_nan(), "one run in all: its scatter is unknown");
    }

    #[test]
    fn hand_computed_mean_and_standard_error() {
        // W = 1, 2, 3, 6: mean 3, sample variance (4 + 1 + 0 + 9) / 3 = 14/3, se = sqrt(14/3)/2.
        let runs: Vec<UnforcedRun> = [1.0, 2.0, 3.0, 6.0].iter().map(|&w| run(&[w])).collect();
        let (u, unc) = estimate(&runs, &[]);
        assert_eq!(u[0].w, 3.0);
        assert_eq!(u[0].k, 6.0);
        assert!((unc.w_se - (14.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-15);
        assert!((unc.k_se - 2.0 * unc.w_se).abs() < 1e-15);
        assert_eq!(unc.runs, 4);
    }

    #[test]
    fn one_run_takes_the_scatter_of_the_campaigns_runs() {
        // The paper's policy: the estimate is this generation's one run, as uncertain as one
        // run of the campaign is (sample sd of 1, 3 = sqrt(2)).
        let history = vec![run(&[1.0]), run(&[3.0])];
        let (u, unc) = estimate(&history[1..], &history);
        assert_eq!(u[0].w, 3.0);
        assert!((unc.w_se - 2f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn conditions_are_averaged_per_run_for_the_scatter() {
        // Two conditions: run means 2 and 4 (W), sd sqrt(2), se 1.
        let runs = vec![run(&[1.0, 3.0]), run(&[3.0, 5.0])];
        let (u, unc) = estimate(&runs, &[]);
        assert_eq!((u[0].w, u[1].w), (2.0, 4.0));
        assert!((unc.w_se - 1.0).abs() < 1e-15);
    }

    #[test]
    fn stored_rows_round_trip_into_runs() {
        let runs = vec![run(&[1.0, 2.0]), run(&[3.0, 4.0])];
        let mut rows = run_rows(1, &[11, 12], &runs);
        rows.extend(run_rows(2, &[21, 22], &runs));
        let back = runs_before(&rows, 2);
        assert_eq!(back, runs);
        assert_eq!(runs_before(&rows, 3).len(), 4);
        assert!(runs_before(&rows, 1).is_empty());
        assert_eq!(rows[2].seed, 12);
        assert_eq!((rows[3].run, rows[3].condition), (1, 1));
        assert_eq!(unforced_seed_index(0), 0);
        assert_eq!(unforced_seed_index(1), 2);
    }
}
