//! Population bookkeeping: individuals keyed by canonical hash across generations, every
//! evaluation kept, the cost estimator (mean, median, last, worst) over all evaluations of an
//! individual, bad values, genealogy, and the serialisable per-generation snapshot the campaign
//! persists and streams. Lower cost is better. Never draws random numbers and never knows plants.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::gp::config::Estimator;
use crate::gp::expr::Expr;
use crate::gp::variation::MutationKind;

pub use crate::cost::BAD_COST;

/// An individual's identity: the hash of its canonical form (constants rounded to the campaign's
/// precision, commutative operands ordered). Serialised as 16 hex digits, because JSON numbers
/// lose precision above 2^53 in browsers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct IndividualId(pub u64);

impl fmt::Display for IndividualId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

impl std::str::FromStr for IndividualId {
    type Err = std::num::ParseIntError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        u64::from_str_radix(s, 16).map(IndividualId)
    }
}

impl Serialize for IndividualId {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for IndividualId {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Which evaluation of which appearance: generation (1-based), slot in that generation, repetition
/// (0 = the evaluation every appearance gets, 1.. = re-evaluations).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RequestId {
    pub generation: u32,
    pub slot: u32,
    pub repetition: u32,
}

impl fmt::Display for RequestId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "g{}/s{}/r{}",
            self.generation, self.slot, self.repetition
        )
    }
}

/// The operation that put an individual into a generation (its genealogy with the parents).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Operation {
    /// Drawn at random (first generation).
    Random,
    /// Copied as one of the best `N_e`.
    Elitism,
    Replication,
    Crossover,
    MutationSubtree,
    MutationConstant,
    MutationHoist,
    MutationShrink,
}

impl Operation {
    pub fn mutation(kind: MutationKind) -> Operation {
        match kind {
            MutationKind::Subtree => Operation::MutationSubtree,
            MutationKind::Constant => Operation::MutationConstant,
            MutationKind::Hoist => Operation::MutationHoist,
            MutationKind::Shrink => Operation::MutationShrink,
        }
    }

    pub fn is_mutation(self) -> bool {
        matches!(
            self,
            Operation::MutationSubtree
                | Operation::MutationConstant
                | Operation::MutationHoist
                | Operation::MutationShrink
        )
    }

    /// The snake_case name (as serialised).
    pub fn name(self) -> &'static str {
        match self {
            Operation::Random => "random",
            Operation::Elitism => "elitism",
            Operation::Replication => "replication",
            Operation::Crossover => "crossover",
            Operation::MutationSubtree => "mutation_subtree",
            Operation::MutationConstant => "mutation_constant",
            Operation::MutationHoist => "mutation_hoist",
            Operation::MutationShrink => "mutation_shrink",
        }
    }
}

/// One evaluation as told (the cost exactly as the evaluator returned it; non-finite costs
/// serialise as `null`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Evaluation {
    pub request: RequestId,
    /// The seed the evaluator was given.
    pub seed: u64,
    pub cost: f64,
    /// Non-finite or above the threshold.
    pub bad: bool,
}

/// `true` when a cost is a bad value.
pub fn is_bad(cost: f64, threshold: f64) -> bool {
    !cost.is_finite() || cost > threshold
}

/// The estimator over evaluation costs in chronological order; bad evaluations count as `+inf`,
/// so a mean or worst with one bad value is bad, a median is bad only when half of them are.
pub fn estimate(estimator: Estimator, costs: &[f64], threshold: f64) -> Option<f64> {
    let eff = |c: f64| {
        if is_bad(c, threshold) {
            f64::INFINITY
        } else {
            c
        }
    };
    let last = *costs.last()?;
    Some(match estimator {
        Estimator::Mean => {
            if costs.iter().any(|&c| is_bad(c, threshold)) {
                f64::INFINITY
            } else {
                // Running mean: repeated equal costs give exactly that cost (sum / n can be one
                // ulp off, which would make an unchanged elite look worse).
                let mut m = 0.0;
                for (k, &c) in costs.iter().enumerate() {
                    m += (c - m) / (k + 1) as f64;
                }
                m
            }
        }
        Estimator::Last => eff(last),
        Estimator::Worst => costs
            .iter()
            .map(|&c| eff(c))
            .fold(f64::NEG_INFINITY, f64::max),
        Estimator::Median => {
            let mut v: Vec<f64> = costs.iter().map(|&c| eff(c)).collect();
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if !n.is_multiple_of(2) {
                v[n / 2]
            } else {
                let (a, b) = (v[n / 2 - 1], v[n / 2]);
                if a.is_infinite() || b.is_infinite() {
                    // Avoid inf - inf; the midpoint of x and +inf is +inf.
                    a.max(b)
                } else {
                    0.5 * (a + b)
                }
            }
        }
    })
}

/// One individual over the whole campaign.
#[derive(Clone, Debug)]
pub struct Individual {
    pub id: IndividualId,
    /// The law as it first appeared (later appearances may differ in commutative operand order).
    pub expr: Expr,
    pub first_generation: usize,
    /// Parents and operation of the first appearance.
    pub parents: Vec<IndividualId>,
    pub operation: Operation,
    /// Every evaluation, in chronological order (generation, then evaluation before re-evaluation,
    /// then slot and repetition), whatever order the results came back in.
    pub evaluations: Vec<Evaluation>,
    /// The estimator over all evaluations; `None` before the first one.
    estimate: Option<f64>,
}

impl Individual {
    /// The cost used for ranking: the estimate, or [`BAD_COST`] for a bad individual, `None` when
    /// never evaluated.
    pub fn cost(&self, threshold: f64) -> Option<f64> {
        self.estimate
            .map(|e| if is_bad(e, threshold) { BAD_COST } else { e })
    }

    pub fn is_bad(&self, threshold: f64) -> bool {
        self.estimate.is_some_and(|e| is_bad(e, threshold))
    }

    /// The raw estimate (`+inf` for an estimate over bad values).
    pub fn estimate(&self) -> Option<f64> {
        self.estimate
    }
}

/// Every individual of a campaign, keyed by canonical hash.
#[derive(Clone, Debug)]
pub struct Population {
    individuals: BTreeMap<IndividualId, Individual>,
    estimator: Estimator,
    threshold: f64,
}

impl Population {
    pub fn new(estimator: Estimator, threshold: f64) -> Population {
        Population {
            individuals: BTreeMap::new(),
            estimator,
            threshold,
        }
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    pub fn estimator(&self) -> Estimator {
        self.estimator
    }

    /// Register an appearance; a known individual keeps its first genealogy.
    pub fn register(
        &mut self,
        id: IndividualId,
        expr: &Expr,
        generation: usize,
        parents: &[IndividualId],
        operation: Operation,
    ) {
        self.individuals.entry(id).or_insert_with(|| Individual {
            id,
            expr: expr.clone(),
            first_generation: generation,
            parents: parents.to_vec(),
            operation,
            evaluations: Vec::new(),
            estimate: None,
        });
    }

    /// Append an evaluation and update the estimate. Unknown ids are ignored (the engine
    /// registers every individual before asking for its evaluation).
    pub fn add_evaluation(&mut self, id: IndividualId, request: RequestId, seed: u64, cost: f64) {
        let threshold = self.threshold;
        let estimator = self.estimator;
        if let Some(ind) = self.individuals.get_mut(&id) {
            ind.evaluations.push(Evaluation {
                request,
                seed,
                cost,
                bad: is_bad(cost, threshold),
            });
            let costs: Vec<f64> = ind.evaluations.iter().map(|e| e.cost).collect();
            ind.estimate = estimate(estimator, &costs, threshold);
        }
    }

    pub fn get(&self, id: IndividualId) -> Option<&Individual> {
        self.individuals.get(&id)
    }

    pub fn contains(&self, id: IndividualId) -> bool {
        self.individuals.contains_key(&id)
    }

    /// Every individual, ordered by id.
    pub fn iter(&self) -> impl Iterator<Item = &Individual> {
        self.individuals.values()
    }

    pub fn len(&self) -> usize {
        self.individuals.len()
    }

    pub fn is_empty(&self) -> bool {
        self.individuals.is_empty()
    }

    /// The ranking key of an individual: (bad or unevaluated, cost).
    pub fn key(&self, id: IndividualId) -> (bool, f64) {
        match self.get(id).and_then(|i| i.estimate) {
            Some(e) if !is_bad(e, self.threshold) => (false, e),
            _ => (true, BAD_COST),
        }
    }
}

/// Where a generation stands in the ask/tell protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Nothing asked yet.
    NotStarted,
    /// Waiting for the evaluation of every appearance.
    Evaluation,
    /// Waiting for the re-evaluations of the best.
    Reevaluation,
    /// Every result is in; the next `ask` breeds (or the campaign is finished).
    Complete,
}

/// Counts of what breeding did (operation draws, as the probabilities apply to draws; a crossover
/// draw makes two children).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct BreedStats {
    pub elites: usize,
    pub replication_draws: usize,
    pub crossover_draws: usize,
    pub mutation_draws: usize,
    /// Crossovers that could not meet the limits and became replications.
    pub crossover_fallbacks: usize,
    /// Mutations that did not apply or could not meet the limits and became replications.
    pub mutation_fallbacks: usize,
    /// Candidates rejected as duplicates and redrawn.
    pub duplicate_redraws: usize,
    /// Duplicates accepted because redrawing kept failing (0 unless the law space is tiny).
    pub duplicates_accepted: usize,
}

/// Statistics of one generation over the costs of its slots (bad slots counted, not included).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct GenerationStats {
    pub size: usize,
    pub evaluated: usize,
    pub bad: usize,
    pub best: Option<f64>,
    pub q1: Option<f64>,
    pub median: Option<f64>,
    pub q3: Option<f64>,
    pub worst: Option<f64>,
}

impl GenerationStats {
    /// From the slots' (evaluated, bad, cost) triples.
    pub fn from_costs(size: usize, slots: impl IntoIterator<Item = (bool, bool, f64)>) -> Self {
        let mut good = Vec::new();
        let (mut evaluated, mut bad) = (0, 0);
        for (ev, b, c) in slots {
            if !ev {
                continue;
            }
            evaluated += 1;
            if b {
                bad += 1;
            } else {
                good.push(c);
            }
        }
        good.sort_by(f64::total_cmp);
        let q = |p: f64| quantile(&good, p);
        GenerationStats {
            size,
            evaluated,
            bad,
            best: good.first().copied(),
            q1: q(0.25),
            median: q(0.5),
            q3: q(0.75),
            worst: good.last().copied(),
        }
    }
}

/// Linear-interpolation quantile of sorted data (R type 7).
fn quantile(sorted: &[f64], p: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    Some(sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo]))
}

/// One appearance in a generation, as the campaign persists and streams it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IndividualView {
    pub slot: usize,
    pub id: IndividualId,
    pub lisp: String,
    pub depth: u32,
    pub size: usize,
    /// Parents and operation of this appearance.
    pub parents: Vec<IndividualId>,
    pub operation: Operation,
    pub first_generation: usize,
    /// Every evaluation of this individual so far (all generations).
    pub evaluations: Vec<Evaluation>,
    /// Current cost ([`BAD_COST`] when bad, `None` before evaluation).
    pub cost: Option<f64>,
    pub bad: bool,
    /// Position in the generation's ranking (0 = best), once evaluated.
    pub rank: Option<usize>,
}

/// The state of one generation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenerationSnapshot {
    pub generation: usize,
    pub phase: Phase,
    /// In slot order.
    pub individuals: Vec<IndividualView>,
    /// The best appearance (once the evaluations are in).
    pub best: Option<IndividualView>,
    pub stats: GenerationStats,
    pub breeding: BreedStats,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimators_and_bad_values() {
        let t = 1e10;
        let c = [3.0, 1.0, 2.0, 10.0];
        assert_eq!(estimate(Estimator::Mean, &c, t), Some(4.0));
        assert_eq!(estimate(Estimator::Median, &c, t), Some(2.5));
        assert_eq!(estimate(Estimator::Last, &c, t), Some(10.0));
        assert_eq!(estimate(Estimator::Worst, &c, t), Some(10.0));
        assert_eq!(estimate(Estimator::Mean, &[], t), None);
        for x in [0.1, 0.12039074528363429, 1.0 / 3.0, 7e-9] {
            for n in 1..40 {
                assert_eq!(
                    estimate(Estimator::Mean, &vec![x; n], t),
                    Some(x),
                    "{x} x {n}"
                );
            }
        }
        let with_bad = [1.0, f64::NAN, 2.0];
        assert_eq!(estimate(Estimator::Mean, &with_bad, t), Some(f64::INFINITY));
        assert_eq!(estimate(Estimator::Median, &with_bad, t), Some(2.0));
        assert_eq!(estimate(Estimator::Last, &with_bad, t), Some(2.0));
        assert_eq!(
            estimate(Estimator::Median, &[1.0, 1e11], t),
            Some(f64::INFINITY)
        );
        assert!(is_bad(1e11, t) && !is_bad(1e10, t) && is_bad(f64::NEG_INFINITY, t));
    }

    #[test]
    fn quartiles_interpolate() {
        let s = GenerationStats::from_costs(
            6,
            [
                (true, false, 4.0),
                (true, false, 1.0),
                (true, true, BAD_COST),
                (true, false, 3.0),
                (true, false, 2.0),
                (false, false, 0.0),
            ],
        );
        assert_eq!((s.size, s.evaluated, s.bad), (6, 5, 1));
        assert_eq!(s.best, Some(1.0));
        assert_eq!(s.q1, Some(1.75));
        assert_eq!(s.median, Some(2.5));
        assert_eq!(s.q3, Some(3.25));
        assert_eq!(s.worst, Some(4.0));
    }

    #[test]
    fn ids_serialise_as_hex() {
        let id = IndividualId(0xfedc_ba98_7654_3210);
        let s = serde_json::to_string(&id).unwrap();
        assert_eq!(s, "\"fedcba9876543210\"");
        assert_eq!(serde_json::from_str::<IndividualId>(&s).unwrap(), id);
    }
}
