//! The ask/tell engine the campaign loop drives. Per generation:
//!
//! 1. `ask()` returns one [`EvalRequest`] per appearance (slot) of the generation: "an individual
//!    is evaluated every time it appears";
//! 2. `tell(results)` in any order and in any number of batches; when the last result is in, the
//!    best `reevaluation.best` (non-bad, distinct) individuals are chosen for re-evaluation;
//! 3. `ask()` returns those `reevaluation.times` re-evaluation requests per individual, `tell` them;
//! 4. the generation is [`Phase::Complete`]: persist [`Engine::snapshot`]; the next `ask()` breeds
//!    the next generation (or returns nothing when the last generation is complete).
//!
//! `ask()` never advances while requests are outstanding: it returns the untold ones again, so a
//! restarted campaign can replay stored results. Every request carries a seed derived from
//! (campaign seed, generation, slot, repetition); results are committed in request order, and each
//! generation is bred from its own ChaCha8 stream, so the order in which results come back cannot
//! change anything. Lower cost is better. Never knows plants, the JIT or the store.

use std::collections::{BTreeMap, HashSet};

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

use crate::gp::config::{DuplicatePolicy, GpConfig, Violations};
use crate::gp::expr::Expr;
use crate::gp::population::{
    BreedStats, GenerationSnapshot, GenerationStats, IndividualId, IndividualView, Operation,
    Phase, Population, RequestId,
};
use crate::gp::random::{Fingerprinter, Purpose, derive_seed, stream};
use crate::gp::select;
use crate::gp::variation::Variation;

/// Consecutive redraws of a duplicate before it is accepted (only a tiny law space, e.g. depth 1,
/// gets there; counted in [`BreedStats::duplicates_accepted`]).
pub const MAX_DUPLICATE_REDRAWS: usize = 1000;

/// One evaluation the campaign must run.
#[derive(Clone, Debug, PartialEq)]
pub struct EvalRequest {
    pub id: RequestId,
    pub individual: IndividualId,
    pub expr: Expr,
    /// Seed for the evaluator's noise: a function of (campaign seed, generation, slot, repetition).
    pub seed: u64,
    /// `Evaluation` or `Reevaluation`.
    pub phase: Phase,
}

/// A `tell` the engine refused; nothing of that call was applied.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum TellError {
    #[error("result for {0}, which is not an outstanding request")]
    UnknownRequest(RequestId),
    #[error("result for {0} given twice")]
    Duplicate(RequestId),
}

/// What a successful `tell` led to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// Still waiting for this many results of the current batch.
    Waiting { remaining: usize },
    /// The evaluations are in; `ask()` returns this many re-evaluation requests.
    Reevaluate { requests: usize },
    /// The generation is complete (`last`: it was the final generation).
    GenerationComplete { generation: usize, last: bool },
}

/// A request of the current batch; the law is taken from its slot when asked.
#[derive(Clone, Copy, Debug)]
struct Pending {
    id: RequestId,
    individual: IndividualId,
    seed: u64,
    phase: Phase,
}

#[derive(Clone, Debug)]
struct Slot {
    id: IndividualId,
    expr: Expr,
    parents: Vec<IndividualId>,
    operation: Operation,
}

/// The GP engine of one campaign.
#[derive(Clone, Debug)]
pub struct Engine {
    config: GpConfig,
    variation: Variation,
    fingerprinter: Option<Fingerprinter>,
    population: Population,
    generation: usize,
    phase: Phase,
    slots: Vec<Slot>,
    /// Slot indices best first (valid once the generation's evaluations are in).
    ranking: Vec<usize>,
    /// The current batch of requests (without their laws, which stay in `slots`) and results.
    batch: Vec<Pending>,
    results: BTreeMap<RequestId, Option<f64>>,
    breeding: BreedStats,
}

impl Engine {
    pub fn new(config: GpConfig) -> Result<Engine, Violations> {
        config.validate()?;
        let fingerprinter = config
            .behavioural_duplicates
            .then(|| Fingerprinter::new(config.inputs));
        Ok(Engine {
            variation: Variation::new(&config),
            population: Population::new(config.estimator, config.bad_value_threshold),
            fingerprinter,
            config,
            generation: 0,
            phase: Phase::NotStarted,
            slots: Vec::new(),
            ranking: Vec::new(),
            batch: Vec::new(),
            results: BTreeMap::new(),
            breeding: BreedStats::default(),
        })
    }

    pub fn config(&self) -> &GpConfig {
        &self.config
    }

    /// The current generation (1-based; 0 before the first `ask`).
    pub fn generation(&self) -> usize {
        self.generation
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The last generation is complete: `ask()` returns nothing more.
    pub fn is_finished(&self) -> bool {
        self.phase == Phase::Complete && self.generation >= self.config.generations
    }

    /// Every individual of the campaign so far.
    pub fn population(&self) -> &Population {
        &self.population
    }

    /// The canonical hash of every slot of the current generation, in slot order.
    pub fn ids(&self) -> Vec<IndividualId> {
        self.slots.iter().map(|s| s.id).collect()
    }

    /// The laws of the current generation, in slot order.
    pub fn exprs(&self) -> impl Iterator<Item = &Expr> {
        self.slots.iter().map(|s| &s.expr)
    }

    /// Slot indices of the current generation, best first (empty until its evaluations are in).
    pub fn ranking(&self) -> &[usize] {
        &self.ranking
    }

    /// The best individual of the current generation, once its evaluations are in.
    pub fn best(&self) -> Option<IndividualId> {
        self.ranking.first().map(|&s| self.slots[s].id)
    }

    /// The requests of the current batch that have no result yet (does not advance).
    pub fn outstanding(&self) -> Vec<EvalRequest> {
        self.batch
            .iter()
            .filter(|r| matches!(self.results.get(&r.id), Some(None)))
            .map(|r| EvalRequest {
                id: r.id,
                individual: r.individual,
                expr: self.slots[r.id.slot as usize].expr.clone(),
                seed: r.seed,
                phase: r.phase,
            })
            .collect()
    }

    /// The next requests: the outstanding ones if any; otherwise the first generation, the
    /// re-evaluations, or a newly bred generation. Empty when the campaign is finished.
    pub fn ask(&mut self) -> Vec<EvalRequest> {
        match self.phase {
            Phase::NotStarted => {
                self.generation = 1;
                self.initial_generation();
                self.start_evaluation();
            }
            Phase::Evaluation | Phase::Reevaluation => {}
            Phase::Complete => {
                if self.is_finished() {
                    return Vec::new();
                }
                self.breed();
                self.start_evaluation();
            }
        }
        self.outstanding()
    }

    /// Hand back costs (lower is better; NaN, infinities and costs above the threshold are bad
    /// values) for outstanding requests, in any order and in any number of calls.
    pub fn tell(
        &mut self,
        results: impl IntoIterator<Item = (RequestId, f64)>,
    ) -> Result<Progress, TellError> {
        let results: Vec<(RequestId, f64)> = results.into_iter().collect();
        let mut seen = HashSet::with_capacity(results.len());
        for &(id, _) in &results {
            match self.results.get(&id) {
                Some(None) => {}
                Some(Some(_)) => return Err(TellError::Duplicate(id)),
                None => return Err(TellError::UnknownRequest(id)),
            }
            if !seen.insert(id) {
                return Err(TellError::Duplicate(id));
            }
        }
        for (id, cost) in results {
            self.results.insert(id, Some(cost));
        }
        let remaining = self.results.values().filter(|r| r.is_none()).count();
        if remaining > 0 || !matches!(self.phase, Phase::Evaluation | Phase::Reevaluation) {
            return Ok(Progress::Waiting { remaining });
        }
        self.commit();
        if self.phase == Phase::Evaluation {
            let requests = self.start_reevaluation();
            if requests > 0 {
                return Ok(Progress::Reevaluate { requests });
            }
        }
        self.phase = Phase::Complete;
        Ok(Progress::GenerationComplete {
            generation: self.generation,
            last: self.generation >= self.config.generations,
        })
    }

    /// The current generation as the campaign persists and streams it.
    pub fn snapshot(&self) -> GenerationSnapshot {
        let threshold = self.population.threshold();
        let positions = if self.ranking.len() == self.slots.len() {
            Some(select::positions(&self.ranking))
        } else {
            None
        };
        let individuals: Vec<IndividualView> = self
            .slots
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let ind = self.population.get(s.id);
                IndividualView {
                    slot: i,
                    id: s.id,
                    lisp: s.expr.to_lisp(),
                    depth: s.expr.depth(),
                    size: s.expr.size(),
                    parents: s.parents.clone(),
                    operation: s.operation,
                    first_generation: ind.map_or(self.generation, |x| x.first_generation),
                    evaluations: ind.map_or_else(Vec::new, |x| x.evaluations.clone()),
                    cost: ind.and_then(|x| x.cost(threshold)),
                    bad: ind.is_some_and(|x| x.is_bad(threshold)),
                    rank: positions.as_ref().map(|p| p[i]),
                }
            })
            .collect();
        let stats = GenerationStats::from_costs(
            individuals.len(),
            individuals
                .iter()
                .map(|v| (v.cost.is_some(), v.bad, v.cost.unwrap_or(f64::NAN))),
        );
        GenerationSnapshot {
            generation: self.generation,
            phase: self.phase,
            best: self.ranking.first().map(|&s| individuals[s].clone()),
            individuals,
            stats,
            breeding: self.breeding,
        }
    }

    fn id_of(&self, expr: &Expr) -> IndividualId {
        IndividualId(expr.canonical_hash(Some(self.config.constants.precision)))
    }

    /// Ramped half-and-half, duplicates (canonical, and behavioural when on) redrawn.
    fn initial_generation(&mut self) {
        let n = self.config.population_size(1);
        let mut rng = stream(self.config.seed, Purpose::Initial, &[]);
        let mut seen = HashSet::with_capacity(n);
        let mut behaviours = HashSet::with_capacity(n);
        let mut stats = BreedStats::default();
        let generator = self.variation.generator().clone();
        let mut slots = Vec::with_capacity(n);
        for i in 0..n {
            let (method, depth) = generator.ramp(i);
            // The law space at small depths can be tiny; give up redrawing after a while.
            let mut attempts = 0;
            let (expr, id) = loop {
                let e = generator.expr(&mut rng, method, depth);
                let id = self.id_of(&e);
                attempts += 1;
                // A structural duplicate needs no fingerprint (1000 interpreted points): its
                // behaviour is already in the set.
                let known = seen.contains(&id);
                let fp = self
                    .fingerprinter
                    .as_ref()
                    .filter(|_| !known)
                    .map(|f| f.fingerprint(&e));
                let duplicate = known || fp.is_some_and(|h| behaviours.contains(&h));
                if !duplicate || attempts >= MAX_DUPLICATE_REDRAWS {
                    if duplicate {
                        stats.duplicates_accepted += 1;
                    }
                    seen.insert(id);
                    if let Some(h) = fp {
                        behaviours.insert(h);
                    }
                    break (e, id);
                }
                stats.duplicate_redraws += 1;
            };
            slots.push(Slot {
                id,
                expr,
                parents: Vec::new(),
                operation: Operation::Random,
            });
        }
        self.install(slots, stats);
    }

    fn install(&mut self, slots: Vec<Slot>, stats: BreedStats) {
        for s in &slots {
            self.population
                .register(s.id, &s.expr, self.generation, &s.parents, s.operation);
        }
        self.slots = slots;
        self.breeding = stats;
        self.ranking.clear();
    }

    fn request(&self, slot: usize, repetition: u32, phase: Phase) -> Pending {
        let id = RequestId {
            generation: self.generation as u32,
            slot: slot as u32,
            repetition,
        };
        Pending {
            id,
            individual: self.slots[slot].id,
            seed: derive_seed(
                self.config.seed,
                Purpose::Evaluation,
                &[self.generation as u64, slot as u64, repetition as u64],
            ),
            phase,
        }
    }

    fn start_batch(&mut self, batch: Vec<Pending>, phase: Phase) {
        self.results = batch.iter().map(|r| (r.id, None)).collect();
        self.batch = batch;
        self.phase = phase;
    }

    fn start_evaluation(&mut self) {
        let batch = (0..self.slots.len())
            .map(|s| self.request(s, 0, Phase::Evaluation))
            .collect();
        self.start_batch(batch, Phase::Evaluation);
    }

    /// Requests for the best distinct, non-bad individuals; returns their number.
    fn start_reevaluation(&mut self) -> usize {
        let r = self.config.reevaluation;
        if r.best == 0 || r.times == 0 {
            return 0;
        }
        let mut chosen = Vec::new();
        let mut ids = HashSet::new();
        for &s in &self.ranking {
            if chosen.len() == r.best {
                break;
            }
            let id = self.slots[s].id;
            if self.population.key(id).0 {
                break; // bad values rank last: no good ones left
            }
            if ids.insert(id) {
                chosen.push(s);
            }
        }
        if chosen.is_empty() {
            return 0;
        }
        chosen.sort_unstable();
        let batch: Vec<Pending> = chosen
            .iter()
            .flat_map(|&s| (1..=r.times as u32).map(move |k| (s, k)))
            .map(|(s, k)| self.request(s, k, Phase::Reevaluation))
            .collect();
        let n = batch.len();
        self.start_batch(batch, Phase::Reevaluation);
        n
    }

    /// Append the batch's results in request order and re-rank the generation.
    fn commit(&mut self) {
        for r in &self.batch {
            if let Some(Some(cost)) = self.results.get(&r.id) {
                self.population
                    .add_evaluation(r.individual, r.id, r.seed, *cost);
            }
        }
        let keys: Vec<(bool, f64)> = self
            .slots
            .iter()
            .map(|s| self.population.key(s.id))
            .collect();
        self.ranking = select::rank(&keys);
    }

    /// The next generation from the current one: elites, then operations drawn by probability.
    fn breed(&mut self) {
        let next = self.generation + 1;
        let n = self.config.population_size(next);
        let mut rng = stream(self.config.seed, Purpose::Breed, &[next as u64]);
        let positions = select::positions(&self.ranking);
        let dedup = self.config.duplicates == DuplicatePolicy::EveryGeneration;
        let mut stats = BreedStats::default();
        let mut slots: Vec<Slot> = Vec::with_capacity(n);
        let mut seen = HashSet::with_capacity(n);
        let mut behaviours = HashSet::new();

        let mut elite_ids = HashSet::new();
        for &s in &self.ranking {
            if slots.len() >= self.config.elitism.min(n) {
                break;
            }
            let src = &self.slots[s];
            if elite_ids.insert(src.id) {
                slots.push(Slot {
                    id: src.id,
                    expr: src.expr.clone(),
                    parents: vec![src.id],
                    operation: Operation::Elitism,
                });
                seen.insert(src.id);
                if let Some(f) = &self.fingerprinter
                    && dedup
                {
                    behaviours.insert(f.fingerprint(&src.expr));
                }
            }
        }
        stats.elites = slots.len();

        let p = self.config.probabilities;
        let mut redraws = 0usize;
        while slots.len() < n {
            let children = self.breed_once(&mut rng, &positions, &mut stats, p);
            for child in children {
                if slots.len() >= n {
                    break;
                }
                if dedup {
                    let known = seen.contains(&child.id);
                    let fp = self
                        .fingerprinter
                        .as_ref()
                        .filter(|_| !known)
                        .map(|f| f.fingerprint(&child.expr));
                    let duplicate = known || fp.is_some_and(|h| behaviours.contains(&h));
                    if duplicate && redraws < MAX_DUPLICATE_REDRAWS {
                        redraws += 1;
                        stats.duplicate_redraws += 1;
                        continue;
                    }
                    if duplicate {
                        stats.duplicates_accepted += 1;
                    }
                    seen.insert(child.id);
                    if let Some(h) = fp {
                        behaviours.insert(h);
                    }
                }
                redraws = 0;
                slots.push(child);
            }
        }
        self.generation = next;
        self.install(slots, stats);
    }

    /// One operation draw: one child (replication, mutation) or two (crossover).
    fn breed_once(
        &self,
        rng: &mut ChaCha8Rng,
        positions: &[usize],
        stats: &mut BreedStats,
        p: crate::gp::config::Probabilities,
    ) -> Vec<Slot> {
        let t = self.config.tournament_size;
        let x: f64 = rng.random_range(0.0..1.0);
        let replicate = |s: usize| {
            let src = &self.slots[s];
            Slot {
                id: src.id,
                expr: src.expr.clone(),
                parents: vec![src.id],
                operation: Operation::Replication,
            }
        };
        if x < p.replication {
            stats.replication_draws += 1;
            vec![replicate(select::tournament(rng, positions, t))]
        } else if x < p.replication + p.crossover {
            stats.crossover_draws += 1;
            let a = select::tournament(rng, positions, t);
            // Two different slots, as OpenMLC (a few tries: a population of one has no second).
            let mut b = select::tournament(rng, positions, t);
            for _ in 0..self.config.retries {
                if b != a {
                    break;
                }
                b = select::tournament(rng, positions, t);
            }
            let (pa, pb) = (&self.slots[a], &self.slots[b]);
            match self.variation.crossover(rng, &pa.expr, &pb.expr) {
                Some((ca, cb)) => {
                    let parents = vec![pa.id, pb.id];
                    vec![
                        Slot {
                            id: self.id_of(&ca),
                            expr: ca,
                            parents: parents.clone(),
                            operation: Operation::Crossover,
                        },
                        Slot {
                            id: self.id_of(&cb),
                            expr: cb,
                            parents,
                            operation: Operation::Crossover,
                        },
                    ]
                }
                None => {
                    stats.crossover_fallbacks += 1;
                    vec![replicate(a), replicate(b)]
                }
            }
        } else {
            stats.mutation_draws += 1;
            let a = select::tournament(rng, positions, t);
            let kind = self.variation.mutation_kind(rng);
            let pa = &self.slots[a];
            match self.variation.mutate(rng, &pa.expr, kind) {
                Some(child) => vec![Slot {
                    id: self.id_of(&child),
                    expr: child,
                    parents: vec![pa.id],
                    operation: Operation::mutation(kind),
                }],
                None => {
                    stats.mutation_fallbacks += 1;
                    vec![replicate(a)]
                }
            }
        }
    }
}
