//! Open-loop forcing and the open-loop map (docs/campaign.md): periodic on/off forcing at (f, dc) with
//! the exact on-fraction in every valve sub-step, a runner that settles and accumulates the costs
//! with [`CostAccumulator`], and the map over 60 log-spaced frequencies x duty cycles, normalised
//! by the unforced run of the same seed and stepping mode, in parallel with rayon. Knows plants
//! and costs only; never laws or the control loop.

use super::mixing_layer::{MixingLayer, MlConfig, MlConstants, RigConstants, SUBSTEPS};
use crate::analysis::{CostAccumulator, CostError, CostSpec, Goal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why an open-loop run could not be made.
#[derive(Debug, Error)]
pub enum OpenLoopError {
    #[error(transparent)]
    Flow(#[from] super::mixing_layer::FlowError),
    #[error(transparent)]
    Cost(#[from] CostError),
    #[error("{field} = {value} is out of range: {allowed}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
}

impl OpenLoopError {
    /// Maps to be averaged point by point lie on different grids (or there are none): not
    /// reachable from maps of one `freqs` x `dcs`, but a mean of maps must not panic.
    pub fn not_one_grid() -> Self {
        OpenLoopError::OutOfRange {
            field: "maps",
            value: 0.0,
            allowed: "at least one map, all on one grid of frequencies and duty cycles",
        }
    }
}

/// What drives the jets in an open-loop run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Forcing {
    /// Jets off.
    Unforced,
    /// Square wave: on for the first `dc` of every period `1/f`.
    Periodic { f: f64, dc: f64 },
    /// Continuous blowing.
    Steady,
}

impl Forcing {
    pub fn validate(&self) -> Result<(), OpenLoopError> {
        if let Forcing::Periodic { f, dc } = *self {
            if !(f.is_finite() && f > 0.0 && f <= 500.0) {
                return Err(OpenLoopError::OutOfRange {
                    field: "f",
                    value: f,
                    allowed: "0 < f <= 500 Hz (valve limit)",
                });
            }
            if !(dc.is_finite() && (0.0..=1.0).contains(&dc)) {
                return Err(OpenLoopError::OutOfRange {
                    field: "dc",
                    value: dc,
                    allowed: "0 <= dc <= 1",
                });
            }
        }
        Ok(())
    }
    /// On-fractions of the `SUBSTEPS` valve sub-steps of control period `tick` (period `dt`).
    pub fn fractions(&self, tick: usize, dt: f64, out: &mut [f64; SUBSTEPS]) {
        match *self {
            Forcing::Unforced => out.iter_mut().for_each(|v| *v = 0.0),
            Forcing::Steady => out.iter_mut().for_each(|v| *v = 1.0),
            Forcing::Periodic { f, dc } => {
                let h = dt / SUBSTEPS as f64;
                // Cumulative on-time in periods: floor(p) dc + min(frac(p), dc).
                let on = |p: f64| p.floor() * dc + (p - p.floor()).min(dc);
                for (k, o) in out.iter_mut().enumerate() {
                    let t0 = (tick * SUBSTEPS + k) as f64 * h;
                    let (p0, p1) = (f * t0, f * (t0 + h));
                    // Clamp the rounding of the difference (the valve saturates there anyway).
                    *o = ((on(p1) - on(p0)) / (p1 - p0)).clamp(0.0, 1.0);
                }
            }
        }
    }
}

/// A square wave at control-period resolution whose periods jitter: period i lasts
/// `(1 + sigma z_i) / f` with `z_i` uniform of unit variance (drawn from `seed`), and is on for
/// its first `dc`. `sigma = 0` is the clean wave; `sigma` must stay below `1/sqrt(3)` so every
/// period is positive. One on-fraction (0 or 1) per period of `dt`, `ticks` of them.
pub fn jittered_square(
    f: f64,
    dc: f64,
    sigma: f64,
    ticks: usize,
    dt: f64,
    seed: u64,
) -> Result<Vec<f64>, OpenLoopError> {
    use rand::{RngExt, SeedableRng};
    Forcing::Periodic { f, dc }.validate()?;
    let max_sigma = 1.0 / 3f64.sqrt();
    if !(0.0..max_sigma).contains(&sigma) {
        return Err(OpenLoopError::OutOfRange {
            field: "sigma",
            value: sigma,
            allowed: "0 <= sigma < 1/sqrt(3) (every period positive)",
        });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draw = || 1.0 + sigma * 3f64.sqrt() * rng.random_range(-1.0..1.0);
    // The phase in periods: a tick on a period's start or on the end of its on-time by the
    // arithmetic is placed as exact arithmetic would place it (as the periodic law does).
    const EPS: f64 = 1e-9;
    let (mut phase, mut stretch) = (0.0f64, draw());
    let mut out = Vec::with_capacity(ticks);
    for _ in 0..ticks {
        out.push(if phase < dc - EPS { 1.0 } else { 0.0 });
        phase += f * dt / stretch;
        if phase >= 1.0 - EPS {
            phase -= 1.0;
            stretch = draw();
        }
    }
    Ok(out)
}

/// Chatter `schedule` (on-fractions per period) as a relay on a noisy sensor does: each on
/// period is turned off with probability `q` (drawn from `seed`), which breaks an on phase into
/// pulses. `q` in [0, 1); 0 leaves the schedule as it is.
pub fn flicker(schedule: &mut [f64], q: f64, seed: u64) -> Result<(), OpenLoopError> {
    use rand::{RngExt, SeedableRng};
    if !(0.0..1.0).contains(&q) {
        return Err(OpenLoopError::OutOfRange {
            field: "flicker",
            value: q,
            allowed: "a probability in [0, 1)",
        });
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    for b in schedule.iter_mut().filter(|b| **b > 0.5) {
        if rng.random::<f64>() < q {
            *b = 0.0;
        }
    }
    Ok(())
}

/// Result of one open-loop run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopRun {
    pub k: f64,
    pub w: f64,
    pub c_mu: f64,
    /// Mean commanded on-fraction over the evaluation window.
    pub duty: f64,
    /// `<u'^2>` per probe.
    pub profile: Vec<f64>,
}

/// Reset `plant` with `seed`, run `spec.settle + spec.t_eval` with `forcing`, return the costs.
pub fn run_openloop(
    plant: &mut MixingLayer,
    forcing: Forcing,
    seed: u64,
    spec: CostSpec,
) -> Result<OpenLoopRun, OpenLoopError> {
    forcing.validate()?;
    run_commands(plant, seed, spec, |tick, frac| {
        forcing.fractions(tick, spec.dt, frac)
    })
}

/// [`run_openloop`] with a precomputed command: one on-fraction per control period from the
/// first (held over the period's sub-steps; 0 past the schedule's end), e.g. a
/// [`jittered_square`] or a [`flicker`]ed wave.
pub fn run_schedule(
    plant: &mut MixingLayer,
    schedule: &[f64],
    seed: u64,
    spec: CostSpec,
) -> Result<OpenLoopRun, OpenLoopError> {
    run_commands(plant, seed, spec, |tick, frac| {
        *frac = [schedule.get(tick).copied().unwrap_or(0.0); SUBSTEPS]
    })
}

fn run_commands(
    plant: &mut MixingLayer,
    seed: u64,
    spec: CostSpec,
    mut command: impl FnMut(usize, &mut [f64; SUBSTEPS]),
) -> Result<OpenLoopRun, OpenLoopError> {
    use crate::plant::Plant;
    let mut acc = CostAccumulator::new(super::mixing_layer::NP, spec)?;
    let mut s = [0.0; super::mixing_layer::NP];
    plant.reset(seed, &mut s).ok();
    let mut frac = [0.0; SUBSTEPS];
    let (mut mdot, mut duty) = (0.0, 0.0);
    let settle = spec.settle_ticks();
    for tick in 0..spec.total_ticks() {
        command(tick, &mut frac);
        plant.step_fractions(&frac, &mut s);
        acc.feed(&s);
        if tick >= settle {
            mdot += plant.mass_flow();
            duty += frac.iter().sum::<f64>() / SUBSTEPS as f64;
        }
    }
    let n = spec.eval_ticks() as f64;
    let c = acc.costs();
    Ok(OpenLoopRun {
        k: c.k,
        w: c.w,
        c_mu: plant.c_mu_of(mdot / n),
        duty: duty / n,
        profile: c.profile,
    })
}

/// The J_W-weighted optimum frequency of a set of (f, J_W) points: the centroid in ln f of
/// `max(J_W - 1, 0)^2`. A smooth measure of where forcing widens the layer most, that does not
/// jump with a band grid or one noisy point; NaN when no point has J_W > 1 or any J_W is not
/// finite (`max` would silently drop a NaN).
pub fn jw_weighted_optimum(points: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let (mut s, mut w) = (0.0, 0.0);
    for (f, j_w) in points {
        if !j_w.is_finite() {
            return f64::NAN;
        }
        let g = (j_w - 1.0).max(0.0).powi(2);
        s += g * f.ln();
        w += g;
    }
    if w > 0.0 { (s / w).exp() } else { f64::NAN }
}

/// One point of the map.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapPoint {
    pub f: f64,
    pub dc: f64,
    pub j_k: f64,
    pub j_w: f64,
    pub c_mu: f64,
}

/// The open-loop map and its unforced reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopMap {
    pub k_u: f64,
    pub w_u: f64,
    /// The unforced reference's variance profile `<u'^2>` per probe.
    pub profile_u: Vec<f64>,
    pub points: Vec<MapPoint>,
    pub best_k: MapPoint,
    pub best_w: MapPoint,
    pub min_k: MapPoint,
}

impl OpenLoopMap {
    /// A map of `points` (not empty) with its optima picked (the first of equals wins).
    pub(crate) fn from_points(
        k_u: f64,
        w_u: f64,
        profile_u: Vec<f64>,
        points: Vec<MapPoint>,
    ) -> Self {
        let pick = |better: &dyn Fn(&MapPoint, &MapPoint) -> bool| {
            let mut b = points[0];
            for p in &points {
                if better(p, &b) {
                    b = *p;
                }
            }
            b
        };
        let best_k = pick(&|a, b| a.j_k > b.j_k);
        let best_w = pick(&|a, b| a.j_w > b.j_w);
        let min_k = pick(&|a, b| a.j_k < b.j_k);
        OpenLoopMap {
            k_u,
            w_u,
            profile_u,
            points,
            best_k,
            best_w,
            min_k,
        }
    }

    /// The point-by-point mean of maps over the same grid (each normalised by its own unforced
    /// run), with the optima of the mean: what the map converges to over noise seeds, without
    /// the upward bias of the maximum of one noisy map, and the mean unforced profile. `None`
    /// for no maps or different grids (or unforced profiles of different lengths).
    pub fn mean(maps: &[OpenLoopMap]) -> Option<OpenLoopMap> {
        let first = maps.first()?;
        let same_grid = maps.iter().all(|m| {
            m.profile_u.len() == first.profile_u.len()
                && m.points.len() == first.points.len()
                && m.points
                    .iter()
                    .zip(&first.points)
                    .all(|(a, b)| a.f == b.f && a.dc == b.dc)
        });
        if !same_grid || first.points.is_empty() {
            return None;
        }
        let n = maps.len() as f64;
        let avg = |g: &dyn Fn(&OpenLoopMap) -> f64| maps.iter().map(g).sum::<f64>() / n;
        let points = (0..first.points.len())
            .map(|i| MapPoint {
                f: first.points[i].f,
                dc: first.points[i].dc,
                j_k: avg(&|m| m.points[i].j_k),
                j_w: avg(&|m| m.points[i].j_w),
                c_mu: avg(&|m| m.points[i].c_mu),
            })
            .collect();
        let profile_u = (0..first.profile_u.len())
            .map(|i| avg(&|m| m.profile_u[i]))
            .collect();
        Some(Self::from_points(
            avg(&|m| m.k_u),
            avg(&|m| m.w_u),
            profile_u,
            points,
        ))
    }

    /// The point of smallest J_W (the first of equals; NaN points are skipped, as
    /// `f64::min` skips them): the table's row "J_W > 1 everywhere".
    pub fn min_w(&self) -> MapPoint {
        *self
            .points
            .iter()
            .filter(|p| !p.j_w.is_nan())
            .min_by(|a, b| a.j_w.total_cmp(&b.j_w))
            .unwrap_or(&self.best_w)
    }

    /// The best point for a goal.
    pub fn best(&self, goal: Goal) -> MapPoint {
        let key = |p: &MapPoint| goal.cost(goal.j(p.j_k, p.j_w));
        *self
            .points
            .iter()
            .min_by(|a, b| key(a).total_cmp(&key(b)))
            .unwrap_or(&self.best_k)
    }
}

/// The paper's map grid: 60 log-spaced frequencies in [1, 400] Hz.
pub fn map_frequencies() -> Vec<f64> {
    (0..60).map(|k| 400f64.powf(k as f64 / 59.0)).collect()
}

/// The paper's duty cycles.
pub const MAP_DUTY: [f64; 4] = [0.15, 0.30, 0.50, 0.70];

/// Compute the map for `cfg` over `freqs` x `dcs` (all points with the same noise seed, like
/// the unforced reference, so the map compares forcings, not noise draws), in parallel.
pub fn open_loop_map(
    cfg: MlConfig,
    constants: MlConstants,
    seed: u64,
    freqs: &[f64],
    dcs: &[f64],
    spec: CostSpec,
) -> Result<OpenLoopMap, OpenLoopError> {
    if freqs.is_empty() || dcs.is_empty() {
        return Err(OpenLoopError::OutOfRange {
            field: "freqs",
            value: 0.0,
            allowed: "at least one frequency and duty cycle",
        });
    }
    let template = MixingLayer::with_constants(cfg, constants, RigConstants::default())?;
    let unforced = run_openloop(&mut template.clone(), Forcing::Unforced, seed, spec)?;
    let grid: Vec<(f64, f64)> = dcs
        .iter()
        .flat_map(|&dc| freqs.iter().map(move |&f| (f, dc)))
        .collect();
    let points = grid
        .par_iter()
        .map(|&(f, dc)| {
            let r = run_openloop(
                &mut template.clone(),
                Forcing::Periodic { f, dc },
                seed,
                spec,
            )?;
            Ok(MapPoint {
                f,
                dc,
                j_k: r.k / unforced.k,
                j_w: r.w / unforced.w,
                c_mu: r.c_mu,
            })
        })
        .collect::<Result<Vec<_>, OpenLoopError>>()?;
    Ok(OpenLoopMap::from_points(
        unforced.k,
        unforced.w,
        unforced.profile,
        points,
    ))
}

/// The maps of `seeds` (at least one), each normalised by the unforced run of its own seed.
pub fn open_loop_maps(
    cfg: MlConfig,
    constants: MlConstants,
    seeds: &[u64],
    freqs: &[f64],
    dcs: &[f64],
    spec: CostSpec,
) -> Result<Vec<OpenLoopMap>, OpenLoopError> {
    if seeds.is_empty() {
        return Err(OpenLoopError::OutOfRange {
            field: "seeds",
            value: 0.0,
            allowed: "at least one seed",
        });
    }
    seeds
        .iter()
        .map(|&seed| open_loop_map(cfg, constants, seed, freqs, dcs, spec))
        .collect()
}

/// The point-by-point mean ([`OpenLoopMap::mean`]) of the maps of `seeds` ([`open_loop_maps`]):
/// the map the calibration scores and `mlc map --seeds` prints.
pub fn mean_open_loop_map(
    cfg: MlConfig,
    constants: MlConstants,
    seeds: &[u64],
    freqs: &[f64],
    dcs: &[f64],
    spec: CostSpec,
) -> Result<OpenLoopMap, OpenLoopError> {
    let maps = open_loop_maps(cfg, constants, seeds, freqs, dcs, spec)?;
    OpenLoopMap::mean(&maps).ok_or_else(OpenLoopError::not_one_grid)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A schedule that holds the periodic forcing's on/off per period (20 Hz, dc 50 %: whole
    /// control periods on and off) runs exactly as the forcing does; past its end the jets are
    /// off.
    #[test]
    fn a_schedule_runs_as_the_forcing_it_spells_out() {
        let spec = CostSpec {
            settle: 0.5,
            t_eval: 1.0,
            ..CostSpec::default()
        };
        let mut plant = MixingLayer::new(crate::sim::mixing_layer::MlConfig::ls200()).unwrap();
        let forcing = Forcing::Periodic { f: 20.0, dc: 0.5 };
        let clock = run_openloop(&mut plant, forcing, 3, spec).unwrap();
        let wave = jittered_square(20.0, 0.5, 0.0, spec.total_ticks(), spec.dt, 0).unwrap();
        let schedule = run_schedule(&mut plant, &wave, 3, spec).unwrap();
        assert_eq!(
            (schedule.k, schedule.w, schedule.c_mu),
            (clock.k, clock.w, clock.c_mu)
        );
        assert_eq!(schedule.profile, clock.profile);
        // The duty is a sum of the sub-steps' fractions, so its last bit may differ.
        for r in [&clock, &schedule] {
            assert!((r.duty - 0.5).abs() < 1e-12, "{}", r.duty);
        }
        let short = run_schedule(&mut plant, &wave[..spec.settle_ticks()], 3, spec).unwrap();
        assert_eq!(short.duty, 0.0);
    }

    /// Flicker only turns on periods off, at its rate, reproducibly; 0 changes nothing.
    #[test]
    fn flicker_breaks_on_phases_into_pulses() {
        let clean = jittered_square(20.0, 0.5, 0.0, 20_000, 1e-3, 0).unwrap();
        let mut same = clean.clone();
        flicker(&mut same, 0.0, 1).unwrap();
        assert_eq!(same, clean);
        let mut w = clean.clone();
        flicker(&mut w, 0.25, 1).unwrap();
        let on = clean.iter().filter(|b| **b > 0.5).count() as f64;
        let kept = w.iter().filter(|b| **b > 0.5).count() as f64;
        assert!((kept / on - 0.75).abs() < 0.02, "{}", kept / on);
        assert!(w.iter().zip(&clean).all(|(a, c)| *a <= *c));
        let mut again = clean.clone();
        flicker(&mut again, 0.25, 1).unwrap();
        assert_eq!(again, w);
        let rises = |s: &[f64]| s.windows(2).filter(|p| p[0] <= 0.5 && p[1] > 0.5).count();
        assert!(rises(&w) > 3 * rises(&clean));
        let e = flicker(&mut w, 1.0, 1).unwrap_err().to_string();
        assert!(e.contains("flicker"), "{e}");
    }

    #[test]
    fn jittered_periods_keep_the_mean_frequency_and_duty() {
        let (f, dc, dt, ticks) = (20.0, 0.5, 1e-3, 100_000);
        // Clean: on for the first 25 of every 50 ticks.
        let clean = jittered_square(f, dc, 0.0, 200, dt, 1).unwrap();
        for (k, &b) in clean.iter().enumerate() {
            assert_eq!(b, if k % 50 < 25 { 1.0 } else { 0.0 }, "tick {k}");
        }
        let starts = |s: &[f64]| -> Vec<usize> {
            (1..s.len())
                .filter(|&k| s[k] == 1.0 && s[k - 1] == 0.0)
                .collect()
        };
        for sigma in [0.1, 0.3] {
            let s = jittered_square(f, dc, sigma, ticks, dt, 7).unwrap();
            let duty = s.iter().sum::<f64>() / ticks as f64;
            assert!((duty - dc).abs() < 0.01, "sigma {sigma}: duty {duty}");
            let st = starts(&s);
            let periods: Vec<f64> = st.windows(2).map(|w| (w[1] - w[0]) as f64).collect();
            let m = periods.iter().sum::<f64>() / periods.len() as f64;
            let sd = (periods.iter().map(|p| (p - m) * (p - m)).sum::<f64>()
                / periods.len() as f64)
                .sqrt();
            assert!((m - 50.0).abs() < 0.5, "sigma {sigma}: mean period {m}");
            // Rms of the periods: sigma of 50 ticks, give or take the tick rounding.
            assert!((sd / 50.0 - sigma).abs() < 0.02, "sigma {sigma}: rms {sd}");
        }
        assert_ne!(
            jittered_square(f, dc, 0.1, 1000, dt, 1).unwrap(),
            jittered_square(f, dc, 0.1, 1000, dt, 2).unwrap()
        );
        let e = jittered_square(f, dc, 0.6, 10, dt, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("sigma"), "{e}");
    }

    #[test]
    fn mean_map_needs_maps_on_one_grid() {
        let p = |f: f64, j: f64| MapPoint {
            f,
            dc: 0.5,
            j_k: j,
            j_w: 2.0 * j,
            c_mu: 0.25,
        };
        let a = OpenLoopMap::from_points(1.0, 2.0, vec![0.5], vec![p(10.0, 1.0), p(20.0, 3.0)]);
        let b = OpenLoopMap::from_points(3.0, 4.0, vec![1.5], vec![p(10.0, 2.0), p(20.0, 0.5)]);
        let m = OpenLoopMap::mean(&[a.clone(), b]).expect("same grid");
        assert_eq!((m.k_u, m.w_u), (2.0, 3.0));
        assert_eq!(m.profile_u, vec![1.0]);
        assert_eq!(m.points[0].j_k, 1.5);
        assert_eq!(m.points[1].j_w, 3.5);
        // The optimum of the mean, not of either map.
        assert_eq!((m.best_k.f, m.best_k.j_k), (20.0, 1.75));
        assert_eq!(m.min_k.f, 10.0);
        let other = OpenLoopMap::from_points(1.0, 1.0, vec![0.5], vec![p(10.0, 1.0), p(30.0, 1.0)]);
        assert!(OpenLoopMap::mean(&[a, other]).is_none());
        assert!(OpenLoopMap::mean(&[]).is_none());
    }

    #[test]
    fn square_wave_fractions_are_exact() {
        let mut fr = [0.0; SUBSTEPS];
        let (f, dc, dt) = (37.0, 0.3, 1e-3);
        let mut on = 0.0;
        let n = 10_000;
        for t in 0..n {
            Forcing::Periodic { f, dc }.fractions(t, dt, &mut fr);
            assert!(fr.iter().all(|&v| (0.0..=1.0 + 1e-12).contains(&v)));
            on += fr.iter().sum::<f64>();
        }
        let duty = on / (n * SUBSTEPS) as f64;
        assert!((duty - dc).abs() < 1e-4, "{duty}");
        assert!(Forcing::Periodic { f: f64::NAN, dc }.validate().is_err());
        assert!(Forcing::Periodic { f: 10.0, dc: 1.5 }.validate().is_err());
    }
}
