//! The open-loop reference: periodic on/off forcing at (f, dc) with the exact on-fraction per
//! valve sub-step (the sim's `Forcing`), the f x dc map the campaign runs (or is given), its
//! best point for the goal, and the reference's measurement each generation, normalised by that
//! generation's unforced flow. Stores the map through the store; never touches GP.

use std::sync::atomic::{AtomicBool, Ordering};

use crate::analysis::CostSpec;
use crate::gp::random::{Purpose, derive_seed};
use crate::plant::Plant;
use crate::sim::mixing_layer::{MixingLayer, MlConstants, NP, SUBSTEPS};
use crate::sim::openloop::{Forcing, open_loop_map, run_openloop};
use crate::store::{OpenLoopPointRow, Store, TraceRole, TraceRow};

use super::config::{CampaignConfig, MapGrid, OpenLoopSource};
use super::evaluate::{Outcome, Raw, UnforcedCosts, combine};
use super::event::EventKind;
use super::plants;
use super::{CampaignError, PlantError};

/// Seed tag of the open-loop map (see `run::TAG_REFERENCE`).
const TAG_MAP: u64 = u64::MAX - 2;

fn spec(cfg: &CampaignConfig) -> CostSpec {
    CostSpec {
        dt: cfg.plant.dt(),
        tau: cfg.inputs.tau,
        settle: cfg.settle_time(),
        t_eval: cfg.t_eval(),
    }
}

fn sim_err(e: impl Into<PlantError>) -> CampaignError {
    CampaignError::Plant(e.into())
}

/// The forcing (f, dc) of the open-loop reference: given, or the best point of the campaign's
/// map for its goal, running and storing the map first if the store has none yet.
pub fn reference_forcing(
    store: &mut Store,
    id: i64,
    cfg: &CampaignConfig,
    pool: &rayon::ThreadPool,
    stop: &AtomicBool,
    on_event: &mut dyn FnMut(EventKind),
) -> Result<Option<(f64, f64)>, CampaignError> {
    let grid = match &cfg.references.open_loop {
        OpenLoopSource::None => return Ok(None),
        OpenLoopSource::Given { f, dc } => return Ok(Some((*f, *dc))),
        OpenLoopSource::Map(grid) => grid,
    };
    let goal = cfg.goal.goal().ok_or(CampaignError::Internal(
        "an open-loop map needs a K or W goal",
    ))?;
    let mut points = store.open_loop_map(id)?;
    let measured = points.is_empty();
    if measured {
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        let t0 = std::time::Instant::now();
        // The sim's map runs its points with rayon: inside our pool it uses our threads.
        points = pool.install(|| map_points(cfg, grid, map_seed(cfg)))?;
        store.put_open_loop_map(id, &points)?;
        tracing::debug!(
            points = points.len(),
            ms = t0.elapsed().as_secs_f64() * 1e3,
            "open-loop map"
        );
    }
    let best = points
        .iter()
        .min_by(|a, b| goal.cost(a.j).total_cmp(&goal.cost(b.j)))
        .ok_or(CampaignError::Internal("an empty open-loop map"))?;
    on_event(EventKind::OpenLoopMap {
        points: points.len(),
        f: best.f,
        dc: best.dc,
        j: best.j,
        measured,
    });
    Ok(Some((best.f, best.dc)))
}

/// The seed a campaign's own open-loop map runs with.
pub fn map_seed(cfg: &CampaignConfig) -> u64 {
    derive_seed(cfg.seed, Purpose::Evaluation, &[TAG_MAP])
}

/// The f x dc open-loop map of `grid` on the campaign's plant with `seed`: every point on every
/// flow condition of the config, J_K, J_W, K, W and C_mu averaged over the conditions, J for the
/// config's goal. The points run in parallel on the current rayon pool (call it inside
/// `pool.install` to choose the threads). Blocking; `grid.frequency_list().len() *
/// grid.duty_cycles.len()` points.
pub fn map_points(
    cfg: &CampaignConfig,
    grid: &MapGrid,
    seed: u64,
) -> Result<Vec<OpenLoopPointRow>, CampaignError> {
    let goal = cfg.goal.goal().ok_or(CampaignError::Internal(
        "an open-loop map needs a K or W goal",
    ))?;
    let freqs = grid.frequency_list();
    let n = plants::n_conditions(cfg);
    let mut maps = Vec::with_capacity(n);
    for c in 0..n {
        let ml = plants::ml_config(cfg, c)?;
        let map = open_loop_map(
            ml,
            MlConstants::default(),
            seed,
            &freqs,
            &grid.duty_cycles,
            spec(cfg),
        )
        .map_err(sim_err)?;
        maps.push(map);
    }
    let Some(first) = maps.first() else {
        return Ok(Vec::new());
    };
    let nf = n as f64;
    Ok((0..first.points.len())
        .map(|i| {
            let avg = |f: &dyn Fn(&crate::sim::openloop::OpenLoopMap) -> f64| {
                maps.iter().map(f).sum::<f64>() / nf
            };
            let p = first.points[i];
            let j_k = avg(&|m| m.points[i].j_k);
            let j_w = avg(&|m| m.points[i].j_w);
            OpenLoopPointRow {
                f: p.f,
                dc: p.dc,
                seed,
                j: goal.j(j_k, j_w),
                j_k,
                j_w,
                k: avg(&|m| m.points[i].j_k * m.k_u),
                w: avg(&|m| m.points[i].j_w * m.w_u),
                c_mu: avg(&|m| m.points[i].c_mu),
            }
        })
        .collect())
}

/// The plants the open-loop reference is measured on, one per condition, built once per run:
/// `reset` restores the warm state, so a kept plant measures exactly what a new one would,
/// without the 4 s warm-up of a construction each generation.
pub struct OpenLoopPlants(Vec<MixingLayer>);

impl OpenLoopPlants {
    pub fn new(cfg: &CampaignConfig) -> Result<OpenLoopPlants, CampaignError> {
        (0..plants::n_conditions(cfg))
            .map(|c| plants::mixing_layer(cfg, c))
            .collect::<Result<_, _>>()
            .map(OpenLoopPlants)
    }
}

/// Measure the open-loop forcing (f, dc) with `seed` on every condition (not yet normalised:
/// see [`normalise`]).
pub(super) fn measure_raw(
    plants: &mut OpenLoopPlants,
    cfg: &CampaignConfig,
    f: f64,
    dc: f64,
    seed: u64,
) -> Result<Vec<Raw>, CampaignError> {
    plants
        .0
        .iter_mut()
        .map(|plant| {
            let r = run_openloop(plant, Forcing::Periodic { f, dc }, seed, spec(cfg))
                .map_err(sim_err)?;
            Ok(Raw {
                k: r.k,
                w: r.w,
                own: f64::NAN,
                c_mu: r.c_mu,
                duty: r.duty,
                dominant_hz: f,
                bad: false,
            })
        })
        .collect()
}

/// The open-loop measurement normalised by `unforced` (one entry per condition).
pub(super) fn normalise(cfg: &CampaignConfig, raws: &[Raw], unforced: &[UnforcedCosts]) -> Outcome {
    combine(cfg.goal, raws, unforced)
}

/// Measure the open-loop forcing (f, dc) with `seed` on every condition, normalised by
/// `unforced`.
pub fn measure(
    cfg: &CampaignConfig,
    f: f64,
    dc: f64,
    seed: u64,
    unforced: &[UnforcedCosts],
) -> Result<Outcome, CampaignError> {
    let raws = measure_raw(&mut OpenLoopPlants::new(cfg)?, cfg, f, dc, seed)?;
    Ok(normalise(cfg, &raws, unforced))
}

/// Store the last `cfg.trace_seconds` of the open-loop reference's run (first condition): the
/// commanded on-fraction, then every probe.
pub fn store_trace(
    store: &mut Store,
    id: i64,
    cfg: &CampaignConfig,
    f: f64,
    dc: f64,
    seed: u64,
) -> Result<(), CampaignError> {
    let mut plant = plants::mixing_layer(cfg, 0)?;
    let forcing = Forcing::Periodic { f, dc };
    let spec = spec(cfg);
    let total = spec.total_ticks();
    let n = ((cfg.trace_seconds / spec.dt).round() as usize).clamp(1, spec.eval_ticks());
    let from = total - n;
    let mut s = [0.0; NP];
    plant.reset(seed, &mut s).map_err(sim_err)?;
    let mut frac = [0.0; SUBSTEPS];
    let mut data = vec![0.0f32; n * (NP + 1)];
    for tick in 0..total {
        forcing.fractions(tick, spec.dt, &mut frac);
        plant.step_fractions(&frac, &mut s);
        if tick >= from {
            let i = tick - from;
            data[i] = (frac.iter().sum::<f64>() / SUBSTEPS as f64) as f32;
            for (p, &u) in s.iter().enumerate() {
                data[(p + 1) * n + i] = u as f32;
            }
        }
    }
    let mut channels = vec!["b".to_string()];
    channels.extend((0..NP).map(|p| format!("u{p}")));
    store.put_trace(
        id,
        &TraceRow {
            generation: 1,
            role: TraceRole::OpenLoop,
            seed,
            dt: spec.dt,
            channels,
            n_samples: n,
            data,
        },
    )?;
    Ok(())
}
