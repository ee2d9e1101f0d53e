//! A 2-D vortex-blob mixing layer (the physics check of docs/plant.md §3.5): the free shear layer as a
//! regularised vortex sheet shed at the trailing edge (Krasny 1986 kernel), spatially developing
//! as in Inoue (1985), with the jets displacing the sheet where it leaves the plate. Roll-up,
//! pairing, lock-in and the layer's growth emerge from Biot-Savart alone: no growth shape, no
//! saturation or pairing law, no calibrated constant. A fraction of a second to a second per
//! 5-second run (O(N^2) in the 100-300 blobs in the domain), so it is not a campaign plant; it
//! checks how the fast model's optimum frequency moves with the station and the speed
//! (`mlc blob-check`).

use super::mixing_layer::{Flow, NP, SUBSTEPS};
use super::openloop::{Forcing, OpenLoopError, jw_weighted_optimum};
use crate::analysis::{
    CostAccumulator, CostSpec, MovingMean, dominant_frequency, mean, switch_rate,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Advection step = shedding interval = probe sample period (s).
const DT: f64 = 1e-3;
/// Blobs are dropped this far (m) past the station; beyond, the layer is closed by a flat
/// sheet.
const TAIL: f64 = 0.3;
/// `k delta` of the regularised sheet's largest growth (the root of
/// `(1 - z)(1 - e^{-z}) + z e^{-z} = 0`).
const K_DELTA_MAX: f64 = 1.446;
/// Rms of the natural disturbance: a random transverse offset of each shed blob, relative to
/// the core radius.
const NATURAL: f64 = 0.02;
/// Transverse displacement of the sheet by the jets per unit on-fraction, relative to the core
/// radius (the jets on lift the separating layer; the mean is taken out over each period).
const JET_LIFT: f64 = 0.5;

/// The Heun step's velocities at the start, predicted positions and velocities there.
#[derive(Clone, Debug, Default)]
struct Heun {
    ux: Vec<f64>,
    uy: Vec<f64>,
    px: Vec<f64>,
    py: Vec<f64>,
    ux2: Vec<f64>,
    uy2: Vec<f64>,
}

/// One layer at one station.
#[derive(Clone, Debug)]
pub struct VortexBlobLayer {
    flow: Flow,
    x: f64,
    /// Krasny's regularisation radius (m), chosen so that the sheet's linearly most amplified
    /// frequency is the fast model's f_te: linearised, the regularised sheet grows at
    /// `(dU/2) sqrt(k e^{-k delta} (1 - e^{-k delta}) / delta)`, largest at `k delta = 1.446`.
    delta: f64,
    /// Circulation of one blob, `dU Uc DT` (the vorticity flux `dU Uc` per shedding interval).
    gamma: f64,
    bx: Vec<f64>,
    by: Vec<f64>,
    /// Scratch of the Heun step, kept between steps.
    heun: Heun,
    rng: ChaCha8Rng,
    probes: [f64; NP],
}

impl VortexBlobLayer {
    /// A layer for `flow` with its rake at `x` (m), empty until `reset`.
    pub fn new(flow: Flow, x: f64) -> Result<Self, OpenLoopError> {
        flow.validate()?;
        if !(x.is_finite() && x > 0.0 && x <= 2.0) {
            return Err(OpenLoopError::OutOfRange {
                field: "x",
                value: x,
                allowed: "0 < x <= 2 m",
            });
        }
        let probes = super::mixing_layer::model::rake_y();
        Ok(VortexBlobLayer {
            flow,
            x,
            delta: K_DELTA_MAX * flow.uc() / (std::f64::consts::TAU * flow.f_te()),
            gamma: flow.du() * flow.uc() * DT,
            bx: Vec::new(),
            by: Vec::new(),
            heun: Heun::default(),
            rng: ChaCha8Rng::seed_from_u64(0),
            probes,
        })
    }

    /// The regularisation radius (m).
    pub fn delta(&self) -> f64 {
        self.delta
    }

    /// Number of blobs in the domain.
    pub fn n_blobs(&self) -> usize {
        self.bx.len()
    }

    /// Empty the domain and seed the natural disturbances.
    pub fn reset(&mut self, seed: u64) {
        self.bx.clear();
        self.by.clear();
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Streamwise velocity at (x, y): the mean plus the blobs' and the two closing sheets'
    /// (the plate upstream of x = 0, the layer beyond the domain) induced velocity.
    fn u_at(&self, x: f64, y: f64) -> f64 {
        let d2 = self.delta * self.delta;
        let mut u = 0.0;
        for (&xb, &yb) in self.bx.iter().zip(&self.by) {
            let (dx, dy) = (x - xb, y - yb);
            u += dy / (dx * dx + dy * dy + d2);
        }
        u * self.gamma / std::f64::consts::TAU + self.sheets(x, y).0
    }

    /// The mean plus the velocity (u, v) of a flat sheet of strength dU on y = 0 from -inf to 0
    /// and from the domain's end to +inf (regularised like the blobs): with the blobs, +-dU/2
    /// in the free streams, and no transverse velocity on an undisturbed sheet (each closing
    /// sheet alone induces a logarithmically infinite v; their sum is finite and cancels the
    /// lift the blob row's two ends would otherwise give it).
    fn sheets(&self, x: f64, y: f64) -> (f64, f64) {
        use std::f64::consts::{FRAC_PI_2, TAU};
        let d2 = y * y + self.delta * self.delta;
        let d = d2.sqrt();
        let end = self.x + TAIL;
        let up = FRAC_PI_2 - (x / d).atan();
        let down = FRAC_PI_2 - ((end - x) / d).atan();
        let du = self.flow.du();
        let u = self.flow.uc() + du / TAU * (y / d) * (up + down);
        let v = du / (2.0 * TAU) * ((x * x + d2) / ((x - end) * (x - end) + d2)).ln();
        (u, v)
    }

    /// Velocities of every blob at positions (xs, ys) into (ux, uy).
    fn velocities(&self, xs: &[f64], ys: &[f64], ux: &mut Vec<f64>, uy: &mut Vec<f64>) {
        let d2 = self.delta * self.delta;
        let k = self.gamma / std::f64::consts::TAU;
        let n = xs.len();
        ux.clear();
        uy.clear();
        for i in 0..n {
            let (xi, yi) = (xs[i], ys[i]);
            let (mut u, mut v) = (0.0, 0.0);
            for j in 0..n {
                let (dx, dy) = (xi - xs[j], yi - ys[j]);
                let r = 1.0 / (dx * dx + dy * dy + d2);
                u += dy * r;
                v -= dx * r;
            }
            let (su, sv) = self.sheets(xi, yi);
            ux.push(k * u + su);
            uy.push(k * v + sv);
        }
    }

    /// One control period with the jets' on-fraction `on` (0..1) less its mean `mean` (the duty
    /// cycle, so the sheet is displaced about y = 0):
    /// shed a blob, advance every blob (Heun), drop those past the domain, write the rake's
    /// streamwise velocities into `sensors` (21 probes).
    pub fn step(&mut self, on: f64, mean: f64, sensors: &mut [f64]) {
        // Taken out of `self` while `velocities` reads the blobs through it.
        let mut h = std::mem::take(&mut self.heun);
        self.velocities(&self.bx, &self.by, &mut h.ux, &mut h.uy);
        h.px.clear();
        h.py.clear();
        for i in 0..self.bx.len() {
            h.px.push(self.bx[i] + DT * h.ux[i]);
            h.py.push(self.by[i] + DT * h.uy[i]);
        }
        self.velocities(&h.px, &h.py, &mut h.ux2, &mut h.uy2);
        for i in 0..self.bx.len() {
            self.bx[i] += 0.5 * DT * (h.ux[i] + h.ux2[i]);
            self.by[i] += 0.5 * DT * (h.uy[i] + h.uy2[i]);
        }
        self.heun = h;
        // Shed after the others have moved on: the new blob carries the circulation of the
        // segment [0, Uc DT] from its middle.
        let z: f64 = (0..4).map(|_| self.rng.random::<f64>()).sum::<f64>() - 2.0;
        let lift = self.delta * (JET_LIFT * (on - mean) + NATURAL * z * 3f64.sqrt());
        self.bx.push(0.5 * self.flow.uc() * DT);
        self.by.push(lift);
        let end = self.x + TAIL;
        let mut i = 0;
        while i < self.bx.len() {
            if self.bx[i] > end {
                self.bx.swap_remove(i);
                self.by.swap_remove(i);
            } else {
                i += 1;
            }
        }
        for (s, &y) in sensors.iter_mut().zip(&self.probes) {
            *s = self.u_at(self.x, y);
        }
    }
}

/// What one open-loop run of the blob layer measured at the rake.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlobRun {
    pub k: f64,
    pub w: f64,
    /// Momentum thickness of the mean profile over the evaluation window,
    /// `sum_i (U1 - U_i)(U_i - U2) / dU^2 dy` over the probes (m).
    pub theta: f64,
}

/// One open-loop run (`spec` timing; the domain fills during the settle time).
pub fn blob_run(
    flow: Flow,
    x: f64,
    forcing: Forcing,
    seed: u64,
    spec: CostSpec,
) -> Result<BlobRun, OpenLoopError> {
    forcing.validate()?;
    check_dt(spec)?;
    if forcing == Forcing::Steady {
        // The jets only displace the sheet about its mean here: steady blowing would be
        // indistinguishable from no forcing.
        return Err(OpenLoopError::OutOfRange {
            field: "forcing",
            value: 1.0,
            allowed: "unforced or periodic (the blob layer has no steady-blowing effect)",
        });
    }
    let dc = match forcing {
        Forcing::Periodic { dc, .. } => dc,
        _ => 0.0,
    };
    let mut frac = [0.0; SUBSTEPS];
    let (run, _) = blob_episode(flow, x, seed, spec, |tick, _| {
        forcing.fractions(tick, spec.dt, &mut frac);
        (frac.iter().sum::<f64>() / SUBSTEPS as f64, dc)
    })?;
    Ok(run)
}

/// The layer advances one shedding interval per sample, so it runs at its own `DT` only.
fn check_dt(spec: CostSpec) -> Result<(), OpenLoopError> {
    if spec.dt != DT {
        return Err(OpenLoopError::OutOfRange {
            field: "dt",
            value: spec.dt,
            allowed: "0.001 s (the blob layer sheds and samples once per millisecond)",
        });
    }
    Ok(())
}

/// One run of the layer whose jets take, each period, the on-fraction and the mean it is
/// displaced about from `command(tick, rake)` (`rake`: the probes' reading after the previous
/// period, zeros before the first): the costs, the mean-profile thickness and the commands.
fn blob_episode(
    flow: Flow,
    x: f64,
    seed: u64,
    spec: CostSpec,
    mut command: impl FnMut(usize, &[f64; NP]) -> (f64, f64),
) -> Result<(BlobRun, Vec<f64>), OpenLoopError> {
    let mut layer = VortexBlobLayer::new(flow, x)?;
    layer.reset(seed);
    let mut acc = CostAccumulator::new(NP, spec)?;
    let mut s = [0.0; NP];
    let mut mean = [0.0; NP];
    let settle = spec.settle_ticks();
    let mut commands = Vec::with_capacity(spec.total_ticks());
    for tick in 0..spec.total_ticks() {
        let (on, about) = command(tick, &s);
        commands.push(on);
        layer.step(on, about, &mut s);
        acc.feed(&s);
        if tick >= settle {
            mean.iter_mut().zip(&s).for_each(|(m, v)| *m += v);
        }
    }
    let n = (spec.total_ticks() - settle).max(1) as f64;
    let dy = layer.probes[1] - layer.probes[0];
    let (u1, u2, du) = (flow.u1, flow.u2, flow.du());
    let theta = mean
        .iter()
        .map(|m| {
            let u = m / n;
            (u1 - u) * (u - u2) / (du * du) * dy
        })
        .sum();
    let c = acc.costs();
    Ok((
        BlobRun {
            k: c.k,
            w: c.w,
            theta,
        },
        commands,
    ))
}

/// What drives the jets in a [`blob_driven`] run. Either way the sheet is displaced about the
/// command's causal moving mean over the cost window `tau` (a closed loop's duty cycle is not
/// known in advance).
#[derive(Clone, Copy, Debug)]
pub enum BlobDrive<'a> {
    /// One on-fraction (0..1) per period from the first; 0 past its end.
    Schedule(&'a [f64]),
    /// The relay `b = H(sign u'_k)` on rake probe `probe`: its streamwise velocity less the
    /// causal moving mean over `tau`, read after the previous period, as the campaign's loop
    /// gives a law `S = u'`. With `noise` > 0 the relay reads `u' + noise rms(u') z`, z white
    /// (one near-Gaussian draw per period from its own stream of the seed) and rms(u') the
    /// causal rms over `tau`: the layer has no fine scales and no wire noise of its own, and
    /// this gives its probes the share of white content a hot wire's signal has (a variance
    /// share `noise^2 / (1 + noise^2)`).
    Relay { probe: usize, sign: f64, noise: f64 },
}

/// Largest relative rms of [`BlobDrive::Relay`]'s added noise.
pub const MAX_RELAY_NOISE: f64 = 10.0;
/// The relay noise's stream of the seed (the layer's own draws use stream 0).
const RELAY_NOISE_STREAM: u64 = 2;

/// A driven run: the costs, and the command's duty cycle and dominant frequency over the
/// scoring window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlobDriven {
    pub run: BlobRun,
    pub duty: f64,
    /// NaN for a constant command.
    pub dominant_hz: f64,
    /// Switch-ons per second ([`switch_rate`]).
    pub switch_hz: f64,
}

/// One run of the layer under `drive` (see [`BlobDrive`]), `spec` timing.
pub fn blob_driven(
    flow: Flow,
    x: f64,
    drive: BlobDrive<'_>,
    seed: u64,
    spec: CostSpec,
) -> Result<BlobDriven, OpenLoopError> {
    check_dt(spec)?;
    if let BlobDrive::Relay { probe, noise, .. } = drive {
        if probe >= NP {
            return Err(OpenLoopError::OutOfRange {
                field: "probe",
                value: probe as f64,
                allowed: "a rake probe, 0..=20",
            });
        }
        if !(0.0..=MAX_RELAY_NOISE).contains(&noise) {
            return Err(OpenLoopError::OutOfRange {
                field: "noise",
                value: noise,
                allowed: "a relative rms in [0, 10]",
            });
        }
    }
    let window = (spec.tau / spec.dt).round() as usize;
    let mut probe_mean = MovingMean::new(1, window);
    let mut probe_power = MovingMean::new(1, window);
    let mut noise_rng = ChaCha8Rng::seed_from_u64(seed);
    noise_rng.set_stream(RELAY_NOISE_STREAM);
    let mut command_mean = MovingMean::new(1, window);
    let (run, commands) = blob_episode(flow, x, seed, spec, |tick, rake| {
        let on = match drive {
            BlobDrive::Schedule(s) => s.get(tick).copied().unwrap_or(0.0),
            BlobDrive::Relay { probe, sign, noise } => {
                if tick == 0 {
                    0.0
                } else {
                    let u = rake[probe];
                    let mut fluct = u - probe_mean.push(&[u])[0];
                    if noise > 0.0 {
                        let rms = probe_power.push(&[fluct * fluct])[0].sqrt();
                        // Four uniforms: near-Gaussian, unit variance after the sqrt(3).
                        let z = ((0..4).map(|_| noise_rng.random::<f64>()).sum::<f64>() - 2.0)
                            * 3f64.sqrt();
                        fluct += noise * rms * z;
                    }
                    if sign * fluct > 0.0 { 1.0 } else { 0.0 }
                }
            }
        };
        (on, command_mean.push(&[on])[0])
    })?;
    let scored = &commands[spec.settle_ticks().min(commands.len())..];
    Ok(BlobDriven {
        run,
        duty: mean(scored),
        dominant_hz: dominant_frequency(scored, DT).unwrap_or(f64::NAN),
        switch_hz: switch_rate(scored, DT),
    })
}

/// The blob layer's dc-50 % forcing at `freqs`: J_K, J_W per frequency and their
/// [`jw_weighted_optimum`], from one seed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BlobOptimum {
    pub x: f64,
    pub unforced: BlobRun,
    pub optimum_hz: f64,
    pub freqs: Vec<f64>,
    pub j_w: Vec<f64>,
    pub j_k: Vec<f64>,
}

pub fn blob_optimum(
    flow: Flow,
    x: f64,
    freqs: &[f64],
    seed: u64,
    spec: CostSpec,
) -> Result<BlobOptimum, OpenLoopError> {
    let unforced = blob_run(flow, x, Forcing::Unforced, seed, spec)?;
    let runs = freqs
        .par_iter()
        .map(|&f| blob_run(flow, x, Forcing::Periodic { f, dc: 0.5 }, seed, spec))
        .collect::<Result<Vec<_>, _>>()?;
    let j_w: Vec<f64> = runs.iter().map(|r| r.w / unforced.w).collect();
    let j_k: Vec<f64> = runs.iter().map(|r| r.k / unforced.k).collect();
    Ok(BlobOptimum {
        x,
        unforced,
        optimum_hz: jw_weighted_optimum(freqs.iter().copied().zip(j_w.iter().copied())),
        freqs: freqs.to_vec(),
        j_w,
        j_k,
    })
}

/// The check's forcing frequencies: 14 log-spaced from 3 to 100 Hz. The blobs are shed every
/// millisecond, so a wavelength at 100 Hz holds ten of them; above, near the sheet's own most
/// amplified frequency and with fewer blobs per wavelength, J_W jumped (1.46 at 150 Hz in a
/// first version) and moved the LS 200 mm centroid by 15 %.
pub fn blob_frequencies() -> Vec<f64> {
    (0..14)
        .map(|i| 3.0 * (100.0f64 / 3.0).powf(i as f64 / 13.0))
        .collect()
}

/// The check's timing: 1 s to fill the domain, T = 4 s, u' about a 1 s moving mean (the
/// paper's 2 s would need longer runs).
pub fn blob_spec() -> CostSpec {
    CostSpec {
        dt: DT,
        tau: 1.0,
        settle: 1.0,
        t_eval: 4.0,
    }
}

/// One row of the scaling check: a flow and station, its base momentum thickness
/// `theta_0 + c lambda x` (the fast model's), and the J_W-weighted optimum frequency of the
/// dc-50 % forcing in the blob layer and in the fast model, on the same frequencies.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScalingRow {
    pub flow: String,
    pub x: f64,
    pub uc: f64,
    pub theta_base: f64,
    pub blob_hz: f64,
    pub fast_hz: f64,
    pub blob: BlobOptimum,
}

/// LS 200 mm, LS 500 mm and HS 200 mm, in that order (see [`ScalingRow`]). The fast model runs
/// its shipped constants with T = 5 s and its own 2 s moving mean.
pub fn scaling_check(seed: u64) -> Result<Vec<ScalingRow>, OpenLoopError> {
    use super::mixing_layer::{MlConfig, MlConstants};
    let freqs = blob_frequencies();
    let c = MlConstants::default();
    let fast_spec = CostSpec {
        t_eval: 5.0,
        ..CostSpec::default()
    };
    [
        ("ls", Flow::ls(), 0.2),
        ("ls", Flow::ls(), 0.5),
        ("hs", Flow::hs(), 0.2),
    ]
    .into_iter()
    .map(|(name, flow, x)| {
        let blob = blob_optimum(flow, x, &freqs, seed, blob_spec())?;
        let map = super::openloop::open_loop_map(
            MlConfig::new(flow, x),
            c,
            seed,
            &freqs,
            &[0.5],
            fast_spec,
        )?;
        Ok(ScalingRow {
            flow: name.to_string(),
            x,
            uc: flow.uc(),
            theta_base: c.theta_base(&flow, x),
            blob_hz: blob.optimum_hz,
            fast_hz: jw_weighted_optimum(map.points.iter().map(|p| (p.f, p.j_w))),
            blob,
        })
    })
    .collect()
}

/// The check's ratios, LS 500 / LS 200 mm (`_x`) and HS / LS at 200 mm (`_u`), of the optimum
/// frequency in each model and of `1/theta` and `Uc/theta` (the fast model's base thickness,
/// and the blob layer's own unforced momentum thickness at the rake).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct ScalingRatios {
    pub theta_x: f64,
    pub theta_u: f64,
    pub blob_theta_x: f64,
    pub blob_theta_u: f64,
    pub blob_x: f64,
    pub blob_u: f64,
    pub fast_x: f64,
    pub fast_u: f64,
}

impl ScalingRatios {
    /// From the rows of [`scaling_check`] (LS 200, LS 500, HS 200 mm).
    pub fn of(rows: &[ScalingRow]) -> Self {
        let (a, b, h) = (&rows[0], &rows[1], &rows[2]);
        let (ta, tb, th) = (
            a.blob.unforced.theta,
            b.blob.unforced.theta,
            h.blob.unforced.theta,
        );
        ScalingRatios {
            theta_x: a.theta_base / b.theta_base,
            theta_u: (h.uc / h.theta_base) / (a.uc / a.theta_base),
            blob_theta_x: ta / tb,
            blob_theta_u: (h.uc / th) / (a.uc / ta),
            blob_x: b.blob_hz / a.blob_hz,
            blob_u: h.blob_hz / a.blob_hz,
            fast_x: b.fast_hz / a.fast_hz,
            fast_u: h.fast_hz / a.fast_hz,
        }
    }
}
