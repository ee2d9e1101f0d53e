//! The MLC loop of the paper (§3.3), persisted and resumable. Per generation: re-measure the
//! references (unforced flow; best open-loop forcing), evaluate every individual (JIT batch
//! compile, simulated plants in parallel on a rayon pool), normalise J with that generation's
//! references, re-evaluate the best (the GP engine decides which), breed. Every evaluation is
//! committed to the store in small batches as it arrives, so a `kill -9` loses only the batch in
//! flight.
//!
//! Resume replays: a fresh engine is asked for each batch, the committed results are told back
//! bit for bit (the exact cost is stored), and only the missing requests are evaluated, with the
//! seeds the engine derives from (campaign seed, generation, slot, repetition). References are a
//! function of (config, seed, generation) too, so a resumed campaign ends exactly where an
//! uninterrupted one does. This module never prints; it reports through [`Event`]s.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::Serialize;

use crate::gp::random::{Purpose, derive_seed};
use crate::gp::{Engine, EvalRequest, Expr, GenerationSnapshot, Phase, Progress, RequestId};
use crate::jit::Compiler;
use crate::law::{InputLayout, Law};
use crate::store::{
    CampaignStatus, EvaluationRow, IndividualRow, NewCampaign, OpenLoopRefRow, ReferenceRow,
    ReferenceRunRow, ReferenceUncertainty, Store, TraceRole, TraceRow,
};

mod rig;

use super::references::{self, UnforcedRun};

use super::config::{CampaignConfig, Objective, PlantKind, ReferencePolicy, StopRule};
use super::evaluate::{
    ConstantLaw, FINAL_SLOT, Outcome, UnforcedCosts, Worker, combine, j_of_cost,
};
use super::evaluator::{self, Collect, EvalOutcome, Evaluator, Request, RequestKey, Sink};
use super::event::{EndReason, EvaluationState, Event, EventKind, GenerationStatistics};
use super::open_loop_reference;
use super::summary::{Summary, summary};
use super::{CampaignError, PlantError};

/// Index tags of the seeds the campaign derives itself (the engine's evaluation seeds use
/// `[generation, slot, repetition]`, never an index this large first).
const TAG_REFERENCE: u64 = u64::MAX - 1;
/// Index tag of the final statistics' seeds (with the individual's hash and its evaluation
/// count).
const TAG_FINAL: u64 = u64::MAX - 3;

/// How a run is driven from outside.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Set to stop after the evaluations in flight; the campaign becomes `stopped` and resumes
    /// later where it left off.
    pub stop: Arc<AtomicBool>,
    /// Evaluations per transaction.
    pub commit_every: usize,
    /// Longest time an arrived evaluation waits for its commit.
    pub commit_interval: Duration,
    /// Worker threads for this run instead of the stored config's (results do not depend on
    /// it, so a resume may use another machine's cores).
    pub parallelism: Option<usize>,
    /// Set together with `stop` when the process shuts down: the run stops the same way, but
    /// the campaign keeps status `running`, so the next start resumes it as interrupted (a
    /// plain `stop` makes it `stopped`: a user's decision, not resumed by itself).
    pub interrupt: Arc<AtomicBool>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            stop: Arc::new(AtomicBool::new(false)),
            commit_every: 16,
            commit_interval: Duration::from_millis(200),
            parallelism: None,
            interrupt: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum RunEnd {
    Finished(Box<Summary>),
    Stopped,
}

/// Evaluations of a whole campaign that runs to `N_g`: every appearance plus the
/// re-evaluations of the best (at most; fewer when too few individuals are good).
pub fn expected_evaluations(cfg: &CampaignConfig) -> u64 {
    let gp = &cfg.gp;
    (1..=gp.generations)
        .map(|g| {
            let n = gp.population_size(g);
            (n + gp.reevaluation.best.min(n) * gp.reevaluation.times) as u64
        })
        .sum::<u64>()
        + final_evaluations_at_most(cfg)
}

/// Evaluations the final statistics add at most (each candidate from one evaluation to its
/// target).
fn final_evaluations_at_most(cfg: &CampaignConfig) -> u64 {
    let fs = &cfg.final_statistics;
    let n_ref = match cfg.references.open_loop {
        super::config::OpenLoopSource::None => 0,
        _ => cfg.gp.generations,
    };
    (fs.candidates * fs.min_evaluations.max(n_ref)) as u64
}

/// Store a new campaign (config as JSON, status `created`); returns its id.
pub fn create(store: &Store, cfg: &CampaignConfig) -> Result<i64, CampaignError> {
    cfg.validate()?;
    let json = serde_json::to_string(&cfg.resolved()).map_err(CampaignError::Json)?;
    Ok(store.create_campaign(&NewCampaign {
        name: &cfg.name,
        config_json: &json,
        seed: cfg.seed,
        code_version: super::CODE_VERSION,
    })?)
}

/// The newest campaign with this config (up to `parallelism` and `evaluator`, which change no
/// result) that has
/// not finished, to resume it, if any.
pub fn find_unfinished(store: &Store, cfg: &CampaignConfig) -> Result<Option<i64>, CampaignError> {
    let cfg = cfg.resolved();
    let same = |c: &crate::store::CampaignRow| {
        serde_json::from_str::<CampaignConfig>(&c.config_json).is_ok_and(|mut stored| {
            stored.parallelism = cfg.parallelism;
            // Where evaluations run changes no result either.
            stored.evaluator = cfg.evaluator.clone();
            stored.resolved() == cfg
        })
    };
    Ok(store
        .campaigns()?
        .into_iter()
        .find(|c| c.seed == cfg.seed && !matches!(c.status, CampaignStatus::Finished) && same(c))
        .map(|c| c.id))
}

/// Run (or resume) campaign `id` to its end or until `opts.stop` is set. Every event goes to
/// `on_event` on this thread, carrying the campaign's id. A run that ends on an error sets the
/// status `failed` (with the error as its message) and emits [`EventKind::Failed`] before it
/// returns the error; a stopped run emits `Ended { Stopped }` with status `stopped` (or still
/// `running` when `opts.interrupt` was set).
pub fn run(
    store: &mut Store,
    id: i64,
    opts: &RunOptions,
    on_event: &mut dyn FnMut(&Event),
) -> Result<RunEnd, CampaignError> {
    let started = Instant::now();
    let row = store.campaign(id)?.ok_or(CampaignError::NoCampaign(id))?;
    if row.status == CampaignStatus::Finished {
        return Ok(RunEnd::Finished(Box::new(summary(
            store,
            id,
            started.elapsed(),
        )?)));
    }
    let mut emit = |kind: EventKind| {
        on_event(&Event {
            campaign_id: id,
            kind,
        })
    };
    let result = run_stored(store, &row, opts, &mut emit);
    match result {
        Ok(RunEnd::Stopped) => {
            if !opts.interrupt.load(Ordering::SeqCst) {
                store.set_status(id, CampaignStatus::Stopped, None)?;
            }
            emit(EventKind::Ended {
                reason: EndReason::Stopped,
            });
            Ok(RunEnd::Stopped)
        }
        Ok(RunEnd::Finished(_)) => Ok(RunEnd::Finished(Box::new(summary(
            store,
            id,
            started.elapsed(),
        )?))),
        Err(e) => {
            let error = e.to_string();
            // Best effort: the error itself is what the caller needs to see.
            let _ = store.set_status(id, CampaignStatus::Failed, Some(&error));
            emit(EventKind::Failed { error });
            Err(e)
        }
    }
}

/// The run of a stored, unfinished campaign, up to its end, a stop or an error (whose status
/// the caller sets).
fn run_stored(
    store: &mut Store,
    row: &crate::store::CampaignRow,
    opts: &RunOptions,
    on_event: &mut dyn FnMut(EventKind),
) -> Result<RunEnd, CampaignError> {
    let id = row.id;
    let cfg: CampaignConfig = serde_json::from_str(&row.config_json)
        .map_err(|e| CampaignError::StoredConfig { id, source: e })?;
    cfg.validate()?;
    if row.code_version != super::CODE_VERSION {
        // A resume with other code may measure differently; the reference check below stops
        // it if it does.
        tracing::warn!(
            campaign = id,
            stored = %row.code_version,
            running = super::CODE_VERSION,
            "resuming a campaign created by other code"
        );
    }
    store.set_status(id, CampaignStatus::Running, None)?;
    // A rig that cannot be reached fails the campaign too (with a status saying so).
    Runner::new(store, id, cfg.clone(), opts)
        .and_then(|r| r.run(on_event))
        .map_err(|e| rig::rig_error(&cfg, e))
}

/// References of one generation as the evaluations need them.
#[derive(Clone, Debug)]
struct GenRefs {
    generation: u32,
    /// The estimate J is normalised by, one entry per flow condition.
    unforced: Vec<UnforcedCosts>,
    /// The estimate as stored, and its uncertainty.
    row: ReferenceRow,
    uncertainty: ReferenceUncertainty,
}

struct Runner<'s> {
    store: &'s mut Store,
    id: i64,
    cfg: CampaignConfig,
    opts: &'s RunOptions,
    pool: Arc<rayon::ThreadPool>,
    /// Where the evaluations of laws run (`None` on a rig, whose laws run one at a time on
    /// `tracer`).
    evaluator: Option<Box<dyn Evaluator>>,
    compiler: Compiler,
    layout: InputLayout,
    /// A worker with traces on, for references and the figures of each generation's best.
    tracer: Option<Worker>,
    /// The plants the open-loop reference is measured on (built at its first measurement).
    open_loop_plants: Option<open_loop_reference::OpenLoopPlants>,
    /// Workers for the unforced reference runs after the first (which runs on `tracer`).
    reference_workers: Vec<Worker>,
    refs: Option<GenRefs>,
    /// Best J per completed generation (for the convergence rule).
    history: Vec<f64>,
    open_loop: Option<(f64, f64)>,
}

impl<'s> Runner<'s> {
    fn new(
        store: &'s mut Store,
        id: i64,
        cfg: CampaignConfig,
        opts: &'s RunOptions,
    ) -> Result<Runner<'s>, CampaignError> {
        // A rig runs one law at a time (run/rig.rs), whatever the options say.
        let threads = match cfg.plant {
            PlantKind::Rig => 1,
            _ => opts.parallelism.unwrap_or(cfg.parallelism),
        };
        let pool = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?,
        );
        let evaluator = match cfg.plant {
            PlantKind::Rig => None,
            _ => Some(evaluator::build(&cfg, pool.clone())?),
        };
        // On a rig this is the one connection every run of the campaign goes through.
        // A command plant runs in the user's program: nothing to trace here.
        let tracer = match cfg.plant {
            PlantKind::Command => None,
            _ => Some(Worker::new(&cfg, true)?),
        };
        let layout = cfg.gp_config().inputs;
        Ok(Runner {
            store,
            id,
            opts,
            pool,
            evaluator,
            compiler: Compiler::new()?,
            layout,
            tracer,
            open_loop_plants: None,
            reference_workers: Vec::new(),
            refs: None,
            history: Vec::new(),
            open_loop: None,
            cfg,
        })
    }

    fn stopping(&self) -> bool {
        self.opts.stop.load(Ordering::Relaxed)
    }

    fn run(mut self, on_event: &mut dyn FnMut(EventKind)) -> Result<RunEnd, CampaignError> {
        let committed = self.store.evaluation_count(self.id)?;
        on_event(EventKind::Started {
            resumed: committed > 0 || !self.store.generations(self.id)?.is_empty(),
            committed,
            expected: expected_evaluations(&self.cfg),
            generations: self.cfg.gp.generations,
        });
        self.open_loop = open_loop_reference::reference_forcing(
            self.store,
            self.id,
            &self.cfg,
            &self.pool,
            &self.opts.stop,
            on_event,
        )?;
        if self.stopping() {
            return Ok(RunEnd::Stopped);
        }
        let mut engine = Engine::new(self.cfg.gp_config())?;
        loop {
            if self.stopping() {
                return Ok(RunEnd::Stopped);
            }
            let requests = engine.ask();
            if requests.is_empty() {
                break;
            }
            let g = engine.generation() as u32;
            if engine.phase() == Phase::Evaluation {
                let snap = engine.snapshot();
                self.store
                    .insert_individuals(self.id, &individual_rows(&snap))?;
            }
            let stored: HashMap<(u32, u32), EvaluationRow> = self
                .store
                .evaluations_in_generation(self.id, g)?
                .into_iter()
                .map(|e| ((e.slot, e.repetition), e))
                .collect();
            let (done, todo): (Vec<&EvalRequest>, Vec<&EvalRequest>) = requests
                .iter()
                .partition(|r| stored.contains_key(&(r.id.slot, r.id.repetition)));
            let have_generation_row = self.store.generation(self.id, g)?.is_some();
            if !todo.is_empty() || !have_generation_row {
                let t0 = Instant::now();
                self.ensure_references(g, have_generation_row, on_event)?;
                tracing::debug!(
                    generation = g,
                    ms = t0.elapsed().as_secs_f64() * 1e3,
                    "references"
                );
            }
            let mut progress = None;
            if !done.is_empty() {
                let mut told = Vec::with_capacity(done.len());
                for r in &done {
                    let e = &stored[&(r.id.slot, r.id.repetition)];
                    if e.seed != r.seed || e.individual != r.individual.0 {
                        return Err(CampaignError::Diverged {
                            id: self.id,
                            generation: g,
                            what: format!(
                                "stored evaluation {} does not match the engine's request",
                                r.id
                            ),
                        });
                    }
                    told.push((r.id, e.cost));
                    on_event(EventKind::Evaluation {
                        generation: g,
                        slot: r.id.slot,
                        repetition: r.id.repetition,
                        individual: r.individual.to_string(),
                        j: e.j,
                        cost: e.cost,
                        bad: e.bad,
                        replayed: true,
                    });
                }
                progress = Some(engine.tell(told)?);
            }
            if !todo.is_empty() {
                let refs = self
                    .refs
                    .clone()
                    .ok_or(CampaignError::Internal("references missing"))?;
                let results = self.evaluate_batch(&todo, &refs, on_event)?;
                let complete = results.len() == todo.len();
                if !results.is_empty() {
                    progress = Some(engine.tell(results)?);
                }
                if !complete {
                    return Ok(RunEnd::Stopped);
                }
            }
            if let Some(Progress::GenerationComplete { generation, .. }) = progress {
                let snap = engine.snapshot();
                if let Some(reason) =
                    self.complete_generation(generation as u32, &snap, on_event)?
                {
                    return self.finish(reason, &snap, on_event);
                }
            }
        }
        let snap = engine.snapshot();
        self.finish(EndReason::Finished, &snap, on_event)
    }

    fn finish(
        &mut self,
        reason: EndReason,
        last: &GenerationSnapshot,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<RunEnd, CampaignError> {
        if !self.final_statistics(last, on_event)? {
            return Ok(RunEnd::Stopped);
        }
        let message = reason.message(&self.cfg);
        self.store
            .set_status(self.id, CampaignStatus::Finished, message.as_deref())?;
        on_event(EventKind::Ended { reason });
        Ok(RunEnd::Finished(Box::new(summary(
            self.store,
            self.id,
            Duration::ZERO,
        )?)))
    }

    /// Re-evaluate the best candidates of the last generation `last` until each has its target
    /// number of evaluations (the final statistics). Stored as generation `last + 1` with slots
    /// from [`FINAL_SLOT`], normalised by the last generation's references; a resume evaluates
    /// only what is missing, with the same seeds. False when a stop interrupted it.
    fn final_statistics(
        &mut self,
        last: &GenerationSnapshot,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<bool, CampaignError> {
        let fs = self.cfg.final_statistics.clone();
        if fs.candidates == 0 || last.individuals.is_empty() {
            return Ok(true);
        }
        let g = last.generation as u32;
        let n_ref = self
            .store
            .generations(self.id)?
            .iter()
            .filter(|r| r.open_loop.is_some())
            .count();
        let target = fs.min_evaluations.max(n_ref);
        let mut ranked: Vec<&crate::gp::population::IndividualView> = last
            .individuals
            .iter()
            .filter(|v| !v.bad && v.rank.is_some())
            .collect();
        ranked.sort_by_key(|v| v.rank);
        let mut seen = std::collections::HashSet::new();
        ranked.retain(|v| seen.insert(v.id));
        let mut requests = Vec::new();
        for (i, v) in ranked.iter().take(fs.candidates).enumerate() {
            let expr = Expr::parse_with_layout(&v.lisp, &self.layout)?;
            let have = v.evaluations.len();
            // At least one final evaluation each, so the store records who the candidates
            // were (the summary picks the winner among them).
            for r in 0..target.saturating_sub(have).max(1) {
                requests.push(EvalRequest {
                    id: RequestId {
                        generation: g + 1,
                        slot: FINAL_SLOT + i as u32,
                        repetition: r as u32,
                    },
                    individual: v.id,
                    expr: expr.clone(),
                    seed: derive_seed(
                        self.cfg.seed,
                        Purpose::Evaluation,
                        &[TAG_FINAL, v.id.0, (have + r) as u64],
                    ),
                    phase: Phase::Reevaluation,
                });
            }
        }
        let stored: std::collections::HashSet<(u32, u32)> = self
            .store
            .evaluations_in_generation(self.id, g + 1)?
            .into_iter()
            .map(|e| (e.slot, e.repetition))
            .collect();
        let todo: Vec<&EvalRequest> = requests
            .iter()
            .filter(|r| !stored.contains(&(r.id.slot, r.id.repetition)))
            .collect();
        if todo.is_empty() {
            return Ok(true);
        }
        if self.stopping() {
            return Ok(false);
        }
        self.ensure_references(g, true, on_event)?;
        let refs = self
            .refs
            .clone()
            .ok_or(CampaignError::Internal("references missing"))?;
        let results = self.evaluate_batch(&todo, &refs, on_event)?;
        Ok(results.len() == todo.len())
    }

    /// Seeds of generation `g`'s reference runs (generation 1's under the `once` policy).
    fn reference_seed(&self, g: u32, which: u64) -> u64 {
        let g = match self.cfg.reference_policy() {
            ReferencePolicy::EveryGeneration | ReferencePolicy::Pooled => g,
            ReferencePolicy::Once => 1,
        };
        derive_seed(
            self.cfg.seed,
            Purpose::Evaluation,
            &[TAG_REFERENCE, u64::from(g), which],
        )
    }

    /// Measure generation `g`'s references, or re-measure and check them against the stored row
    /// when a resume has evaluations left to do in `g`.
    fn ensure_references(
        &mut self,
        g: u32,
        stored: bool,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<(), CampaignError> {
        if self.refs.as_ref().is_some_and(|r| r.generation == g) {
            return Ok(());
        }
        if self.cfg.plant == PlantKind::Rig {
            return self.rig_references(g, stored, on_event);
        }
        let command = self.cfg.plant == PlantKind::Command;
        let zero = ConstantLaw {
            n_inputs: self.layout.len(),
            value: 0.0,
        };
        // Under `once`, later generations reuse generation 1's estimate.
        let previous = match (self.cfg.reference_policy(), &self.refs) {
            (ReferencePolicy::Once, Some(prev)) => Some(prev.clone()),
            _ => None,
        };
        let seeds = match previous {
            Some(_) => Vec::new(),
            None => self.unforced_seeds(g),
        };
        let seed_o = self.reference_seed(g, 1);
        if self.open_loop.is_some() && self.open_loop_plants.is_none() {
            self.open_loop_plants = Some(open_loop_reference::OpenLoopPlants::new(&self.cfg)?);
        }
        while self.reference_workers.len() + 1 < seeds.len() {
            self.reference_workers.push(Worker::new(&self.cfg, false)?);
        }
        // The unforced runs and the open-loop run are independent: all in parallel (the
        // open-loop one is normalised by the unforced estimate afterwards).
        if command {
            let measured = self.measure_references(g, &seeds)?;
            return self.settle_references(g, stored, previous, &seeds, measured, None, on_event);
        }
        let tracer = self
            .tracer
            .as_mut()
            .ok_or(CampaignError::Internal("no tracer"))?;
        let (extra, plants, cfg, forcing) = (
            &mut self.reference_workers,
            &mut self.open_loop_plants,
            &self.cfg,
            self.open_loop,
        );
        let (measured, open_loop_raw) = self.pool.install(|| {
            rayon::join(
                || -> Result<Vec<UnforcedRun>, CampaignError> {
                    let Some((&first, rest)) = seeds.split_first() else {
                        return Ok(Vec::new());
                    };
                    let (first, rest) = rayon::join(
                        || tracer.unforced(&zero, first),
                        || {
                            extra
                                .par_iter_mut()
                                .zip(rest)
                                .map(|(w, &s)| w.unforced(&zero, s))
                                .collect::<Result<Vec<_>, _>>()
                        },
                    );
                    let mut runs = vec![first?];
                    runs.extend(rest?);
                    Ok(runs)
                },
                || match (forcing, plants.as_mut()) {
                    (Some((f, dc)), Some(p)) => {
                        open_loop_reference::measure_raw(p, cfg, f, dc, seed_o).map(Some)
                    }
                    _ => Ok(None),
                },
            )
        });
        let (measured, open_loop_raw) = (measured?, open_loop_raw?);
        self.settle_references(
            g,
            stored,
            previous,
            &seeds,
            measured,
            open_loop_raw.map(|raw| (raw, seed_o)),
            on_event,
        )
    }

    /// The unforced runs of generation `g` with `seeds` through the evaluator (a command plant:
    /// the zero law in the user's program), in the order of the seeds.
    fn measure_references(
        &mut self,
        g: u32,
        seeds: &[u64],
    ) -> Result<Vec<UnforcedRun>, CampaignError> {
        let zero = Expr::parse_with_layout("0", &self.layout)?;
        let batch: Vec<Request> = seeds
            .iter()
            .enumerate()
            .map(|(i, &seed)| {
                let key = RequestKey::Reference {
                    generation: g,
                    run: i as u32,
                };
                Request::new(key, zero.clone(), seed)
            })
            .collect();
        let evaluator = self
            .evaluator
            .as_mut()
            .ok_or(CampaignError::Internal("no evaluator"))?;
        let never = AtomicBool::new(false);
        let mut sink = Collect(Vec::new(), self.opts.commit_interval);
        evaluator::evaluate_with_retry(
            evaluator.as_mut(),
            self.cfg.retry,
            &batch,
            &never,
            &mut sink,
        )?;
        let mut runs = Vec::with_capacity(seeds.len());
        for r in &batch {
            let o = sink
                .0
                .iter()
                .find(|o| o.key == r.key)
                .ok_or(CampaignError::Internal(
                    "a reference run without an outcome",
                ))?;
            match &o.result {
                Ok(raws) => runs.push(
                    raws.iter()
                        .map(|x| UnforcedCosts {
                            k: x.k,
                            w: x.w,
                            own: x.own,
                        })
                        .collect(),
                ),
                // Without its reference a generation cannot be normalised.
                Err(f) => {
                    return Err(PlantError::ReferenceFailed {
                        key: r.key,
                        attempts: o.attempt,
                        reason: f.reason.clone(),
                    }
                    .into());
                }
            }
        }
        Ok(runs)
    }

    /// Estimate, store (or check against the stored row) and adopt generation `g`'s references
    /// from its measured unforced runs and the open-loop run's raw numbers with its seed.
    #[allow(clippy::too_many_arguments)]
    fn settle_references(
        &mut self,
        g: u32,
        stored: bool,
        previous: Option<GenRefs>,
        seeds: &[u64],
        measured: Vec<UnforcedRun>,
        open_loop_raw: Option<(Vec<super::evaluate::Raw>, u64)>,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<(), CampaignError> {
        let keep_traces = g == 1 && self.cfg.stores_traces();
        let zero = ConstantLaw {
            n_inputs: self.layout.len(),
            value: 0.0,
        };
        let (unforced, unforced_row, uncertainty, run_rows) = match previous {
            Some(p) => (p.unforced, p.row, p.uncertainty, Vec::new()),
            None => self.estimate(g, seeds, measured)?,
        };
        if keep_traces && !stored {
            self.store_trace(1, TraceRole::Unforced, &zero, seeds[0], &unforced)?;
        }
        let open_loop = match (self.open_loop, open_loop_raw) {
            (None, _) | (_, None) => None,
            (Some((f, dc)), Some((raw, seed_o))) => {
                let o = open_loop_reference::normalise(&self.cfg, &raw, &unforced);
                if keep_traces && !stored {
                    open_loop_reference::store_trace(
                        self.store, self.id, &self.cfg, f, dc, seed_o,
                    )?;
                }
                Some(OpenLoopRefRow {
                    f,
                    dc,
                    measured: ReferenceRow {
                        seed: seed_o,
                        j: o.j,
                        k: o.k,
                        w: o.w,
                    },
                })
            }
        };
        if stored {
            let row = self
                .store
                .generation(self.id, g)?
                .ok_or(CampaignError::Internal("generation row vanished"))?;
            if !same_reference(&row.unforced, &unforced_row)
                || row
                    .open_loop
                    .map(|o| (o.f, o.dc, o.measured.seed, o.measured.j.to_bits()))
                    != open_loop.map(|o| (o.f, o.dc, o.measured.seed, o.measured.j.to_bits()))
            {
                return Err(CampaignError::Diverged {
                    id: self.id,
                    generation: g,
                    what: "re-measured references differ from the stored ones (did the code or \
                           the plant change?)"
                        .into(),
                });
            }
        } else {
            self.store.begin_generation_with_runs(
                self.id,
                g,
                &unforced_row,
                &uncertainty,
                &run_rows,
                open_loop.as_ref(),
            )?;
        }
        self.adopt_references(
            g,
            GenRefs {
                generation: g,
                unforced,
                row: unforced_row,
                uncertainty,
            },
            open_loop,
            on_event,
        );
        Ok(())
    }

    /// The seeds of generation `g`'s unforced runs.
    fn unforced_seeds(&self, g: u32) -> Vec<u64> {
        (0..self.cfg.references.runs)
            .map(|i| self.reference_seed(g, references::unforced_seed_index(i)))
            .collect()
    }

    /// Generation `g`'s unforced estimate from its `measured` runs (with `seeds`) under the
    /// campaign's policy, the estimate as stored, its uncertainty, and the run rows to store.
    fn estimate(
        &self,
        g: u32,
        seeds: &[u64],
        measured: Vec<UnforcedRun>,
    ) -> Result<
        (
            Vec<UnforcedCosts>,
            ReferenceRow,
            ReferenceUncertainty,
            Vec<ReferenceRunRow>,
        ),
        CampaignError,
    > {
        let policy = self.cfg.reference_policy();
        // Under `once` a later generation re-measures generation 1's runs (after a resume):
        // nothing new to pool or store.
        let repeat = policy == ReferencePolicy::Once && g > 1;
        let earlier = if repeat {
            Vec::new()
        } else {
            references::runs_before(&self.store.reference_runs(self.id)?, g)
        };
        let mut history = earlier;
        let from = history.len();
        history.extend(measured);
        let averaged = match policy {
            ReferencePolicy::Pooled => &history[..],
            ReferencePolicy::EveryGeneration | ReferencePolicy::Once => &history[from..],
        };
        let (unforced, uncertainty) = references::estimate(averaged, &history);
        let first = *seeds
            .first()
            .ok_or(CampaignError::Internal("no unforced run"))?;
        let row = reference_row(self.cfg.goal, first, &unforced);
        let rows = if repeat {
            Vec::new()
        } else {
            references::run_rows(g, seeds, &history[from..])
        };
        Ok((unforced, row, uncertainty, rows))
    }

    /// Announce generation `g`'s references and make them the ones its evaluations are
    /// normalised with (simulated and rig paths alike).
    fn adopt_references(
        &mut self,
        g: u32,
        refs: GenRefs,
        open_loop: Option<OpenLoopRefRow>,
        on_event: &mut dyn FnMut(EventKind),
    ) {
        on_event(EventKind::References {
            generation: g,
            unforced: refs.row,
            uncertainty: refs.uncertainty,
            open_loop,
        });
        self.refs = Some(refs);
    }

    fn store_trace(
        &mut self,
        g: u32,
        role: TraceRole,
        law: &dyn Law,
        seed: u64,
        unforced: &[UnforcedCosts],
    ) -> Result<(), CampaignError> {
        let tracer = self
            .tracer
            .as_mut()
            .ok_or(CampaignError::Internal("no tracer"))?;
        let (_, traces, settle) = tracer.traced(law, seed, unforced)?;
        let dt = tracer.dt();
        let row = trace_row(g, role, seed, dt, self.cfg.trace_seconds, &traces, settle);
        self.store.put_trace(self.id, &row)?;
        Ok(())
    }

    /// Evaluate `todo` through the campaign's evaluator, committing as results arrive. Returns
    /// the (request, cost) pairs of what was evaluated: all of `todo` unless a stop was
    /// requested.
    fn evaluate_batch(
        &mut self,
        todo: &[&EvalRequest],
        refs: &GenRefs,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<Vec<(RequestId, f64)>, CampaignError> {
        if self.cfg.plant == PlantKind::Rig {
            return self.evaluate_on_rig(todo, refs, on_event);
        }
        let batch: Vec<Request> = todo
            .iter()
            .map(|r| Request::new(RequestKey::Law(r.id), r.expr.clone(), r.seed))
            .collect();
        let evaluator = self
            .evaluator
            .as_mut()
            .ok_or(CampaignError::Internal("no evaluator"))?;
        let mut sink = Committer {
            store: &mut *self.store,
            id: self.id,
            objective: self.cfg.goal,
            unforced: &refs.unforced,
            todo: todo.iter().map(|r| (r.id, *r)).collect(),
            pending: Vec::new(),
            results: Vec::with_capacity(todo.len()),
            commit_every: self.opts.commit_every.max(1),
            interval: self.opts.commit_interval,
            last_commit: Instant::now(),
            on_event,
        };
        evaluator::evaluate_with_retry(
            evaluator.as_mut(),
            self.cfg.retry,
            &batch,
            &self.opts.stop,
            &mut sink,
        )?;
        sink.flush()?;
        Ok(sink.results)
    }

    /// Persist a completed generation (best, statistics, the best's trace) unless a previous
    /// run did; apply the stop rules. Returns the reason to stop early, if any.
    fn complete_generation(
        &mut self,
        g: u32,
        snap: &GenerationSnapshot,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<Option<EndReason>, CampaignError> {
        let t0 = Instant::now();
        let best = snap.best.as_ref().ok_or(CampaignError::Internal(
            "a complete generation without a best",
        ))?;
        let cost = best.cost.unwrap_or(f64::NAN);
        let best_j = j_of_cost(self.cfg.goal, cost);
        let row = self.store.generation(self.id, g)?;
        let replayed = row.as_ref().is_some_and(|r| r.complete);
        let stats = GenerationStatistics::new(self.cfg.goal, &snap.stats, &snap.breeding);
        if !replayed {
            if self.cfg.stores_traces() {
                // A resume may land here with every evaluation of `g` committed and nothing
                // measured yet: the references (checked against the stored row) come first.
                self.ensure_references(g, row.is_some(), on_event)?;
                let refs = self
                    .refs
                    .clone()
                    .ok_or(CampaignError::Internal("references missing"))?;
                let law = self.compiler.compile(
                    &Expr::parse_with_layout(&best.lisp, &self.layout)?,
                    &self.layout,
                )?;
                let seed = best.evaluations.first().map_or(0, |e| e.seed);
                self.store_trace(g, TraceRole::Best, &law, seed, &refs.unforced)?;
            }
            self.store
                .complete_generation(self.id, g, best.id.0, best_j, &stats.to_json())?;
        }
        on_event(EventKind::Generation {
            generation: g,
            best: best.id.to_string(),
            best_lisp: best.lisp.clone(),
            best_j,
            median_j: stats.j.median,
            bad: snap.stats.bad,
            replayed,
            stats: Box::new(stats),
        });
        self.history.push(cost);
        tracing::debug!(
            generation = g,
            ms = t0.elapsed().as_secs_f64() * 1e3,
            "generation stored"
        );
        Ok(self.stop_reason())
    }

    fn stop_reason(&self) -> Option<EndReason> {
        stop_reason(&self.cfg.stop, self.cfg.goal, &self.history)
    }
}

/// The stop rules, from the history of each generation's best cost alone (so a resume stops at
/// the same generation): the best J reached `target_j`, or the best cost has not improved by
/// the relative `min_improvement` over the last `patience` generations.
fn stop_reason(rule: &StopRule, goal: Objective, history: &[f64]) -> Option<EndReason> {
    let last = *history.last()?;
    let g = history.len();
    let generation = g as u32;
    if let Some(target) = rule.target_j {
        let reached = if goal.is_max() {
            j_of_cost(goal, last) >= target
        } else {
            last <= target
        };
        if reached {
            return Some(EndReason::TargetReached { generation });
        }
    }
    if let Some(p) = rule.patience
        && g > p
    {
        let before = history[g - 1 - p];
        if last >= before * (1.0 - rule.min_improvement) {
            return Some(EndReason::Converged { generation });
        }
    }
    None
}

/// The unforced reference as stored: means over the flow conditions; J is the goal's figure of
/// the unforced flow itself (1 for K/W goals, the own cost for verification plants).
fn reference_row(goal: Objective, seed: u64, unforced: &[UnforcedCosts]) -> ReferenceRow {
    let n = unforced.len().max(1) as f64;
    let k = unforced.iter().map(|u| u.k).sum::<f64>() / n;
    let w = unforced.iter().map(|u| u.w).sum::<f64>() / n;
    let j = match goal.goal() {
        Some(g) => {
            unforced
                .iter()
                .map(|u| {
                    g.j(
                        crate::analysis::j_k(u.k, u.k),
                        crate::analysis::j_w(u.w, u.w),
                    )
                })
                .sum::<f64>()
                / n
        }
        None => unforced.iter().map(|u| u.own).sum::<f64>() / n,
    };
    ReferenceRow { seed, j, k, w }
}

fn same_reference(a: &ReferenceRow, b: &ReferenceRow) -> bool {
    let bits = |r: &ReferenceRow| (r.seed, r.j.to_bits(), r.k.to_bits(), r.w.to_bits());
    // NaN (no K/W on a verification plant) is stored as NULL and read back as the canonical NaN.
    let canon = |r: &ReferenceRow| ReferenceRow {
        seed: r.seed,
        j: if r.j.is_nan() { f64::NAN } else { r.j },
        k: if r.k.is_nan() { f64::NAN } else { r.k },
        w: if r.w.is_nan() { f64::NAN } else { r.w },
    };
    bits(&canon(a)) == bits(&canon(b))
}

/// The unforced estimate (one entry per flow condition) that generation `g` of a stored
/// campaign normalised its J by, recomputed bit for bit from the stored reference runs; `None`
/// for a campaign stored before the runs were kept.
pub(crate) fn stored_unforced_estimate(
    store: &Store,
    id: i64,
    cfg: &CampaignConfig,
    g: u32,
) -> Result<Option<Vec<UnforcedCosts>>, CampaignError> {
    let rows = store.reference_runs(id)?;
    let runs = references::averaged_runs(&rows, cfg.reference_policy(), g);
    if runs.is_empty() {
        return Ok(None);
    }
    Ok(Some(references::estimate(&runs, &[]).0))
}

/// The campaign's side of a batch: each outcome normalised with the generation's references,
/// queued for the store, told to GP (by the caller) and announced; commits every
/// `commit_every` outcomes or `interval`.
struct Committer<'a, 'e> {
    store: &'a mut Store,
    id: i64,
    objective: Objective,
    unforced: &'a [UnforcedCosts],
    /// The batch's requests by key; an outcome removes its request, so a duplicate is noticed.
    todo: HashMap<RequestId, &'a EvalRequest>,
    pending: Vec<EvaluationRow>,
    results: Vec<(RequestId, f64)>,
    commit_every: usize,
    interval: Duration,
    last_commit: Instant,
    on_event: &'e mut dyn FnMut(EventKind),
}

impl Committer<'_, '_> {
    fn flush(&mut self) -> Result<(), CampaignError> {
        if !self.pending.is_empty() {
            self.store.insert_evaluations(self.id, &self.pending)?;
            self.pending.clear();
        }
        self.last_commit = Instant::now();
        Ok(())
    }
}

impl Sink for Committer<'_, '_> {
    fn outcome(&mut self, o: EvalOutcome) -> Result<(), CampaignError> {
        let RequestKey::Law(rid) = o.key else {
            return Err(CampaignError::Internal(
                "a reference outcome in a batch of laws",
            ));
        };
        let Some(r) = self.todo.remove(&rid) else {
            // A second outcome of the same request (a resubmitted task whose first run also
            // finished): the first one counts.
            tracing::warn!(request = %rid, "a second outcome of one request ignored");
            return Ok(());
        };
        let (out, reason) = match o.result {
            Ok(raws) => (
                Outcome {
                    wall_ns: o.wall_ns,
                    ..combine(self.objective, &raws, self.unforced)
                },
                None,
            ),
            Err(f) => (Outcome::failed(o.wall_ns), Some(f.reason)),
        };
        record(
            r,
            &out,
            reason,
            &mut self.pending,
            &mut self.results,
            self.on_event,
        );
        if self.pending.len() >= self.commit_every || self.last_commit.elapsed() >= self.interval {
            self.flush()?;
        }
        Ok(())
    }

    fn idle(&mut self) -> Result<(), CampaignError> {
        self.flush()
    }

    fn poll_interval(&self) -> Duration {
        self.interval
    }

    fn state(&mut self, key: RequestKey, attempt: u32, state: &EvaluationState) {
        let (generation, slot, repetition, reference_run) = match key {
            RequestKey::Law(id) => (id.generation, Some(id.slot), Some(id.repetition), None),
            RequestKey::Reference { generation, run } => (generation, None, None, Some(run)),
        };
        (self.on_event)(EventKind::EvaluationState {
            generation,
            slot,
            repetition,
            reference_run,
            attempt,
            state: state.clone(),
        });
    }
}

/// Queue one fresh evaluation for the store, hand its cost to GP and announce it: the same for
/// the parallel (simulated) and the serial (rig) paths.
fn record(
    r: &EvalRequest,
    o: &Outcome,
    bad_reason: Option<String>,
    pending: &mut Vec<EvaluationRow>,
    results: &mut Vec<(RequestId, f64)>,
    on_event: &mut dyn FnMut(EventKind),
) {
    pending.push(evaluation_row(r, o, bad_reason));
    results.push((r.id, o.cost));
    on_event(EventKind::Evaluation {
        generation: r.id.generation,
        slot: r.id.slot,
        repetition: r.id.repetition,
        individual: r.individual.to_string(),
        j: o.j,
        cost: o.cost,
        bad: o.bad,
        replayed: false,
    });
}

fn evaluation_row(r: &EvalRequest, o: &Outcome, bad_reason: Option<String>) -> EvaluationRow {
    EvaluationRow {
        individual: r.individual.0,
        generation: r.id.generation,
        slot: r.id.slot,
        repetition: r.id.repetition,
        seed: r.seed,
        cost: o.cost,
        j: o.j,
        k: o.k,
        w: o.w,
        c_mu: o.c_mu,
        duty: o.duty,
        dominant_hz: o.dominant_hz,
        bad: o.bad,
        wall_ns: o.wall_ns,
        bad_reason,
    }
}

fn individual_rows(snap: &GenerationSnapshot) -> Vec<IndividualRow> {
    snap.individuals
        .iter()
        .map(|v| IndividualRow {
            hash: v.id.0,
            lisp: v.lisp.clone(),
            depth: v.depth,
            size: v.size as u32,
            parent_a: v.parents.first().map(|p| p.0),
            parent_b: v.parents.get(1).map(|p| p.0),
            operation: v.operation.name().to_string(),
            first_generation: v.first_generation as u32,
        })
        .collect()
}

/// The last `seconds` of the scoring window: the command, then every sensor.
pub(crate) fn trace_row(
    g: u32,
    role: TraceRole,
    seed: u64,
    dt: f64,
    seconds: f64,
    t: &crate::rt::Traces,
    settle: usize,
) -> TraceRow {
    let ticks = t.commands.len() / t.n_actuators.max(1);
    let scored = ticks.saturating_sub(settle);
    let n = ((seconds / dt).round() as usize)
        .clamp(1, scored.max(1))
        .min(ticks);
    let from = ticks - n;
    let mut channels = Vec::with_capacity(t.n_actuators + t.n_sensors);
    let mut data = Vec::with_capacity(n * (t.n_actuators + t.n_sensors));
    for a in 0..t.n_actuators {
        channels.push(if t.n_actuators == 1 {
            "b".to_string()
        } else {
            format!("b{a}")
        });
        data.extend((from..ticks).map(|k| t.commands[k * t.n_actuators + a] as f32));
    }
    for s in 0..t.n_sensors {
        channels.push(format!("u{s}"));
        // sensors[k + 1] is what the plant answered to command k.
        data.extend((from..ticks).map(|k| t.sensors[(k + 1) * t.n_sensors + s] as f32));
    }
    TraceRow {
        generation: g,
        role,
        seed,
        dt,
        channels,
        n_samples: n,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stop_rules() {
        let rule = |patience, min_improvement, target_j| StopRule {
            patience,
            min_improvement,
            target_j,
        };
        let none = rule(None, 0.0, None);
        assert_eq!(stop_reason(&none, Objective::MaxW, &[1.0, 0.5]), None);
        assert_eq!(stop_reason(&none, Objective::MaxW, &[]), None);
        // Costs 1/J: J = 2 then 2.5 reaches a target of 2.5 at generation 2.
        let t = rule(None, 0.0, Some(2.5));
        assert_eq!(stop_reason(&t, Objective::MaxW, &[0.5]), None);
        assert!(stop_reason(&t, Objective::MaxW, &[0.5, 0.4]).is_some());
        // A minimised cost reaches its target from above.
        let t = rule(None, 0.0, Some(0.01));
        assert!(stop_reason(&t, Objective::PlantCost, &[0.1, 0.02]).is_none());
        assert!(stop_reason(&t, Objective::PlantCost, &[0.1, 0.009]).is_some());
        // Patience 2: no improvement over two generations stops; a small one does not unless
        // it is below min_improvement.
        let p = rule(Some(2), 0.0, None);
        assert!(stop_reason(&p, Objective::MinK, &[1.0, 0.9]).is_none());
        assert!(stop_reason(&p, Objective::MinK, &[1.0, 0.9, 0.9, 0.9]).is_some());
        assert!(stop_reason(&p, Objective::MinK, &[1.0, 0.9, 0.9, 0.89]).is_none());
        let p = rule(Some(2), 0.05, None);
        assert!(stop_reason(&p, Objective::MinK, &[1.0, 0.9, 0.9, 0.89]).is_some());
        assert!(stop_reason(&p, Objective::MinK, &[1.0, 0.9, 0.9, 0.8]).is_none());
    }
}
