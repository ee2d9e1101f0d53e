//! The GP configuration: every parameter of the GP with the paper's Table 1 as `Default`
//! (Parezanovic et al.), one struct for the CLI file, the browser form and REST. [`GpConfig::validate`]
//! reports every violation at once, each with its field path (`gp.tournament_size`) and the allowed
//! range in words, including upper bounds so a form cannot ask for a 10^9 population.
//!
//! Convention: GP **minimises** the cost. A goal to maximise (MaxK, MaxW) is turned into a cost by
//! the campaign (e.g. `1/J` or `-J`); this module never sees the goal. It must not know plants.

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cost::BAD_COST;
use crate::gp::ops::{Op, op_set};
use crate::law::InputLayout;
use crate::validate::Check;

/// Upper bounds of the validation (a web form cannot ask for more).
pub const MAX_POPULATION: usize = 100_000;
pub const MAX_GENERATIONS: usize = 10_000;
pub const MAX_DEPTH: u32 = 20;
pub const MAX_TREE_SIZE: usize = 10_000;
pub const MAX_OUTPUTS: usize = 64;
pub const MAX_INPUTS: usize = 1_000;
pub const MAX_REEVALUATIONS: usize = 100;
pub const MAX_RETRIES: usize = 1_000;
pub const MAX_CONSTANT_MAGNITUDE: f64 = 1e6;

/// Population sizes per generation: a list (generation `g` uses entry `g-1`, the last entry repeats)
/// or `{ "first": 1000, "rest": 100 }`.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PopulationSizes {
    List(Vec<usize>),
    FirstRest(FirstRest),
}

/// The shapes `gp.population` accepts, for error messages.
const POPULATION_SHAPES: &str =
    r#"a list of sizes like [1000, 100] or an object like {"first": 1000, "rest": 100}"#;

// By hand rather than `untagged`: serde's untagged error ("data did not match any variant")
// names neither the field nor the shapes it accepts.
impl<'de> Deserialize<'de> for PopulationSizes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Shapes;
        impl<'de> serde::de::Visitor<'de> for Shapes {
            type Value = PopulationSizes;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "gp.population as {POPULATION_SHAPES}")
            }

            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Self::Value, A::Error> {
                let mut sizes = Vec::new();
                loop {
                    let i = sizes.len();
                    match seq.next_element::<usize>() {
                        Ok(Some(n)) => sizes.push(n),
                        Ok(None) => return Ok(PopulationSizes::List(sizes)),
                        Err(e) => {
                            return Err(serde::de::Error::custom(format!(
                                "gp.population[{i}] must be a whole number >= 1: {e}"
                            )));
                        }
                    }
                }
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<Self::Value, A::Error> {
                FirstRest::deserialize(serde::de::value::MapAccessDeserializer::new(map))
                    .map(PopulationSizes::FirstRest)
                    .map_err(|e| {
                        serde::de::Error::custom(format!(
                            "gp.population: {e}; allowed shapes: {POPULATION_SHAPES}"
                        ))
                    })
            }
        }
        d.deserialize_any(Shapes)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirstRest {
    pub first: usize,
    pub rest: usize,
}

impl PopulationSizes {
    /// Size of generation `generation` (1-based). An empty list gives 0 (rejected by `validate`).
    pub fn size(&self, generation: usize) -> usize {
        match self {
            PopulationSizes::List(v) => {
                let i = generation.saturating_sub(1).min(v.len().saturating_sub(1));
                v.get(i).copied().unwrap_or(0)
            }
            PopulationSizes::FirstRest(fr) => {
                if generation <= 1 {
                    fr.first
                } else {
                    fr.rest
                }
            }
        }
    }

    /// The smallest size used in the first `generations` generations.
    pub fn min_size(&self, generations: usize) -> usize {
        (1..=generations.max(1))
            .map(|g| self.size(g))
            .min()
            .unwrap_or(0)
    }

    /// Each size with its field path, for validation.
    fn entries(&self) -> Vec<(String, usize)> {
        match self {
            PopulationSizes::List(v) => v
                .iter()
                .enumerate()
                .map(|(i, &n)| (format!("gp.population[{i}]"), n))
                .collect(),
            PopulationSizes::FirstRest(fr) => vec![
                ("gp.population.first".into(), fr.first),
                ("gp.population.rest".into(), fr.rest),
            ],
        }
    }
}

/// Probabilities of the breeding operations, drawn once per operation: a crossover draw makes two
/// children, replication and mutation one (OpenMLC's convention).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Probabilities {
    pub replication: f64,
    pub crossover: f64,
    pub mutation: f64,
}

impl Default for Probabilities {
    fn default() -> Self {
        Probabilities {
            replication: 0.10,
            crossover: 0.65,
            mutation: 0.25,
        }
    }
}

/// Relative weights of the four mutation kinds (need not sum to 1). Default: equal, as OpenMLC.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MutationWeights {
    /// Cut a random subtree and grow a new one in its place.
    pub subtree: f64,
    /// Move one constant to a nearby value of the grid (range and precision kept).
    pub constant: f64,
    /// A random subtree becomes the whole tree.
    pub hoist: f64,
    /// A random subtree is replaced by a random leaf.
    pub shrink: f64,
}

impl Default for MutationWeights {
    fn default() -> Self {
        MutationWeights {
            subtree: 1.0,
            constant: 1.0,
            hoist: 1.0,
            shrink: 1.0,
        }
    }
}

/// Tree depth limits per output tree (a single leaf has depth 1); they hold for the initial
/// generation and after every operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthLimits {
    pub min: u32,
    pub max: u32,
}

impl Default for DepthLimits {
    fn default() -> Self {
        DepthLimits { min: 3, max: 10 }
    }
}

/// Constants: uniform on the grid `min, min + precision, ..., max`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConstantRange {
    pub min: f64,
    pub max: f64,
    pub precision: f64,
}

impl Default for ConstantRange {
    fn default() -> Self {
        ConstantRange {
            min: -1.0,
            max: 1.0,
            precision: 0.01,
        }
    }
}

impl ConstantRange {
    /// The grid as integer multiples of `precision`: `lo..=hi` (empty when `lo > hi`).
    pub fn grid(&self) -> (i64, i64) {
        let lo = (self.min / self.precision - 1e-9).ceil() as i64;
        let hi = (self.max / self.precision + 1e-9).floor() as i64;
        (lo, hi)
    }
}

/// Re-evaluation of the best individuals of each generation (paper §3.3). OpenMLC's defaults:
/// the 5 best, 5 more times each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reevaluation {
    /// How many of the best (distinct) individuals are re-evaluated.
    pub best: usize,
    /// How many extra evaluations each of them gets.
    pub times: usize,
}

impl Default for Reevaluation {
    fn default() -> Self {
        Reevaluation { best: 5, times: 5 }
    }
}

/// How an individual's cost is estimated from all its evaluations (across generations).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// Cumulative mean (the paper's rule).
    #[default]
    Mean,
    Median,
    /// The most recent evaluation.
    Last,
    /// The highest cost seen.
    Worst,
}

/// Where duplicates are rejected and redrawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DuplicatePolicy {
    /// Only in the first (random) generation: the rule the paper states.
    FirstGeneration,
    /// In every generation, as OpenMLC's `lookforduplicates` (bred duplicates of an individual
    /// already in the generation are redrawn). Keeps diversity with a population of 100.
    #[default]
    EveryGeneration,
}

/// Every GP parameter. `Default` is the paper's Table 1 plus OpenMLC's defaults for what the table
/// does not fix.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GpConfig {
    /// Number of generations `N_g` (generations are numbered 1..=N_g).
    pub generations: usize,
    pub population: PopulationSizes,
    /// Tournament size `N_t`.
    pub tournament_size: usize,
    pub probabilities: Probabilities,
    /// `N_e`: the best individuals copied unchanged into the next generation.
    pub elitism: usize,
    pub depth: DepthLimits,
    /// Maximum number of nodes of one output tree (not in the paper; keeps JIT time bounded).
    pub max_size: usize,
    /// Operator set by name: "paper" (+ - * / sin cos exp tanh log), "arith" (+ - * /), "all".
    pub operators: String,
    pub constants: ConstantRange,
    /// Probability that a leaf is an input rather than a constant. `None` (the default): every
    /// input and the random constant are one terminal each, drawn uniformly, as in ECJ (where an
    /// ERC is one terminal of the set), so with `n` inputs a leaf is an input with probability
    /// `n / (n + 1)`. A fixed 0.5 made inputs rare where laws need them (3 inputs: each 1/6).
    pub input_probability: Option<f64>,
    /// Probability that the grow method stops at a leaf between the minimum and maximum depth.
    pub leaf_probability: f64,
    pub mutation_weights: MutationWeights,
    /// Probability that a crossover or subtree-mutation point is a leaf rather than an operator
    /// (ECJ koza.params: `gp.koza.ns.terminals = 0.1`, `nonterminals = 0.9`, Koza's 90/10 rule).
    pub terminal_pick_probability: f64,
    /// Maximum depth of the subtree a subtree mutation grows in place of the cut one (ECJ
    /// koza.params: `gp.koza.grow.max-depth = 5`, Koza's point mutation); the depth limit of the
    /// whole tree still holds.
    pub mutation_depth: u32,
    /// Attempts of a crossover or mutation that meets the limits before falling back to
    /// replication.
    pub retries: usize,
    pub reevaluation: Reevaluation,
    pub estimator: Estimator,
    pub duplicates: DuplicatePolicy,
    /// Also reject behavioural duplicates (same outputs to 6 significant digits on 1000 fixed
    /// random inputs), as xMLC does.
    pub behavioural_duplicates: bool,
    /// An evaluation whose cost is non-finite or above this is a bad value (ranked last, reported
    /// as [`BAD_COST`]).
    pub bad_value_threshold: f64,
    pub seed: u64,
    /// Number of outputs `m` (one tree each; several print as `(root ...)`).
    pub outputs: usize,
    /// The inputs a law may read (set by the campaign from the plant).
    pub inputs: InputLayout,
}

impl Default for GpConfig {
    fn default() -> Self {
        GpConfig {
            generations: 25,
            population: PopulationSizes::FirstRest(FirstRest {
                first: 1000,
                rest: 100,
            }),
            tournament_size: 7,
            probabilities: Probabilities::default(),
            elitism: 1,
            depth: DepthLimits::default(),
            max_size: 256,
            operators: "paper".into(),
            constants: ConstantRange::default(),
            input_probability: None,
            leaf_probability: 0.3,
            terminal_pick_probability: 0.1,
            mutation_depth: 5,
            mutation_weights: MutationWeights::default(),
            retries: 10,
            reevaluation: Reevaluation::default(),
            estimator: Estimator::Mean,
            duplicates: DuplicatePolicy::EveryGeneration,
            behavioural_duplicates: false,
            bad_value_threshold: BAD_COST,
            seed: 0,
            outputs: 1,
            inputs: InputLayout::sensors(1),
        }
    }
}

pub use crate::validate::Violation;

/// Every violation of a GP config (never empty when returned as an error).
#[derive(Clone, Debug, PartialEq, Eq, Error, Serialize, Deserialize)]
pub struct Violations(pub Vec<Violation>);

impl fmt::Display for Violations {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        crate::validate::write_list(f, "invalid GP configuration", &self.0)
    }
}

impl Violations {
    /// The field paths, in order (handy for forms and tests).
    pub fn fields(&self) -> Vec<&str> {
        crate::validate::fields(&self.0)
    }
}

impl GpConfig {
    /// The operator set named by `operators`, if the name is known.
    pub fn op_set(&self) -> Option<&'static [Op]> {
        op_set(&self.operators)
    }

    /// Population size of generation `generation` (1-based).
    pub fn population_size(&self, generation: usize) -> usize {
        self.population.size(generation)
    }

    /// Every violation, each with its field path and the allowed range.
    pub fn validate(&self) -> Result<(), Violations> {
        let mut c = Check::new();
        c.range_usize("gp.generations", self.generations, 1, MAX_GENERATIONS);

        let entries = self.population.entries();
        if entries.is_empty() {
            c.fail(
                "gp.population",
                "must list at least one size (or give {first, rest})",
            );
        }
        if entries.len() > MAX_GENERATIONS {
            c.fail(
                "gp.population",
                format!("lists at most {MAX_GENERATIONS} sizes"),
            );
        }
        let mut sizes_ok = !entries.is_empty();
        for (field, n) in &entries {
            sizes_ok &= c.range_usize(field, *n, 1, MAX_POPULATION);
        }
        let min_pop = self
            .population
            .min_size(self.generations.min(MAX_GENERATIONS));

        if c.range_usize(
            "gp.tournament_size",
            self.tournament_size,
            1,
            MAX_POPULATION,
        ) && sizes_ok
            && self.tournament_size > min_pop
        {
            c.fail(
                "gp.tournament_size",
                format!(
                    "must be between 1 and the smallest population size ({min_pop}), got {}",
                    self.tournament_size
                ),
            );
        }
        if sizes_ok && self.elitism >= min_pop {
            c.fail(
                "gp.elitism",
                format!(
                    "must be between 0 and the smallest population size minus one ({}), got {}",
                    min_pop - 1,
                    self.elitism
                ),
            );
        }

        let p = self.probabilities;
        let each = c.probability("gp.probabilities.replication", p.replication)
            & c.probability("gp.probabilities.crossover", p.crossover)
            & c.probability("gp.probabilities.mutation", p.mutation);
        let sum = p.replication + p.crossover + p.mutation;
        if each && (sum - 1.0).abs() > 1e-9 {
            c.fail(
                "gp.probabilities",
                format!("replication + crossover + mutation must sum to 1, got {sum}"),
            );
        }

        let d = self.depth;
        let dmin = c.range_usize("gp.depth.min", d.min as usize, 1, MAX_DEPTH as usize);
        let dmax = c.range_usize("gp.depth.max", d.max as usize, 1, MAX_DEPTH as usize);
        if dmin && dmax && d.min > d.max {
            c.fail(
                "gp.depth",
                format!(
                    "min ({}) must not exceed max ({}); both between 1 and {MAX_DEPTH}",
                    d.min, d.max
                ),
            );
        }
        if c.range_usize("gp.max_size", self.max_size, 1, MAX_TREE_SIZE)
            && dmin
            && self.max_size < d.min as usize
        {
            c.fail(
                "gp.max_size",
                format!(
                    "must be at least the minimum depth ({}) and at most {MAX_TREE_SIZE}, got {}",
                    d.min, self.max_size
                ),
            );
        }

        if self.op_set().is_none() {
            c.fail(
                "gp.operators",
                format!(
                    "unknown operator set '{}', expected one of: paper, arith, all",
                    self.operators
                ),
            );
        }

        let k = self.constants;
        let bounded = |v: f64| v.is_finite() && v.abs() <= MAX_CONSTANT_MAGNITUDE;
        let kmin = bounded(k.min);
        let kmax = bounded(k.max);
        if !kmin {
            c.fail(
                "gp.constants.min",
                format!(
                    "must be a number between -{MAX_CONSTANT_MAGNITUDE:e} and {MAX_CONSTANT_MAGNITUDE:e}, got {}",
                    k.min
                ),
            );
        }
        if !kmax {
            c.fail(
                "gp.constants.max",
                format!(
                    "must be a number between -{MAX_CONSTANT_MAGNITUDE:e} and {MAX_CONSTANT_MAGNITUDE:e}, got {}",
                    k.max
                ),
            );
        }
        let kprec = k.precision.is_finite() && k.precision >= 1e-12 && k.precision <= 1e6;
        if !kprec {
            c.fail(
                "gp.constants.precision",
                format!("must be between 1e-12 and 1e6, got {}", k.precision),
            );
        }
        if kmin && kmax && k.min > k.max {
            c.fail(
                "gp.constants",
                format!("min ({}) must not exceed max ({})", k.min, k.max),
            );
        } else if kmin && kmax && kprec {
            let (lo, hi) = k.grid();
            if lo > hi {
                c.fail(
                    "gp.constants",
                    "the range must contain at least one multiple of the precision",
                );
            } else if (hi - lo) as f64 > 1e12 {
                c.fail(
                    "gp.constants.precision",
                    "must give at most 1e12 grid points over the range; use a coarser precision",
                );
            }
        }

        if let Some(p) = self.input_probability {
            c.probability("gp.input_probability", p);
        }
        c.probability("gp.leaf_probability", self.leaf_probability);
        c.probability(
            "gp.terminal_pick_probability",
            self.terminal_pick_probability,
        );
        c.range_usize(
            "gp.mutation_depth",
            self.mutation_depth as usize,
            1,
            MAX_DEPTH as usize,
        );

        let w = self.mutation_weights;
        let all = c.weight("gp.mutation_weights.subtree", w.subtree)
            & c.weight("gp.mutation_weights.constant", w.constant)
            & c.weight("gp.mutation_weights.hoist", w.hoist)
            & c.weight("gp.mutation_weights.shrink", w.shrink);
        if all && w.subtree + w.constant + w.hoist + w.shrink <= 0.0 && p.mutation > 0.0 {
            c.fail(
                "gp.mutation_weights",
                "at least one weight must be positive when the mutation probability is",
            );
        }

        c.range_usize("gp.retries", self.retries, 1, MAX_RETRIES);
        if c.range_usize(
            "gp.reevaluation.best",
            self.reevaluation.best,
            0,
            MAX_POPULATION,
        ) && sizes_ok
            && self.reevaluation.best > min_pop
        {
            c.fail(
                "gp.reevaluation.best",
                format!(
                    "must be between 0 and the smallest population size ({min_pop}), got {}",
                    self.reevaluation.best
                ),
            );
        }
        c.range_usize(
            "gp.reevaluation.times",
            self.reevaluation.times,
            0,
            MAX_REEVALUATIONS,
        );

        if !self.bad_value_threshold.is_finite() {
            c.fail(
                "gp.bad_value_threshold",
                format!("must be a finite number, got {}", self.bad_value_threshold),
            );
        }
        c.range_usize("gp.outputs", self.outputs, 1, MAX_OUTPUTS);
        let n = self.inputs.len();
        if !(1..=MAX_INPUTS).contains(&n) {
            c.fail(
                "gp.inputs",
                format!("must have between 1 and {MAX_INPUTS} inputs in total, got {n}"),
            );
        }

        c.finish().map_err(Violations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_papers_table_1_and_valid() {
        let c = GpConfig::default();
        assert_eq!(c.generations, 25);
        assert_eq!(c.population_size(1), 1000);
        assert_eq!(c.population_size(2), 100);
        assert_eq!(c.population_size(25), 100);
        assert_eq!(c.tournament_size, 7);
        assert_eq!(c.elitism, 1);
        assert_eq!((c.depth.min, c.depth.max), (3, 10));
        assert_eq!(c.op_set().map(|s| s.len()), Some(9));
        assert_eq!(c.constants.grid(), (-100, 100));
        c.validate().unwrap();
    }

    #[test]
    fn population_as_list_or_first_rest() {
        let c: GpConfig = serde_json::from_str(r#"{"population": [1000, 200, 100]}"#).unwrap();
        assert_eq!(
            (1..=5).map(|g| c.population_size(g)).collect::<Vec<_>>(),
            vec![1000, 200, 100, 100, 100]
        );
        let c: GpConfig =
            serde_json::from_str(r#"{"population": {"first": 50, "rest": 20}}"#).unwrap();
        assert_eq!((c.population_size(1), c.population_size(2)), (50, 20));
        assert!(serde_json::from_str::<GpConfig>(r#"{"populaton": [10]}"#).is_err());
        for (bad, says) in [
            (
                r#"{"population": {"first": 5, "others": 2}}"#,
                "gp.population:",
            ),
            (r#"{"population": {"first": 5}}"#, "gp.population:"),
            (r#"{"population": 1000}"#, "gp.population as a list"),
            (r#"{"population": "1000"}"#, "gp.population as a list"),
            (r#"{"population": [1000, -5]}"#, "gp.population[1] must"),
            (r#"{"population": [1000, 2.5]}"#, "gp.population[1] must"),
        ] {
            let e = serde_json::from_str::<GpConfig>(bad)
                .expect_err(bad)
                .to_string();
            assert!(e.contains(says), "{bad}: {e}");
            assert!(
                e.contains("[1000, 100]") || e.contains(">= 1"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn serde_round_trip() {
        let c = GpConfig::default();
        let s = serde_json::to_string(&c).unwrap();
        let back: GpConfig = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
    }
}
