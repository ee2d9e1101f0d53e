//! The campaign loop's rig path: a rig is one experiment, so its laws run one at a time over the
//! runner's single connection (its tracer worker), and its references are measured on it every
//! generation — the unforced run (jets off) and the given open-loop forcing sent tick by tick.
//! A rig's measurement cannot be repeated bit for bit, so a resume takes the stored references
//! of a generation instead of re-measuring and comparing them. A step timeout or the rig's
//! watchdog makes an evaluation a bad value (the episode is invalid); a rig that does not answer
//! a RESET at all stops the campaign with [`CampaignError::Rig`]. It never spawns threads.

use std::time::Instant;

use crate::campaign::CampaignError;
use crate::campaign::config::{CampaignConfig, PlantKind, ReferencePolicy};
use crate::campaign::evaluate::{ConstantLaw, PeriodicLaw, Raw, RawRun, UnforcedCosts, combine};
use crate::gp::{EvalRequest, Expr, RequestId};
use crate::law::Law;
use crate::rt::{EpisodeStatus, RtError};
use crate::store::{EvaluationRow, OpenLoopRefRow, ReferenceRow, TraceRole};

use super::{EventKind, GenRefs, Runner, record, trace_row};

/// Attempts of a reference run before the campaign gives up on the rig.
const REFERENCE_ATTEMPTS: usize = 3;

/// A rig that did not answer a RESET (or the connection) is named as such.
pub(super) fn rig_error(cfg: &CampaignConfig, e: CampaignError) -> CampaignError {
    match (cfg.plant, e) {
        (PlantKind::Rig, CampaignError::Rt(RtError::Reset(fault))) => CampaignError::Rig {
            addr: cfg.rig.addr.clone(),
            what: format!(
                "no answer to RESET within {} ms ({fault:?}): the campaign stops here; what is \
                 committed is kept, resume it when the rig is back",
                cfg.rig.handshake_timeout_ms
            ),
        },
        (_, e) => e,
    }
}

impl Runner<'_> {
    fn rig_failure(&self, what: String) -> CampaignError {
        CampaignError::Rig {
            addr: self.cfg.rig.addr.clone(),
            what,
        }
    }

    /// Generation `g`'s references on the rig, or the stored ones when a resume finds them.
    pub(super) fn rig_references(
        &mut self,
        g: u32,
        stored: bool,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<(), CampaignError> {
        let row = if stored {
            self.store.generation(self.id, g)?
        } else {
            None
        };
        let (refs, open_loop) = match row {
            Some(r) => {
                let u = vec![UnforcedCosts {
                    k: r.unforced.k,
                    w: r.unforced.w,
                    own: f64::NAN,
                }];
                let refs = GenRefs {
                    generation: g,
                    unforced: u,
                    row: r.unforced,
                    uncertainty: r.unforced_uncertainty,
                };
                (refs, r.open_loop)
            }
            None => self.measure_rig_references(g)?,
        };
        self.adopt_references(g, refs, open_loop, on_event);
        Ok(())
    }

    fn measure_rig_references(
        &mut self,
        g: u32,
    ) -> Result<(GenRefs, Option<OpenLoopRefRow>), CampaignError> {
        let keep = g == 1 && self.cfg.trace_seconds > 0.0;
        let n = self.layout.len();
        let refs = match (self.cfg.reference_policy(), &self.refs) {
            (ReferencePolicy::Once, Some(prev)) => (
                GenRefs {
                    generation: g,
                    ..prev.clone()
                },
                Vec::new(),
            ),
            _ => {
                let zero = ConstantLaw {
                    n_inputs: n,
                    value: 0.0,
                };
                let seeds = self.unforced_seeds(g);
                let mut measured = Vec::with_capacity(seeds.len());
                for (i, &seed) in seeds.iter().enumerate() {
                    let keep = keep && i == 0;
                    let raw = self.rig_reference(g, TraceRole::Unforced, &|| zero, seed, keep)?;
                    measured.push(vec![UnforcedCosts {
                        k: raw.k,
                        w: raw.w,
                        own: f64::NAN,
                    }]);
                }
                let (unforced, row, uncertainty, rows) = self.estimate(g, &seeds, measured)?;
                let refs = GenRefs {
                    generation: g,
                    unforced,
                    row,
                    uncertainty,
                };
                (refs, rows)
            }
        };
        let (refs, run_rows) = refs;
        let unforced = &refs.unforced;
        let open_loop = match self.open_loop {
            None => None,
            Some((f, dc)) => {
                let seed_o = self.reference_seed(g, 1);
                let dt = self.rig_tracer()?.dt();
                let forcing = || PeriodicLaw::new(n, f, dc, dt);
                let raw = self.rig_reference(g, TraceRole::OpenLoop, &forcing, seed_o, keep)?;
                let o = combine(self.cfg.goal, &[raw], unforced);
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
        self.store.begin_generation_with_runs(
            self.id,
            g,
            &refs.row,
            &refs.uncertainty,
            &run_rows,
            open_loop.as_ref(),
        )?;
        Ok((refs, open_loop))
    }

    /// One reference run on the rig (a fresh law from `make` per attempt: the forcing's phase
    /// starts at 0). A run the rig spoiled (timeout, watchdog) is repeated; nothing of the
    /// generation could be normalised by it.
    fn rig_reference<L: Law>(
        &mut self,
        g: u32,
        role: TraceRole,
        make: &dyn Fn() -> L,
        seed: u64,
        keep_trace: bool,
    ) -> Result<Raw, CampaignError> {
        let mut last = EpisodeStatus::Ok;
        for _ in 0..REFERENCE_ATTEMPTS {
            let law = make();
            let RawRun {
                raw,
                status,
                traces,
            } = self.rig_tracer()?.run_raw(&law, seed)?;
            if raw.bad || !(raw.k.is_finite() && raw.w.is_finite()) {
                last = status;
                continue;
            }
            if keep_trace && let Some((t, settle)) = traces {
                let dt = self.rig_tracer()?.dt();
                let row = trace_row(1, role, seed, dt, self.cfg.trace_seconds, &t, settle);
                self.store.put_trace(self.id, &row)?;
            }
            return Ok(raw);
        }
        Err(self.rig_failure(format!(
            "the {} reference of generation {g} failed {REFERENCE_ATTEMPTS} times (last: {last})",
            role.as_str()
        )))
    }

    /// The runner's one connection to the rig.
    fn rig_tracer(&mut self) -> Result<&mut crate::campaign::Worker, CampaignError> {
        self.tracer
            .as_mut()
            .ok_or(CampaignError::Internal("no rig connection"))
    }

    /// Evaluate `todo` one after the other on the rig, committing as results arrive. Returns
    /// what was evaluated: all of `todo` unless a stop was requested.
    pub(super) fn evaluate_on_rig(
        &mut self,
        todo: &[&EvalRequest],
        refs: &GenRefs,
        on_event: &mut dyn FnMut(EventKind),
    ) -> Result<Vec<(RequestId, f64)>, CampaignError> {
        let exprs: Vec<Expr> = todo.iter().map(|r| r.expr.clone()).collect();
        let laws = self.compiler.compile_batch(&exprs, &self.layout)?;
        let (commit_every, interval) = (self.opts.commit_every.max(1), self.opts.commit_interval);
        let mut results = Vec::with_capacity(todo.len());
        let mut pending: Vec<EvaluationRow> = Vec::new();
        let mut last_commit = Instant::now();
        for (r, law) in todo.iter().zip(&laws) {
            if self.stopping() {
                break;
            }
            let o = match self.rig_tracer()?.evaluate(law, r.seed, &refs.unforced) {
                Ok(o) => o,
                Err(e) => {
                    // What the rig measured before it went away is kept.
                    self.store.insert_evaluations(self.id, &pending)?;
                    return Err(e);
                }
            };
            record(r, &o, None, &mut pending, &mut results, on_event);
            if pending.len() >= commit_every || last_commit.elapsed() >= interval {
                self.store.insert_evaluations(self.id, &pending)?;
                pending.clear();
                last_commit = Instant::now();
            }
        }
        if !pending.is_empty() {
            self.store.insert_evaluations(self.id, &pending)?;
        }
        Ok(results)
    }
}
