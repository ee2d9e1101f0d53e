//! The flow model of the mixing-layer surrogate: a bank of octave bands excited at the trailing
//! edge (forcing through a receptivity, natural disturbances through seeded noise), a spatial
//! march of band amplitudes, momentum thickness and fine-scale turbulence from the trailing edge
//! to the rake (linear stability of the tanh profile, mean-field saturation, subharmonic pairing,
//! thickening by coherent production, eddy-viscosity damping), and the probes.
//!
//! Everything travels at Uc, so by the method of characteristics the packet reaching the rake at
//! t left the trailing edge at t - x/Uc: the forcing is delayed by an exact ring buffer, the
//! march is a memoryless map along one characteristic. Growth, saturation and pairing act on
//! slowly varying envelopes, so the march runs every [`MARCH_EVERY`] control periods and hands
//! a complex gain per band to the per-tick path; the carriers (band filters) and the probes are
//! updated every tick. Nothing here allocates after construction; nothing here knows about laws.

use serde::{Deserialize, Serialize};

/// Number of octave bands.
pub const NB: usize = 8;
/// Bands sub-stepped at 4 x the control rate (the two highest, to keep square-wave harmonics
/// above 500 Hz from aliasing onto them).
pub const NTOP: usize = 2;
pub const TOP_SUB: usize = 4;
/// Number of rake probes.
pub const NP: usize = 21;
/// Control periods between two marches.
pub const MARCH_EVERY: usize = 8;
/// Rake span (m): 21 probes, 9.2 mm apart, centred on the layer.
pub const RAKE_SPAN: f64 = 0.184;

/// The probes' transverse positions (m), y > 0 on the U1 side.
pub fn rake_y() -> [f64; NP] {
    std::array::from_fn(|i| (i as f64 - (NP - 1) as f64 / 2.0) * RAKE_SPAN / (NP - 1) as f64)
}
/// Hot-wire resolution (m/s).
pub const RESOLUTION: f64 = 0.05;

/// The model constants the calibration searches over (defaults: the shipped calibration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlConstants {
    /// Base spreading of theta, `dtheta/dx = c_spread lambda + ...`: the standard rate of the
    /// natural layer (its unresolved structures and their turbulence, Brown & Roshko 1974).
    pub c_spread: f64,
    /// Extra spreading by the fine-scale turbulence the march carries (an eddy viscosity
    /// `nu_t ~ theta sqrt(k)` in the momentum integral): `dtheta/dx += c_nut sqrt(k) / Uc`.
    /// Near zero behind the laminar boundary layer of the unforced flow; under forcing the
    /// jets' and the cascade's turbulence thicken the layer with it.
    pub c_nut: f64,
    /// Maximum spatial growth `-alpha_i theta = kappa_g lambda` at St = 0.032.
    pub kappa_g: f64,
    /// Neutral Strouhal number relative to 0.032 (St_n = 0.08 -> 2.5).
    pub s_neutral: f64,
    /// Mean-field saturation: growth reduced by `mu sum |a|^2` (a = band amplitude / dU).
    pub mu: f64,
    /// Eddy-viscosity damping `kappa_nu sqrt(k_t) S^2` of high-Strouhal bands.
    pub kappa_nu: f64,
    /// Subharmonic (pairing) coupling.
    pub kappa_p: f64,
    /// Phase of the pairing coupling (rad): which fundamental/subharmonic phase relation is
    /// amplifying (Monkewitz 1988); decides which duty cycles favour pairing.
    pub pairing_phase: f64,
    /// Thickening by the coherent production, relative to the base spreading at the
    /// saturation energy `kappa_g lambda / mu` (signed: reverses past neutral).
    pub kappa_th: f64,
    /// Share of the energy removed by saturation that feeds the fine-scale turbulence.
    pub chi: f64,
    /// Dissipation of the fine-scale turbulence, `c_eps k^{3/2} / theta`.
    pub c_eps: f64,
    /// Equilibrium k/dU^2 of the self-similar layer: the shear production of fine-scale
    /// turbulence balances the dissipation there when no coherent energy cascades down.
    pub kt_eq: f64,
    /// Suppression of that shear production by coherent energy in bands past neutral (region
    /// II of Oster & Wygnanski: the structures return energy to the mean flow and the layer
    /// stops producing fine-scale turbulence): factor `max(0, 1 - kappa_sup E_II / E_sat)`.
    pub kappa_sup: f64,
    /// Receptivity of the trailing edge to the jets' momentum flux.
    pub eps0: f64,
    /// Low-frequency receptivity corner (in units of f_KH at the trailing edge).
    pub s_r: f64,
    /// Broadband natural disturbance level at the trailing edge (noise into the band bank; the
    /// near wake adds its own part near f_KH, see `n_nw`).
    pub eta: f64,
    /// Fine-scale turbulence k/dU^2 leaving a laminar / turbulent boundary layer.
    pub kt_lam: f64,
    pub kt_turb: f64,
    /// Fine-scale turbulence injected by the jets per unit mean momentum flux (steady blowing).
    pub kappa_b: f64,
    /// Quality factor of the octave band filters.
    pub q_band: f64,
    /// Streamwise share of the fine-scale turbulence at the probes, `u'_t = c_u sqrt(k) sech^2`.
    pub c_u: f64,
    /// Hot-wire noise (m/s rms) before quantisation.
    pub sigma_meas: f64,
    /// Calibration drift of each hot wire between evaluations: the relative rms of its gain,
    /// drawn per wire from the evaluation's seed and held for the run (ambient temperature
    /// drifts over a generation; the paper's 0.05 m/s precision is 1.7 % of 3 m/s). Independent
    /// draws treat any two evaluations, and an evaluation and its generation's reference, as far
    /// apart in time: an upper bound for evaluations close together. In [0, 0.25] (a gain stays
    /// positive). Hand-set, not searched: with the flow's own 1 % it gives W its
    /// evaluation-to-evaluation spread.
    pub wire_drift: f64,
    /// Slow environmental unsteadiness (free-stream turbulence, speed drift): relative rms and
    /// time scale (s) of an Ornstein-Uhlenbeck modulation of the fine-scale turbulence
    /// production. With `wire_drift`, sets the evaluation-to-evaluation spread of J (hand-set,
    /// not searched).
    pub env_sigma: f64,
    pub env_tau: f64,
    /// Half-height of a band's rolled-up cores relative to its wavelength: the band's u' is
    /// flat across the cores and decays like the field of a vortex row outside them.
    pub core: f64,
    /// Thickening of the initial layer by the jets' mean momentum flux (mass injection at the
    /// trailing edge): `theta_0 (1 + kappa_q <q>)`.
    pub kappa_q: f64,
    /// Half height of a band's flat part across the vorticity layer, in local momentum
    /// thicknesses: a wave's u' is of order one inside the layer and decays like its
    /// irrotational field `exp(-2 pi |y| / lambda)` outside (Michalke's eigenfunctions).
    pub c_in: f64,
    /// Breathing of the mean profile at the probes: the thickness the tanh profile is drawn
    /// with is its slow mean (0.5 s) plus `breathe` times the excursion the march gives (the
    /// layer thickening as structures pass); 1 draws the march's thickness as it is.
    pub breathe: f64,
    /// Spectral shape of the natural disturbances (one white draw per period, coloured per
    /// band): band m's natural input is `eta (1 + a_nw exp(n_nw (G(F_m / f_KH) - 1)))`, G the
    /// growth shape. `eta` is the broadband level (free-stream turbulence, the tunnel); the
    /// second term is an empirical peak at f_KH standing for the boundary layers' fluctuations
    /// amplified in the near wake of the splitter plate, upstream of the free layer the march
    /// describes. `n_nw` sets its width (6: 0.22 of its f_KH value at f_KH / 2), `a_nw` its
    /// height relative to the broadband level. The jets' disturbance is of finite amplitude from
    /// the start (jet velocity ~0.6 U1) and keeps its own receptivity.
    pub n_nw: f64,
    /// Amplitude of the near wake's part at f_KH relative to the broadband level (see `n_nw`).
    pub a_nw: f64,
    /// Half height of the flat part of the fine-scale turbulence's probe profile, in probe
    /// thicknesses: `sech^2((|y| - turb_flat theta) / 2 theta)` beyond it, 1 inside. The
    /// turbulent fluid is carried and engulfed by the large structures and fills the cores and
    /// braids out towards the visual thickness (intermittency ~1 across the core region,
    /// Wygnanski & Fiedler 1970), not only the mean shear's `sech^2(y / 2 theta)`.
    pub turb_flat: f64,
}

impl MlConstants {
    /// The base momentum thickness `theta_0 + c_spread lambda x` of `flow` at `x` (m): the
    /// natural layer's, without the forced thickening (mechanism 2 of docs/plant.md §2).
    pub fn theta_base(&self, flow: &super::flow::Flow, x: f64) -> f64 {
        flow.theta0() + self.c_spread * flow.lambda() * x
    }

    /// The starting point of the shipped calibration search: literature-range values, refined
    /// by exploratory searches on earlier versions of this model (docs/plant.md, section 3).
    pub fn initial_guess() -> Self {
        MlConstants {
            a_nw: 0.631,
            breathe: 1.31,
            c_eps: 0.0231,
            c_in: 0.0267,
            c_nut: 0.0488,
            c_spread: 0.03,
            c_u: 0.367,
            chi: 0.0013,
            core: 0.219,
            env_sigma: 0.35,
            env_tau: 1.5,
            eps0: 0.151,
            eta: 0.286,
            kappa_b: 0.052,
            kappa_g: 0.104,
            kappa_nu: 0.0184,
            kappa_p: 1.02,
            kappa_q: 0.327,
            kappa_sup: 3.25,
            kappa_th: 5.54,
            kt_eq: 0.0209,
            kt_lam: 0.0001,
            kt_turb: 0.001,
            mu: 0.735,
            n_nw: 7.4,
            pairing_phase: 2.59,
            q_band: 2.43,
            s_neutral: 2.5,
            s_r: 0.0259,
            sigma_meas: 0.02,
            wire_drift: 0.02,
            turb_flat: 3.0,
        }
    }
}

/// Why a JSON text is not a set of [`MlConstants`]: each names the constant at fault.
#[derive(Debug, thiserror::Error)]
pub enum ConstantsError {
    #[error("not valid JSON: {0}")]
    Json(String),
    #[error("expected a JSON object of mixing-layer constants (`{{\"mu\": 1.0, ...}}`)")]
    NotObject,
    #[error("unknown constant `{name}` (the constants are: {known})")]
    Unknown { name: String, known: String },
    #[error("constant `{name}` must be a number, got {got}")]
    NotNumber { name: String, got: String },
    #[error("constant `{name}` is missing (every constant must be given)")]
    Missing { name: String },
}

impl MlConstants {
    /// Parse a JSON object holding every constant, naming the constant at fault when one is
    /// unknown (a misspelt name would otherwise be ignored), missing or not a number.
    pub fn from_json_str(text: &str) -> Result<Self, ConstantsError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ConstantsError::Json(e.to_string()))?;
        let obj = v.as_object().ok_or(ConstantsError::NotObject)?;
        let names = match serde_json::to_value(MlConstants::default()) {
            Ok(serde_json::Value::Object(m)) => m.keys().cloned().collect::<Vec<_>>(),
            _ => Vec::new(),
        };
        for (name, value) in obj {
            if !names.contains(name) {
                return Err(ConstantsError::Unknown {
                    name: name.clone(),
                    known: names.join(", "),
                });
            }
            if !value.is_number() {
                return Err(ConstantsError::NotNumber {
                    name: name.clone(),
                    got: value.to_string(),
                });
            }
        }
        if let Some(name) = names.iter().find(|n| !obj.contains_key(*n)) {
            return Err(ConstantsError::Missing { name: name.clone() });
        }
        serde_json::from_value(v).map_err(|e| ConstantsError::Json(e.to_string()))
    }
}

impl Default for MlConstants {
    /// The shipped calibration: the output of `mlc calibrate` (the search of
    /// [`crate::sim::calibrate::SHIPPED_SEARCH`] from [`MlConstants::initial_guess`]), exact.
    #[allow(clippy::excessive_precision)]
    fn default() -> Self {
        MlConstants {
            a_nw: 0.7359460520818188,
            breathe: 1.3493695891542243,
            c_eps: 0.05465419888890699,
            c_in: 0.015919164010027284,
            c_nut: 0.0522098337295,
            c_spread: 0.03,
            c_u: 0.3634579068583957,
            chi: 0.0010146770638086828,
            core: 0.21797324517576572,
            env_sigma: 0.35,
            env_tau: 1.5,
            eps0: 0.15914705292641879,
            eta: 0.29971741259872126,
            kappa_b: 0.09174014333822997,
            kappa_g: 0.10719578480213524,
            kappa_nu: 0.020900466823334525,
            kappa_p: 1.0135918357699452,
            kappa_q: 0.2014443000591492,
            kappa_sup: 3.377143217044791,
            kappa_th: 5.534140546524683,
            kt_eq: 0.022988665868325656,
            kt_lam: 0.0001,
            kt_turb: 0.001,
            mu: 0.7103309050596183,
            n_nw: 7.845236416266838,
            pairing_phase: 2.6144086329932996,
            q_band: 2.4076267071997606,
            s_neutral: 2.5,
            s_r: 0.03150552281439372,
            sigma_meas: 0.02,
            wire_drift: 0.02,
            turb_flat: 2.939956707701453,
        }
    }
}

/// Growth shape of the tanh profile (Michalke 1965; Monkewitz & Huerre 1982) against
/// `s = St / 0.032`: 0 at s = 0, 1 at s = 1, 0 at the neutral `sn`, damped beyond (floor -2).
#[inline(always)]
pub fn growth_shape(s: f64, sn: f64) -> f64 {
    growth_shape_w(s, 1.0 / ((sn - 1.0) * (sn - 1.0)))
}

/// [`growth_shape`] with its weight past the maximum precomputed (`w_hi = 1 / (sn - 1)^2`,
/// [`Geometry::gs_w`]): same bits, branch-free (a select), so the march's band loop vectorises.
#[inline(always)]
fn growth_shape_w(s: f64, w_hi: f64) -> f64 {
    let t = s - 1.0;
    let w = if t < 0.0 { 1.0 } else { w_hi };
    (1.0 - t * t * w).max(-2.0)
}

/// exp(x) by the (2,2) Pade approximant, argument clamped to [-3, 3] (segment growth factors):
/// relative error 0.15 % at |x| = 1, 5 % at |x| = 2; part of the model, not a libm stand-in.
#[inline(always)]
pub fn pade_exp(x: f64) -> f64 {
    let x = x.clamp(-3.0, 3.0);
    let x2 = x * x / 12.0;
    (1.0 + 0.5 * x + x2) / (1.0 - 0.5 * x + x2)
}

/// tanh by Lambert's continued fraction (7/6), clamped to |x| <= 4.97: error < 1e-6 on
/// |x| < 3 and < 2e-4 beyond (a model profile, not a libm replacement).
#[inline(always)]
pub fn fast_tanh(x: f64) -> f64 {
    let x = x.clamp(-4.97, 4.97);
    let x2 = x * x;
    let p = x * (135135.0 + x2 * (17325.0 + x2 * (378.0 + x2)));
    let q = 135135.0 + x2 * (62370.0 + x2 * (3150.0 + 28.0 * x2));
    (p / q).clamp(-1.0, 1.0)
}

/// `|atan2(y, x)|` in [0, pi] by octant reduction and a degree-9 odd polynomial (error < 2e-5
/// rad): the bands' phase advance per period, without a libm call.
#[inline(always)]
pub fn abs_atan2(y: f64, x: f64) -> f64 {
    let (ay, ax) = (y.abs(), x.abs());
    let (lo, hi) = if ay < ax { (ay, ax) } else { (ax, ay) };
    // Branch-free (the march's band loop vectorises): at the origin t = 0/0, selected away below.
    let t = lo / hi;
    let t2 = t * t;
    let a = t * (0.99986 + t2 * (-0.3302995 + t2 * (0.180141 + t2 * (-0.085133 + t2 * 0.0208351))));
    let a = if ay > ax {
        std::f64::consts::FRAC_PI_2 - a
    } else {
        a
    };
    let a = if x < 0.0 { std::f64::consts::PI - a } else { a };
    if hi == 0.0 { 0.0 } else { a }
}

/// Fixed geometry of one (flow, station): band frequencies, filters, march grid, probe shapes.
#[derive(Clone, Debug)]
pub struct Geometry {
    pub c: MlConstants,
    pub uc: f64,
    pub du: f64,
    pub lambda: f64,
    pub theta0: f64,
    /// Band centre frequencies (Hz): 2 f_KH, f_KH, f_KH/2, ...
    pub f: [f64; NB],
    /// `F_m / (0.032 Uc)`: S_m = fs_m theta.
    pub fs: [f64; NB],
    /// Receptivity per band.
    pub eps: [f64; NB],
    /// Filter pole (re, im) and input gain per band (per control period, or per top sub-step);
    /// the poles as two arrays, which the per-period band bank reads lane by lane.
    pub pole_re: [f64; NB],
    pub pole_im: [f64; NB],
    pub bgain: [f64; NB],
    /// Input gain of the natural disturbances per band (`bgain` times the near wake's
    /// selectivity, see [`MlConstants::n_nw`]).
    pub nat_gain: [f64; NB],
    /// March segment lengths (m).
    pub dx: Vec<f64>,
    /// Probe positions (m) and the decay of each band's irrotational field from the centre,
    /// `phi[m][i] = exp(-2 pi |y_i| / lambda_m)` (a wave's, or a vortex row's, induced field;
    /// the flat part across the layer and the cores is applied per march).
    pub y: [f64; NP],
    pub phi: [[f64; NP]; NB],
    /// `2 pi / lambda_m` (1/m): the decay rate of each band's irrotational field.
    pub kwave: [f64; NB],
    /// Initial fine-scale turbulence k/dU^2.
    pub kt0: f64,
    /// Forcing delay x/Uc in valve sub-steps.
    pub delay_sub: usize,
    /// e^{i pairing_phase}.
    pub pair_rot: (f64, f64),
    /// `kappa_th mu / (kappa_g lambda)`: thickening per unit coherent production.
    pub th_scale: f64,
    /// `mu / (kappa_g lambda)`: inverse saturation energy of the most amplified band.
    pub inv_sat: f64,
    /// `(kappa_g lambda / mu) dU^2`: the largest band energy at the probes (m^2/s^2), the
    /// saturation amplitude squared.
    pub a_max2: f64,
    /// `1 / (s_neutral - 1)^2`: the growth shape's weight past the maximum.
    pub gs_w: f64,
    /// `c_nut dU / Uc`: the eddy-viscosity spreading per unit `sqrt(k_t / dU^2)`.
    pub nut_spread: f64,
    /// Per-geometry factors of the march, computed once (the same operations the march did
    /// per call): the pairing detuning's half width `0.5 F_m / Q` per band, `1 / (0.032 Uc)`,
    /// `kappa_g lambda`, the dissipation `c_eps dU / Uc` and the shear production at
    /// equilibrium `diss sqrt(kt_eq)`.
    pub tune_bw: [f64; NB],
    pub per_hz: f64,
    pub kgl: f64,
    pub diss: f64,
    pub prod_eq: f64,
}

impl Geometry {
    pub fn new(c: MlConstants, flow: &super::flow::Flow, x: f64, dt: f64) -> Self {
        let uc = flow.uc();
        let lambda = flow.lambda();
        let theta0 = flow.theta0();
        let f_te = flow.f_te();
        let mut f = [0.0; NB];
        let mut fs = [0.0; NB];
        let mut eps = [0.0; NB];
        let mut pole_re = [0.0; NB];
        let mut pole_im = [0.0; NB];
        let mut bgain = [0.0; NB];
        let mut nat_gain = [0.0; NB];
        for m in 0..NB {
            f[m] = 2.0 * f_te * 0.5f64.powi(m as i32);
            fs[m] = f[m] / (super::flow::ST_MAX * uc);
            let s0 = f[m] / f_te;
            eps[m] = c.eps0 * s0 / (s0 + c.s_r);
            let h = if m < NTOP { dt / TOP_SUB as f64 } else { dt };
            let r = (-std::f64::consts::PI * f[m] / c.q_band * h).exp();
            let w = 2.0 * std::f64::consts::PI * f[m] * h;
            pole_re[m] = r * w.cos();
            pole_im[m] = r * w.sin();
            bgain[m] = 1.0 - r;
            let g_kh = growth_shape(s0, c.s_neutral);
            nat_gain[m] = bgain[m] * (1.0 + c.a_nw * (c.n_nw * (g_kh - 1.0)).exp());
        }
        // March grid: uniform in ln(theta_base(x)), at most 0.35 per segment (the saturation
        // is exact per segment, so the grid only sets how often the rates are re-evaluated).
        let growth = c.c_spread * lambda;
        let ratio = (theta0 + growth * x) / theta0;
        let n = ((ratio.ln() / 0.35).ceil() as usize).clamp(4, 64);
        let xs: Vec<f64> = (0..=n)
            .map(|j| theta0 * (ratio.powf(j as f64 / n as f64) - 1.0) / growth)
            .collect();
        let dx = xs.windows(2).map(|w| w[1] - w[0]).collect();
        let y = rake_y();
        let mut phi = [[0.0; NP]; NB];
        for m in 0..NB {
            for i in 0..NP {
                let lam = uc / f[m];
                phi[m][i] = (-2.0 * std::f64::consts::PI * y[i].abs() / lam).exp();
            }
        }
        let kt0 = if flow.turbulent_bl {
            c.kt_turb
        } else {
            c.kt_lam
        };
        let diss = c.c_eps * flow.du() / uc;
        let delay_sub = ((x / uc) / (dt / super::actuator::SUBSTEPS as f64)).round() as usize;
        Geometry {
            c,
            uc,
            du: flow.du(),
            lambda,
            theta0,
            f,
            fs,
            eps,
            pole_re,
            pole_im,
            bgain,
            nat_gain,
            dx,
            y,
            phi,
            kwave: std::array::from_fn(|m| 2.0 * std::f64::consts::PI * f[m] / uc),
            kt0,
            delay_sub,
            pair_rot: (c.pairing_phase.cos(), c.pairing_phase.sin()),
            th_scale: c.kappa_th * c.mu / (c.kappa_g * lambda),
            inv_sat: c.mu / (c.kappa_g * lambda),
            a_max2: c.kappa_g * lambda / c.mu * flow.du() * flow.du(),
            gs_w: 1.0 / ((c.s_neutral - 1.0) * (c.s_neutral - 1.0)),
            nut_spread: c.c_nut * flow.du() / uc,
            tune_bw: std::array::from_fn(|m| 0.5 * f[m] / c.q_band),
            per_hz: 1.0 / (super::flow::ST_MAX * uc),
            kgl: c.kappa_g * lambda,
            diss,
            prod_eq: diss * c.kt_eq.sqrt(),
        }
    }

    /// March one characteristic from the trailing edge to the rake. `a` holds the band
    /// amplitudes (re, im; divided by dU) at the trailing edge and is overwritten by those at
    /// the rake; `q_mean` is the jets' slow mean momentum flux, `freq` the bands' instantaneous
    /// frequencies (Hz), `env` the slow environmental modulation; returns (theta, k_t / dU^2)
    /// at the rake.
    #[inline(always)]
    pub fn march(
        &self,
        re: &mut [f64; NB],
        im: &mut [f64; NB],
        kt_in: f64,
        q_mean: f64,
        freq: &[f64; NB],
        env: f64,
    ) -> (f64, f64) {
        let c = &self.c;
        // Subharmonic resonance needs f_s = f_f / 2: a Lorentzian in the detuning, half width
        // half the subharmonic band's bandwidth (so leakage of one frequency into two bands
        // does not pair with itself).
        let mut tune = [0.0; NB];
        for m in 1..NB {
            let d = (freq[m] - 0.5 * freq[m - 1]) / self.tune_bw[m];
            tune[m] = 1.0 / (1.0 + d * d);
        }
        // Growth follows the frequency a band actually carries (a forcing between two band
        // centres, or leaking into a neighbour, grows at its own Strouhal number).
        let fs: [f64; NB] = std::array::from_fn(|m| freq[m] * self.per_hz);
        // Growth scales with the velocity-ratio parameter (Monkewitz & Huerre 1982).
        let (kgl, diss) = (self.kgl, self.diss);
        // Shear production of the fine scales, proportional to the fine-scale energy itself
        // (in the spirit of an eddy viscosity that grows with the turbulence it produces):
        // P = diss sqrt(kt_eq) k, which balances the dissipation diss k^1.5 at kt_eq. Small-scale turbulence therefore grows from a seed (the boundary layer's, the
        // cascade from saturating structures, the jets'): behind a laminar boundary layer the
        // layer stays nearly laminar until its coherent structures break down (the mixing
        // transition), behind a turbulent one it is turbulent at once.
        let prod_t = self.prod_eq * (1.0 + env).max(0.0);
        let mut theta = self.theta0 * (1.0 + c.kappa_q * q_mean);
        let mut kt = kt_in;
        // Pairing couplings per band (index 0 unused: the lowest band has no subharmonic).
        let kp: [f64; NB] = std::array::from_fn(|m| c.kappa_p * tune[m]);
        let (rc, rs) = self.pair_rot;
        // Every pass below runs over the 8 bands with no cross-lane dependence so the compiler
        // vectorises it (divisions two at a time); the sums over bands stay separate serial
        // loops in band order, so every result is bit for bit that of the per-band form.
        for &dx in &self.dx {
            // Distance in local thicknesses: the march's natural step (rates are per theta).
            let tau = dx / theta;
            let amp2: [f64; NB] = std::array::from_fn(|m| re[m] * re[m] + im[m] * im[m]);
            let sq = kt.sqrt();
            // Linear rates of the amplitudes: the instability of the local profile less the
            // eddy-viscosity damping of the fine scales.
            let mut g = [0.0; NB];
            let mut rate = [0.0; NB];
            for m in 0..NB {
                let s = fs[m] * theta;
                g[m] = kgl * growth_shape_w(s, self.gs_w);
                rate[m] = g[m] - c.kappa_nu * sq * s * s;
            }
            let mut prod = 0.0;
            let mut e2 = 0.0;
            for m in 0..NB {
                prod += g[m] * amp2[m];
                e2 += if g[m] < 0.0 { amp2[m] } else { 0.0 };
            }
            // Pairing (Kelly 1967): da_s/a_s = kp e^{i phi} a_f conj(a_s) / a_s, a complex rate
            // bounded by kp |a_f|: its real part grows the subharmonic, its imaginary part turns
            // it towards (or away from) the amplifying phase relation. The fundamental's
            // magnitude pays for the energy the subharmonic gains. Lane m pairs band m (the
            // subharmonic) with band m - 1; lane 0 is computed (against zero) and discarded.
            let mut pr = [0.0; NB];
            let mut drain = [0.0; NB];
            let mut rot = [0.0; NB];
            for m in 0..NB {
                let (fr, fi) = if m > 0 {
                    (re[m - 1], im[m - 1])
                } else {
                    (0.0, 0.0)
                };
                let af2 = if m > 0 { amp2[m - 1] } else { 0.0 };
                let (sr, si) = (re[m], im[m]);
                // a_f conj(a_s)^2 / |a_s|^2
                let (cr2, ci2) = (sr * sr - si * si, -2.0 * sr * si);
                let inv = 1.0 / (amp2[m] + 1e-30);
                let (qr, qi) = ((fr * cr2 - fi * ci2) * inv, (fr * ci2 + fi * cr2) * inv);
                let k = kp[m];
                pr[m] = k * (rc * qr - rs * qi);
                let pi = k * (rc * qi + rs * qr);
                // Only a drain (a subharmonic out of phase decays into the fine scales rather
                // than feeding a fundamental already past its own growth), and exactly what the
                // subharmonic gains: pairing moves energy between scales, it creates none.
                drain[m] = pr[m].max(0.0) * amp2[m] / (af2 + 1e-30);
                rot[m] = if m > 0 { pi * tau } else { 0.0 };
            }
            // Band m gains pr[m] first, then pays drain[m + 1] (the order of the per-pair form).
            for m in 1..NB {
                rate[m] += pr[m];
            }
            for m in 0..NB - 1 {
                rate[m] -= drain[m + 1];
            }
            // Mean-field saturation, exact over the segment for frozen rates: with
            // de_m/dtau = 2 (rate_m - mu E) e_m and E = sum e, e_m = e_m0 exp(2 rate_m tau) / D,
            // D = 1 + mu sum e_n0 (exp(2 rate_n tau) - 1) / rate_n >= 1: unconditionally stable
            // for any segment length and any forcing (energy forced into one band is taken from
            // all the others through the shared D: competition and lock-in).
            let mut k = [0.0; NB];
            let mut k2 = [0.0; NB];
            let mut grow = [0.0; NB];
            for m in 0..NB {
                k[m] = pade_exp(rate[m] * tau);
                k2[m] = k[m] * k[m];
                let r = rate[m];
                // Both branches computed, one selected (the other may be 0/0: discarded).
                let exact = (k2[m] - 1.0) / r;
                grow[m] = if (r * tau).abs() > 1e-9 {
                    exact
                } else {
                    2.0 * tau
                };
            }
            let mut lin = 0.0;
            let mut dsum = 0.0;
            for m in 0..NB {
                lin += amp2[m] * k2[m];
                dsum += amp2[m] * grow[m];
            }
            let d = 1.0 + c.mu * dsum;
            let sat = 1.0 / d.sqrt();
            for m in 0..NB {
                let f = k[m] * sat;
                // Rotation by 2 atan(rot/2) (Cayley form: unit modulus for any angle).
                let h = 0.5 * rot[m];
                let n = 1.0 / (1.0 + h * h);
                let (cr, ci) = ((1.0 - h * h) * n * f, 2.0 * h * n * f);
                let (r0, i0) = (re[m], im[m]);
                re[m] = r0 * cr - i0 * ci;
                im[m] = r0 * ci + i0 * cr;
            }
            // Coherent production thickens the layer; bands past neutral give energy back to
            // the mean flow and stop its spreading (region II), but never make it thinner. The
            // fine scales spread it too (their eddy viscosity), whatever the structures do.
            theta += dx
                * ((c.c_spread * self.lambda + self.th_scale * prod).max(0.0)
                    + self.nut_spread * sq);
            // Fine scales: fed by what saturation removed (the cascade) and by the shear
            // production (suppressed in region II), dissipated as c_eps k^1.5 / theta;
            // semi-implicit in the dissipation so any segment length stays positive and stable.
            let lost = lin * (1.0 - 1.0 / d);
            let sup = (1.0 - c.kappa_sup * e2 * self.inv_sat).max(0.0);
            kt = (kt + c.chi * lost) * (1.0 + tau * prod_t * sup) / (1.0 + tau * diss * sq);
        }
        (theta, kt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The march is stable by construction: any amplitudes (down to silence, up to 10 dU), any
    /// instantaneous frequencies and any constants in the calibration's ranges give finite
    /// results, a layer no thinner than at the trailing edge, non-negative fine-scale energy
    /// and no band amplified beyond what it brought in or its saturation.
    #[test]
    fn march_is_bounded_for_any_input() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let flow = crate::sim::mixing_layer::Flow::ls();
        for trial in 0..400 {
            // Fields are initialised in source order: the same draws as field by field.
            let c = MlConstants {
                c_nut: rng.random_range(0.0..0.2),
                mu: rng.random_range(0.3..6.0),
                kappa_p: rng.random_range(0.01..4.0),
                pairing_phase: rng.random_range(-3.1..3.1),
                kappa_th: rng.random_range(0.01..4.0),
                kappa_nu: rng.random_range(0.001..0.5),
                chi: rng.random_range(0.01..3.0),
                ..MlConstants::default()
            };
            let x = rng.random_range(0.01..1.0);
            let g = Geometry::new(c, &flow, x, 1e-3);
            let scale = [0.0, 1e-6, 0.1, 1.0, 10.0][trial % 5];
            let mut re: [f64; NB] = std::array::from_fn(|_| scale * rng.random_range(-1.0..1.0));
            let mut im: [f64; NB] = std::array::from_fn(|_| scale * rng.random_range(-1.0..1.0));
            let e_in: f64 = (0..NB).map(|m| re[m] * re[m] + im[m] * im[m]).sum();
            let freq: [f64; NB] = std::array::from_fn(|_| rng.random_range(0.0..500.0));
            let kt_in = rng.random_range(0.0..0.1);
            let (theta, kt) = g.march(
                &mut re,
                &mut im,
                kt_in,
                rng.random_range(0.0..1.0),
                &freq,
                0.3,
            );
            let e_out: f64 = (0..NB).map(|m| re[m] * re[m] + im[m] * im[m]).sum();
            assert!(
                theta.is_finite() && theta >= g.theta0,
                "{trial}: theta {theta}"
            );
            assert!(kt.is_finite() && kt >= 0.0, "{trial}: kt {kt}");
            assert!(e_out.is_finite(), "{trial}");
            // The largest possible rate is kappa_g lambda + pairing (bounded by kappa_p |a_f|):
            // saturation caps the shared energy near rate / mu.
            let cap = (c.kappa_g * g.lambda + c.kappa_p * 10.0) / c.mu;
            assert!(
                e_out <= e_in.max(cap) * 1.01 + 1e-12,
                "{trial}: {e_in} -> {e_out} (cap {cap})"
            );
        }
    }

    #[test]
    fn shape_functions() {
        assert_eq!(growth_shape(1.0, 2.5), 1.0);
        assert!(growth_shape(2.5, 2.5).abs() < 1e-12);
        assert!(growth_shape(0.0, 2.5).abs() < 1e-12);
        assert!(growth_shape(4.0, 2.5) < 0.0);
        for k in 0..64 {
            let ang = -3.1 + 0.1 * k as f64;
            let (y, x) = (ang.sin() * 2.5, ang.cos() * 2.5);
            assert!((abs_atan2(y, x) - y.atan2(x).abs()).abs() < 2e-5, "{ang}");
        }
        assert_eq!(abs_atan2(0.0, 0.0), 0.0);
        for x in [-6.0f64, -2.0, -0.3, 0.0, 0.7, 3.0, 10.0] {
            let tol = if x.abs() < 3.0 { 1e-6 } else { 2e-4 };
            assert!((fast_tanh(x) - f64::tanh(x)).abs() < tol, "{x}");
            let e = x / 10.0;
            assert!((pade_exp(e) - e.exp()).abs() < 2e-3 * e.exp(), "{x}");
        }
    }
}
