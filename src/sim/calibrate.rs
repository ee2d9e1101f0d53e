//! The calibration harness: a seeded (1+1) evolution strategy over the mixing-layer model's
//! constants against the calibration table of docs/plant.md §3 (LS, x = 200 mm only), scored on the paper's full
//! open-loop map (60 frequencies x 4 duty cycles) and the trailing-edge spectrum. `mlc
//! calibrate` runs it again and prints the report; the shipped `MlConstants::default()` came out
//! of it. Other stations and the high-speed flow are never looked at here: they must follow from
//! the model's scalings.

use super::mixing_layer::{MixingLayer, MlConfig, MlConstants, RigConstants};
use super::openloop::{MAP_DUTY, OpenLoopError, OpenLoopMap, map_frequencies, open_loop_maps};
use crate::analysis::CostSpec;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The search that produced the shipped constants, from [`MlConstants::initial_guess`].
pub struct SearchSetting {
    pub iterations: usize,
    pub search_seed: u64,
}
pub const SHIPPED_SEARCH: SearchSetting = SearchSetting {
    iterations: 400,
    search_seed: 23,
};

/// The calibration map's frequencies (Hz): the paper's full 60-point grid. Sparser maps (22
/// or 25 points were tried) let the search place optima between their points: on the full
/// map the J_K optimum then moved to 4 Hz and the J_W optimum to 79 Hz.
pub fn calibration_frequencies() -> Vec<f64> {
    map_frequencies()
}

/// Whether `f` lies in `[lo, hi]` Hz up to half a step of the map's log grid
/// ([`map_frequencies`]): a map can only place an optimum on a grid point.
pub fn near_band(f: f64, lo: f64, hi: f64) -> bool {
    let fs = map_frequencies();
    let half = 0.5 * (fs[1] / fs[0]).ln();
    f.ln() >= lo.ln() - half && f.ln() <= hi.ln() + half
}

/// What the model reaches on the calibration figures, and the loss against the targets.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// Unforced u' rms at the centre probe (m/s); target 0.5-0.7.
    pub centre_rms: f64,
    /// Max J_W (target 2.1-2.3) and where (target 19-23 Hz, dc 50 %).
    pub jw_max: f64,
    pub jw_max_f: f64,
    pub jw_max_dc: f64,
    /// Max J_K (target 2.2-2.45) and where (target 10-14 Hz, dc 70 %).
    pub jk_max: f64,
    pub jk_max_f: f64,
    pub jk_max_dc: f64,
    /// Largest and smallest J_K above 75 Hz (targets < 1 and ~0.7: the table's row "J_K for
    /// f > 75 Hz") and the map's smallest J_K (kept >= 0.6: no deeper minimum elsewhere).
    pub jk_above_75_max: f64,
    pub jk_above_75_min: f64,
    pub jk_min: f64,
    /// Smallest J_W on the map (target > 1).
    pub jw_min: f64,
    /// The two rows that bound every point of a map, read on each seed's own map (in the order
    /// of the seeds): its smallest J_W (> 1) and its largest J_K above 75 Hz (< 1). The paper
    /// saw them on one measured map, and one seed's map scatters by the evaluation spread, so
    /// the mean map meeting them does not say that `mlc map` on one seed does. Reported, not
    /// scored: the loss is the mean map's (docs/plant.md, section 3.1).
    pub jw_min_each: Vec<f64>,
    pub jk_above_75_max_each: Vec<f64>,
    /// Mean C_mu at dc 50 %, f <= 50 Hz (target ~0.25).
    pub c_mu_50: f64,
    /// Weighted squared distance to the targets (0 = all met).
    pub loss: f64,
    /// Dominant frequency (Hz) of the unforced centre probe [`TE_STATION`] behind the trailing
    /// edge (target ~90 Hz).
    pub te_peak_hz: f64,
    /// How clearly that spectrum peaks near f_KH: its largest power in [`TE_BAND`] over its
    /// largest elsewhere (>= 5 Hz, the band's own skirt included). Scored >= [`TE_CONTRAST`]: a
    /// plateau whose 90 Hz bump wins by a hair is not a Kelvin-Helmholtz peak.
    pub te_contrast: f64,
}

/// Where the trailing-edge spectrum's peak must lie (Hz): the table's "~90 Hz".
pub const TE_BAND: (f64, f64) = (70.0, 110.0);

/// The contrast the trailing-edge spectrum must have in [`TE_BAND`] (1 dB). The project's own
/// criterion, not one of the table's figures (the shipped constants reach 1.29 on the
/// calibration seeds).
pub const TE_CONTRAST: f64 = 1.25;

/// The mean map's J_W minimum the loss asks for. The table asks J_W > 1 everywhere, and the
/// paper saw it on one measured map: a single map's points scatter by 2-4.5 % about the mean
/// map's where J_W is lowest (docs/plant.md 3.2), so the mean map needs a margin.
pub const JW_MIN_TARGET: f64 = 1.06;

/// Distance of `v` outside `[lo, hi]`; a non-finite `v` (a run that blew up) is far outside.
fn outside(v: f64, lo: f64, hi: f64) -> f64 {
    if !v.is_finite() {
        1e3
    } else if v < lo {
        lo - v
    } else if v > hi {
        v - hi
    } else {
        0.0
    }
}

impl CalibrationReport {
    /// Score the mean map of `each` (one map per seed, on one grid), the unforced centre rms
    /// (from the mean of the maps' unforced profiles, at the middle probe) and the
    /// trailing-edge spectrum (peak and contrast) against the calibration table of docs/plant.md §3, and read the two
    /// rows over every point on each seed's map too. Returns the report and the mean map;
    /// `None` when `each` is empty or its maps' grids differ.
    pub fn from_maps(
        each: &[OpenLoopMap],
        te: TrailingEdgeSpectrum,
    ) -> Option<(Self, OpenLoopMap)> {
        let map = OpenLoopMap::mean(each)?;
        let centre_var = map.profile_u.get(map.profile_u.len() / 2);
        let centre_rms = centre_var.map_or(f64::NAN, |v| v.sqrt());
        // A seed's map with a non-finite point above 75 Hz does not meet its row.
        let jk_above_75_max_each = each
            .iter()
            .map(|m| {
                let a = JkAbove75::of(m);
                if a.non_finite { f64::NAN } else { a.max }
            })
            .collect();
        let jw_min_each = each.iter().map(|m| m.min_w().j_w).collect();
        let rep = Self::score(&map, centre_rms, te, jw_min_each, jk_above_75_max_each);
        Some((rep, map))
    }

    /// The mean map's figures and loss, with the per-seed rows as given.
    fn score(
        map: &OpenLoopMap,
        centre_rms: f64,
        te: TrailingEdgeSpectrum,
        jw_min_each: Vec<f64>,
        jk_above_75_max_each: Vec<f64>,
    ) -> Self {
        let p = &map.points;
        let (bw, bk) = (map.best_w, map.best_k);
        let JkAbove75 {
            max: jk_above,
            min: jk_above_min,
            ..
        } = JkAbove75::of(map);
        let jw_min = map.min_w().j_w;
        let c50: Vec<f64> = p
            .iter()
            .filter(|q| q.dc == 0.5 && q.f <= 50.0)
            .map(|q| q.c_mu)
            .collect();
        let c_mu_50 = c50.iter().sum::<f64>() / c50.len().max(1) as f64;
        let lf = |f: f64, lo: f64, hi: f64| (f.ln() - f.clamp(lo, hi).ln()) / 0.1;
        let terms = [
            outside(centre_rms, 0.5, 0.7) / 0.05,
            outside(bw.j_w, 2.1, 2.3) / 0.1,
            lf(bw.f, 19.0, 23.0),
            if bw.dc == 0.5 { 0.0 } else { 3.0 },
            outside(bk.j_k, 2.2, 2.45) / 0.1,
            lf(bk.f, 10.0, 14.0),
            if bk.dc == 0.7 { 0.0 } else { 3.0 },
            outside(jk_above, 0.0, 0.95) / 0.02,
            outside(jk_above_min, 0.6, 0.8) / 0.05,
            outside(map.min_k.j_k, 0.6, f64::INFINITY) / 0.05,
            outside(jw_min, JW_MIN_TARGET, f64::INFINITY) / 0.05,
            outside(c_mu_50, 0.22, 0.28) / 0.02,
            outside(te.peak_hz, TE_BAND.0, TE_BAND.1) / 20.0,
            outside(te.contrast, TE_CONTRAST, f64::INFINITY) / 0.1,
        ];
        CalibrationReport {
            centre_rms,
            jw_max: bw.j_w,
            jw_max_f: bw.f,
            jw_max_dc: bw.dc,
            jk_max: bk.j_k,
            jk_max_f: bk.f,
            jk_max_dc: bk.dc,
            jk_above_75_max: jk_above,
            jk_above_75_min: jk_above_min,
            jk_min: map.min_k.j_k,
            jw_min,
            jw_min_each,
            jk_above_75_max_each,
            c_mu_50,
            loss: terms.iter().map(|t| t * t).sum(),
            te_peak_hz: te.peak_hz,
            te_contrast: te.contrast,
        }
    }
}

/// J_K above 75 Hz on a map (the table's row "J_K for f > 75 Hz").
struct JkAbove75 {
    /// Largest and smallest, NaN points skipped (as the shipped search scored them); 0 and
    /// infinity if no point is there.
    max: f64,
    min: f64,
    /// Whether a point there is not finite (a run that blew up).
    non_finite: bool,
}

impl JkAbove75 {
    fn of(map: &OpenLoopMap) -> Self {
        let above = || map.points.iter().filter(|q| q.f > 75.0).map(|q| q.j_k);
        JkAbove75 {
            max: above().fold(0.0, f64::max),
            min: above().fold(f64::INFINITY, f64::min),
            non_finite: above().any(|k| !k.is_finite()),
        }
    }
}

/// The plant noise seeds the calibration scores: the mean map over several seeds, so the search
/// fits the model's response and not one seed's noise (constants searched on seed 1 alone
/// scored a loss of 1.8 on seed 1 and 11-15 on seeds 2-6; searched on the mean of seeds 1-3,
/// their J_K maximum was 0.1 higher on the means of seeds 4-6 and 7-9).
pub const CALIBRATION_SEEDS: [u64; 6] = [1, 2, 3, 4, 5, 6];

/// Unforced centre rms, trailing-edge spectrum and the full map of `c` at LS, x = 200 mm, each the
/// mean over `seeds` (rms of the mean variance; peak of the Welch spectrum over all seeds;
/// [`OpenLoopMap::mean`]), scored against the table; the mean map is returned with the report.
pub fn evaluate(
    c: MlConstants,
    seeds: &[u64],
) -> Result<(CalibrationReport, OpenLoopMap), OpenLoopError> {
    let cfg = MlConfig::ls200();
    let spec = CostSpec::default();
    let each = open_loop_maps(cfg, c, seeds, &calibration_frequencies(), &MAP_DUTY, spec)?;
    CalibrationReport::from_maps(&each, trailing_edge_spectrum(c, seeds)?)
        .ok_or_else(OpenLoopError::not_one_grid)
}

/// Station of the trailing-edge spectrum (m): about one Kelvin-Helmholtz wavelength
/// (Uc / f_KH = 33 mm) downstream, where the natural instability has grown out of the
/// boundary layer's noise but not yet rolled up or paired.
pub const TE_STATION: f64 = 0.03;

/// The unforced trailing-edge spectrum's peak and its contrast (see [`CalibrationReport`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrailingEdgeSpectrum {
    pub peak_hz: f64,
    pub contrast: f64,
}

/// Segments (1024 samples each) of the trailing-edge spectrum per seed: 32 s of plant time,
/// about 5 ms. With 8 (24 periodograms over three seeds) a bin's power still varied by about
/// 20 %, as much as the contrast being scored.
const TE_SEGMENTS: usize = 32;

/// The unforced centre probe's spectrum at [`TE_STATION`] (LS): the Welch average of
/// [`TE_SEGMENTS`] 1024-sample periodograms per seed over `seeds`, bins below 5 Hz ignored;
/// its peak frequency and its contrast at f_KH.
pub fn trailing_edge_spectrum(
    c: MlConstants,
    seeds: &[u64],
) -> Result<TrailingEdgeSpectrum, OpenLoopError> {
    use crate::plant::Plant;
    let mut p = MixingLayer::with_constants(
        MlConfig::new(super::mixing_layer::Flow::ls(), TE_STATION),
        c,
        RigConstants::default(),
    )?;
    let mut s = [0.0; super::mixing_layer::NP];
    let mut avg = vec![0.0; 513];
    let mut freq = Vec::new();
    let mut rec = vec![0.0; 1024];
    for &seed in seeds {
        p.reset(seed, &mut s).ok();
        for _ in 0..TE_SEGMENTS {
            for v in rec.iter_mut() {
                p.step(&[0.0], &mut s).ok();
                *v = s[super::mixing_layer::NP / 2];
            }
            let sp = crate::analysis::spectrum(&rec, 1e-3);
            avg.iter_mut().zip(&sp.power).for_each(|(a, v)| *a += v);
            freq = sp.freq;
        }
    }
    let bins = || (0..avg.len()).filter(|&k| freq[k] >= 5.0);
    let peak = bins().max_by(|&a, &b| avg[a].total_cmp(&avg[b]));
    let near_kh = |k: usize| (TE_BAND.0..=TE_BAND.1).contains(&freq[k]);
    let (mut inside, mut elsewhere) = (0.0f64, 0.0f64);
    for k in bins() {
        let side = if near_kh(k) {
            &mut inside
        } else {
            &mut elsewhere
        };
        *side = side.max(avg[k]);
    }
    Ok(TrailingEdgeSpectrum {
        peak_hz: peak.map(|k| freq[k]).unwrap_or(f64::NAN),
        contrast: inside / elsewhere,
    })
}

/// How the search steps a constant.
#[derive(Clone, Copy)]
enum Step {
    /// Additive, a quarter of the range per unit step.
    Linear,
    /// Log-normal (scale constants).
    Log,
    /// Additive like `Linear`, wrapped into [-pi, pi) before the bounds apply (an angle).
    Angle,
}

/// A searched constant: accessor, bounds and step kind.
struct Knob {
    name: &'static str,
    lo: f64,
    hi: f64,
    step: Step,
    get: fn(&MlConstants) -> f64,
    set: fn(&mut MlConstants, f64),
}

macro_rules! knob {
    ($f:ident, $lo:expr, $hi:expr, $step:expr) => {
        Knob {
            name: stringify!($f),
            lo: $lo,
            hi: $hi,
            step: $step,
            get: |c| c.$f,
            set: |c, v| c.$f = v,
        }
    };
}

// The bounds are part of the shipped search (they scale its steps): keep them literal.
#[allow(clippy::approx_constant)]
fn knobs() -> Vec<Knob> {
    vec![
        knob!(kappa_g, 0.05, 0.2, Step::Linear),
        knob!(mu, 0.3, 6.0, Step::Log),
        knob!(kappa_nu, 0.001, 0.5, Step::Log),
        knob!(kappa_p, 0.01, 4.0, Step::Log),
        knob!(pairing_phase, -3.14159, 3.14159, Step::Angle),
        knob!(kappa_th, 0.01, 8.0, Step::Log),
        knob!(chi, 0.001, 3.0, Step::Log),
        knob!(c_eps, 0.01, 2.0, Step::Log),
        knob!(kt_eq, 0.001, 0.1, Step::Log),
        knob!(kappa_sup, 0.0, 5.0, Step::Linear),
        knob!(eps0, 0.02, 10.0, Step::Log),
        knob!(s_r, 0.02, 3.0, Step::Log),
        knob!(eta, 0.01, 2.0, Step::Log),
        knob!(kappa_b, 1e-5, 0.2, Step::Log),
        knob!(q_band, 1.0, 3.0, Step::Linear),
        knob!(c_u, 0.05, 2.0, Step::Log),
        knob!(core, 0.0, 0.3, Step::Linear),
        knob!(kappa_q, 0.0, 2.0, Step::Linear),
        knob!(c_in, 0.0, 4.0, Step::Linear),
        knob!(breathe, 0.0, 3.0, Step::Linear),
        knob!(n_nw, 1.0, 10.0, Step::Linear),
        knob!(a_nw, 0.01, 5.0, Step::Log),
        knob!(c_nut, 0.0, 0.08, Step::Linear),
        knob!(turb_flat, 0.0, 3.0, Step::Linear),
    ]
}

/// One accepted step of the search.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SearchStep {
    pub iteration: usize,
    pub loss: f64,
    pub constants: MlConstants,
}

/// (1+1)-ES with the 1/5 success rule, starting from `start`: each iteration perturbs 1-3
/// constants (log-normal for scale constants), scores the mean map over `seeds`, keeps the
/// better. Returns the best report, its constants and the accepted steps. `progress` sees each
/// iteration (index, candidate loss, best loss).
pub fn search(
    start: MlConstants,
    iterations: usize,
    search_seed: u64,
    seeds: &[u64],
    progress: &mut dyn FnMut(usize, f64, f64),
    on_best: &mut dyn FnMut(&MlConstants),
) -> Result<(CalibrationReport, MlConstants, Vec<SearchStep>), OpenLoopError> {
    let ks = knobs();
    let mut rng = ChaCha8Rng::seed_from_u64(search_seed);
    let mut best = start;
    let (mut best_rep, _) = evaluate(best, seeds)?;
    let mut steps = vec![SearchStep {
        iteration: 0,
        loss: best_rep.loss,
        constants: best,
    }];
    let mut sigma = 0.3;
    for it in 1..=iterations {
        let mut cand = best;
        let n = rng.random_range(1..=3);
        for _ in 0..n {
            let k = &ks[rng.random_range(0..ks.len())];
            let v = (k.get)(&cand);
            let z: f64 =
                (0..4).map(|_| rng.random::<f64>()).sum::<f64>() * 1.7320508 - 2.0 * 1.7320508;
            let nv = match k.step {
                Step::Log => v * (sigma * z).exp(),
                Step::Linear => v + sigma * z * (k.hi - k.lo) * 0.25,
                Step::Angle => {
                    let nv = v + sigma * z * (k.hi - k.lo) * 0.25;
                    (nv + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                        - std::f64::consts::PI
                }
            };
            (k.set)(&mut cand, nv.clamp(k.lo, k.hi));
        }
        let (rep, _) = evaluate(cand, seeds)?;
        if rep.loss < best_rep.loss {
            best = cand;
            best_rep = rep;
            steps.push(SearchStep {
                iteration: it,
                loss: best_rep.loss,
                constants: best,
            });
            on_best(&best);
            sigma = (sigma * 1.5).min(1.0);
        } else {
            sigma = (sigma * 0.9).max(0.02);
        }
        progress(
            it,
            steps.last().map(|s| s.loss).unwrap_or(f64::NAN),
            best_rep.loss,
        );
    }
    Ok((best_rep, best, steps))
}

/// Names of the searched constants (for the report).
pub fn knob_names() -> Vec<&'static str> {
    knobs().iter().map(|k| k.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::openloop::MapPoint;

    /// Two seeds' maps whose mean meets "J_W > 1 everywhere" while one of them does not: the
    /// per-seed row sees it (the loss, the mean map's, does not).
    #[test]
    fn rows_over_every_point_are_read_on_each_seed_map() {
        let map = |j_w_hf: f64, j_k_hf: f64| {
            let p = |f: f64, j_k: f64, j_w: f64| MapPoint {
                f,
                dc: 0.5,
                j_k,
                j_w,
                c_mu: 0.25,
            };
            OpenLoopMap::from_points(
                1.0,
                1.0,
                vec![0.36],
                vec![p(20.0, 2.3, 2.2), p(200.0, j_k_hf, j_w_hf)],
            )
        };
        let te = TrailingEdgeSpectrum {
            peak_hz: 90.0,
            contrast: 2.0,
        };
        let both_fine = [map(1.05, 0.7), map(1.05, 0.7)];
        let one_low = [map(0.95, 0.7), map(1.15, 0.7)];
        let one_high_k = [map(1.05, 1.1), map(1.05, 0.7)];
        let (fine, _) = CalibrationReport::from_maps(&both_fine, te).unwrap();
        let (low, mean) = CalibrationReport::from_maps(&one_low, te).unwrap();
        let (high_k, _) = CalibrationReport::from_maps(&one_high_k, te).unwrap();
        assert!((mean.points[1].j_w - 1.05).abs() < 1e-12);
        assert!((low.jw_min - fine.jw_min).abs() < 1e-12);
        assert_eq!(low.jw_min_each, vec![0.95, 1.15]);
        assert!((low.loss - fine.loss).abs() < 1e-9, "{low:?} {fine:?}");
        assert_eq!(high_k.jk_above_75_max_each, vec![1.1, 0.7]);
        assert!((high_k.jk_above_75_max - 0.9).abs() < 1e-12);
        assert!(CalibrationReport::from_maps(&[], te).is_none());
        // A blown-up point above 75 Hz fails its seed's row.
        let (blown, _) =
            CalibrationReport::from_maps(&[map(1.05, f64::NAN), map(1.05, 0.7)], te).unwrap();
        assert!(blown.jk_above_75_max_each[0].is_nan());
        assert_eq!(blown.jk_above_75_max_each[1], 0.7);
    }

    /// No seeds is an error naming them, not a panic.
    #[test]
    fn evaluate_needs_a_seed() {
        let e = evaluate(MlConstants::default(), &[]).unwrap_err();
        assert!(e.to_string().contains("at least one seed"), "{e}");
    }
}
