//! The simulated mixing layer: a fast, seeded, physically scaled surrogate of the paper's wind
//! tunnel (see `docs/plant.md`). [`MixingLayer`] implements [`Plant`]: 21 rake
//! probes (raw streamwise velocity, 0.05 m/s resolution), every third of them as feedback
//! sensors, one on/off actuator (all 96 jets together), aux probes for the plenum.
//!
//! A control period (1 ms) runs the actuator chain in 8 sub-steps, delays the jets' momentum
//! flux by x/Uc, updates the trailing-edge band bank, every 8th period marches the bands to the
//! rake, and writes the probes. Construction precomputes a warm, statistically stationary
//! unforced state; `reset` restores it and re-seeds the noise. Never allocates after `new`.

pub mod actuator;
pub mod flow;
pub mod model;

pub use actuator::{RigConstants, SUBSTEPS};
pub use flow::{Flow, FlowError, MlConfig, PiSetting, X200, X500};
pub use model::{ConstantsError, MlConstants, NB, NP};

use crate::plant::{ActuatorKind, MASS_FLOW_AUX, PLENUM_AUX, Plant, PlantFault};
use actuator::Actuator;
use model::{Geometry, MARCH_EVERY, NTOP, RESOLUTION, TOP_SUB, fast_tanh};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Feedback sensors: every third probe, symmetric about the centre (1, 4, ..., 19).
pub const FEEDBACK: [usize; 7] = [1, 4, 7, 10, 13, 16, 19];
const COST: [usize; NP] = [
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20,
];
/// Aux signals, in `read_aux` order.
pub const AUX_NAMES: [&str; 4] = [PLENUM_AUX, "jet_state", MASS_FLOW_AUX, "jet_velocity_m_s"];
/// Plant time run at construction to reach the warm unforced state (s).
pub const WARM_UP: f64 = 4.0;
/// ChaCha stream of the hot wires' calibration drift (the flow's noise uses stream 0).
const WIRE_STREAM: u64 = 1;
/// Time constant of the slow mean of the jets' momentum flux (steady-blowing effect), s.
const Q_MEAN_TAU: f64 = 0.5;

/// Everything that changes in time (restored by `reset`).
#[derive(Clone, Debug)]
struct State {
    act: Actuator,
    /// Ring of delayed momentum-flux sub-steps.
    ring: Vec<f64>,
    ring_pos: usize,
    q_mean: f64,
    /// Band filters (re, im).
    zr: [f64; NB],
    zi: [f64; NB],
    /// Band filters one control period earlier (for the bands' instantaneous frequencies).
    zpr: [f64; NB],
    zpi: [f64; NB],
    /// Per-tick band output gains (G * eps, complex).
    gr: [f64; NB],
    gi: [f64; NB],
    /// `|gain|^2` of each band (per march; the per-period saturation test reads it).
    g2: [f64; NB],
    /// Mean velocity and turbulence amplitude per probe at the rake (from the last march);
    /// the amplitude is stored times 1/sqrt(2), the scale of the sum of two unit uniforms it
    /// multiplies (once per march instead of every period).
    ubar: [f64; NP],
    turb: [f64; NP],
    /// Transverse shape of each band at the rake: flat across the vorticity layer and the
    /// rolled-up cores, the decay of a wave's irrotational field outside (see `march`).
    shape: [[f64; NP]; NB],
    theta: f64,
    /// Slow mean of theta at the rake (the mean profile about which the layer breathes).
    theta_slow: f64,
    kt: f64,
    /// Slow environmental modulation (Ornstein-Uhlenbeck, relative).
    env: f64,
    tick: usize,
}

impl State {
    /// Copy `o` into `self` without allocating (the derived `clone_from` reallocates).
    fn restore_from(&mut self, o: &State) {
        self.act.restore_from(&o.act);
        self.ring.copy_from_slice(&o.ring);
        self.ring_pos = o.ring_pos;
        self.q_mean = o.q_mean;
        self.zr = o.zr;
        self.zi = o.zi;
        self.zpr = o.zpr;
        self.zpi = o.zpi;
        self.gr = o.gr;
        self.gi = o.gi;
        self.g2 = o.g2;
        self.ubar = o.ubar;
        self.turb = o.turb;
        self.shape = o.shape;
        self.theta = o.theta;
        self.theta_slow = o.theta_slow;
        self.kt = o.kt;
        self.env = o.env;
        self.tick = o.tick;
    }
}

/// The simulated mixing layer.
#[derive(Clone, Debug)]
pub struct MixingLayer {
    cfg: MlConfig,
    geo: Geometry,
    dt: f64,
    q_alpha: f64,
    /// Per-march update factor of the slow mean of theta.
    theta_alpha: f64,
    /// Ornstein-Uhlenbeck update factors of the environmental modulation.
    env_a: f64,
    env_b: f64,
    st: State,
    warm: State,
    rng: ChaCha8Rng,
    /// Each hot wire's gain for this evaluation (drawn at `reset`; 1 while warming up).
    wire_gain: [f64; NP],
    /// The CPU has AVX2: the per-period path runs the copy compiled for it (see
    /// `step_fractions`).
    wide: bool,
}

impl MixingLayer {
    /// A plant for `cfg` with the shipped (calibrated) constants.
    pub fn new(cfg: MlConfig) -> Result<Self, FlowError> {
        Self::with_constants(cfg, MlConstants::default(), RigConstants::default())
    }

    /// A plant with explicit model and rig constants (the calibration uses this).
    pub fn with_constants(
        cfg: MlConfig,
        c: MlConstants,
        rig: RigConstants,
    ) -> Result<Self, FlowError> {
        cfg.validate()?;
        // Beyond 0.25 a near-Gaussian draw (|z| <= 3.46) could make a wire's gain negative.
        if !(c.wire_drift.is_finite() && (0.0..=0.25).contains(&c.wire_drift)) {
            return Err(FlowError::OutOfRange {
                field: "wire_drift",
                value: c.wire_drift,
                allowed: "0 <= wire_drift <= 0.25 (relative rms of a hot wire's gain)",
            });
        }
        let dt = 1e-3;
        let geo = Geometry::new(c, &cfg.flow, cfg.x, dt);
        let act = Actuator::new(rig, cfg.pi, cfg.p_set, dt);
        let st = State {
            act,
            ring: vec![0.0; geo.delay_sub + SUBSTEPS],
            ring_pos: 0,
            q_mean: 0.0,
            zr: [0.0; NB],
            zi: [0.0; NB],
            zpr: [0.0; NB],
            zpi: [0.0; NB],
            gr: [0.0; NB],
            gi: [0.0; NB],
            g2: [0.0; NB],
            ubar: [0.0; NP],
            turb: [0.0; NP],
            shape: geo.phi,
            theta: geo.theta0,
            theta_slow: geo.theta0,
            kt: geo.kt0,
            env: 0.0,
            tick: 0,
        };
        let mut ml = MixingLayer {
            cfg,
            geo,
            dt,
            q_alpha: 1.0 - (-dt / Q_MEAN_TAU).exp(),
            theta_alpha: 1.0 - (-dt * MARCH_EVERY as f64 / Q_MEAN_TAU).exp(),
            env_a: (-dt / c.env_tau.max(dt)).exp(),
            // Stationary rms env_sigma for a unit-variance input (the sum of two uniforms /sqrt2).
            env_b: c.env_sigma
                * (1.0 - (-2.0 * dt / c.env_tau.max(dt)).exp()).sqrt()
                * std::f64::consts::FRAC_1_SQRT_2,
            warm: st.clone(),
            st,
            rng: ChaCha8Rng::seed_from_u64(0x005e_ed0f_7a11),
            wire_gain: [1.0; NP],
            wide: wide_available(),
        };
        let mut s = [0.0; NP];
        let off = [0.0; SUBSTEPS];
        for _ in 0..(WARM_UP / dt) as usize {
            ml.step_fractions(&off, &mut s);
        }
        ml.st.tick = 0;
        // The flow is warm and unforced; the plenum is as after long operation at 50 % duty.
        ml.st.act.precondition(0.5);
        ml.warm = ml.st.clone();
        Ok(ml)
    }

    pub fn config(&self) -> &MlConfig {
        &self.cfg
    }
    pub fn constants(&self) -> &MlConstants {
        &self.geo.c
    }
    /// Band centre frequencies (Hz).
    pub fn band_frequencies(&self) -> [f64; NB] {
        self.geo.f
    }
    /// Probe positions across the layer (m).
    pub fn probe_y(&self) -> [f64; NP] {
        self.geo.y
    }
    /// Momentum thickness at the rake after the last march (m).
    pub fn theta_at_rake(&self) -> f64 {
        self.st.theta
    }
    /// Base momentum thickness `theta_0 + c lambda x` at the rake (without forced thickening).
    pub fn theta_base(&self) -> f64 {
        self.geo.c.theta_base(&self.cfg.flow, self.cfg.x)
    }
    /// Fine-scale turbulence k / dU^2 at the rake after the last march.
    pub fn kt_at_rake(&self) -> f64 {
        self.st.kt
    }
    /// Present band amplitudes at the rake |a_m| (m/s, centre-line).
    pub fn band_amplitudes(&self) -> [f64; NB] {
        let st = &self.st;
        std::array::from_fn(|m| {
            let (gr, gi, zr, zi) = (st.gr[m], st.gi[m], st.zr[m], st.zi[m]);
            let a2 = (gr * zr - gi * zi).powi(2) + (gr * zi + gi * zr).powi(2);
            a2.min(self.geo.a_max2).sqrt()
        })
    }
    /// Plenum pressure (Pa).
    pub fn plenum_pressure(&self) -> f64 {
        self.st.act.pressure()
    }
    /// Jets' mass flow over the last period (kg/s).
    pub fn mass_flow(&self) -> f64 {
        self.st.act.mdot
    }
    /// `C_mu = mdot / (rho theta l_z U1)` of a mean mass flow (kg/s), as docs/plant.md §1 defines it.
    pub fn c_mu_of(&self, mdot_mean: f64) -> f64 {
        let r = self.st.act.rig();
        mdot_mean / (r.rho * self.cfg.flow.theta_bl * r.span * self.cfg.flow.u1)
    }

    /// Advance one control period with an on-fraction per valve sub-step (`frac[k]` in [0, 1];
    /// NaN -> off): the exact form open-loop square waves use; `step` holds one command.
    ///
    /// The period runs in one of two compilations of the same code: the baseline (SSE2) one, or
    /// one for AVX2 (4-wide vectors, 3-operand instructions) when the CPU has it. Both are
    /// bit for bit identical: only correctly rounded IEEE operations in the same order, no
    /// fused multiply-add (Rust never contracts); a unit test compares the two.
    pub fn step_fractions(&mut self, frac: &[f64; SUBSTEPS], sensors: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if self.wide {
            // SAFETY: `wide` is set only when the running CPU reports AVX2.
            unsafe { self.step_fractions_avx2(frac, sensors) };
            return;
        }
        self.step_fractions_body(frac, sensors);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn step_fractions_avx2(&mut self, frac: &[f64; SUBSTEPS], sensors: &mut [f64]) {
        self.step_fractions_body(frac, sensors);
    }

    /// One period (inlined into both compilations, as is everything it calls on the per-period
    /// path).
    #[inline(always)]
    fn step_fractions_body(&mut self, frac: &[f64; SUBSTEPS], sensors: &mut [f64]) {
        let mut q = [0.0; SUBSTEPS];
        self.st.act.step(frac, &mut q);
        // Exact delay x/Uc (in sub-steps) of the jets' momentum flux.
        let st = &mut self.st;
        let mut qd = [0.0; SUBSTEPS];
        delay_line(
            &mut st.ring,
            &mut st.ring_pos,
            self.geo.delay_sub,
            &q,
            &mut qd,
        );
        let qm: f64 = qd.iter().sum::<f64>() / SUBSTEPS as f64;
        st.q_mean += self.q_alpha * (qm - st.q_mean);
        // Natural disturbances: one near-Gaussian draw (sum of four 16-bit uniforms), their
        // level modulated by the tunnel's slow unsteadiness (free-stream turbulence); each band
        // takes it through its own gain (`nat_gain`: the near wake's selectivity).
        let r0 = self.rng.next_u64();
        let nat = self.geo.c.eta * (1.0 + st.env).max(0.0) * unit_sum4(r0);
        // Trailing-edge band bank, fed with the fluctuating part of the momentum flux and the
        // natural disturbances. The march (every MARCH_EVERY periods) reads the bands one period
        // back: kept only on the periods it runs.
        let marching = st.tick.is_multiple_of(MARCH_EVERY);
        if marching {
            st.zpr = st.zr;
            st.zpi = st.zi;
        }
        let g = &self.geo;
        // The two top bands at 4 sub-steps a period, side by side (two independent chains).
        let per = SUBSTEPS / TOP_SUB;
        let qj: [f64; TOP_SUB] =
            std::array::from_fn(|j| (qd[per * j] + qd[per * j + 1]) * 0.5 - st.q_mean);
        for m in 0..NTOP {
            let (pr, pi, b) = (g.pole_re[m], g.pole_im[m], g.bgain[m]);
            let bn = g.nat_gain[m] * nat;
            let (mut zr, mut zi) = (st.zr[m], st.zi[m]);
            for &q in &qj {
                let t = pr * zr - pi * zi + (b * q + bn);
                zi = pr * zi + pi * zr;
                zr = t;
            }
            st.zr[m] = zr;
            st.zi[m] = zi;
        }
        // The others, one step a period: elementwise over the bands (vectorises).
        let qc = qm - st.q_mean;
        for m in NTOP..NB {
            let (pr, pi) = (g.pole_re[m], g.pole_im[m]);
            let (zr, zi) = (st.zr[m], st.zi[m]);
            st.zr[m] = pr * zr - pi * zi + (g.bgain[m] * qc + g.nat_gain[m] * nat);
            st.zi[m] = pr * zi + pi * zr;
        }
        if marching {
            self.march();
        }
        self.st.tick += 1;
        self.write_probes(sensors);
    }

    /// March the present trailing-edge state to the rake; refresh gains and probe profiles.
    // Index loops over several parallel fixed-size arrays read better than zipped iterators.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn march(&mut self) {
        let g = &self.geo;
        let st = &mut self.st;
        let mut re = [0.0; NB];
        let mut im = [0.0; NB];
        let mut e0 = 0.0;
        for m in 0..NB {
            re[m] = g.eps[m] * st.zr[m];
            im[m] = g.eps[m] * st.zi[m];
            e0 += re[m] * re[m] + im[m] * im[m];
        }
        let (r0, i0) = (re, im);
        // Instantaneous frequency of each band's carrier (phase advance over one period, Hz).
        let mut freq = [0.0; NB];
        for m in 0..NB {
            let (a, b) = (
                st.zr[m] * st.zpr[m] + st.zi[m] * st.zpi[m],
                st.zi[m] * st.zpr[m] - st.zr[m] * st.zpi[m],
            );
            freq[m] = model::abs_atan2(b, a) / (2.0 * std::f64::consts::PI * self.dt);
        }
        let kt_in = g.kt0 + g.c.kappa_b * st.q_mean;
        let (theta, kt) = g.march(&mut re, &mut im, kt_in, st.q_mean, &freq, st.env);
        // Complex gain a_rake / a_te (regularised for a band that is momentarily silent).
        let floor = 1e-6 * e0 / NB as f64 + 1e-30;
        for m in 0..NB {
            let d = r0[m] * r0[m] + i0[m] * i0[m] + floor;
            let gr = (re[m] * r0[m] + im[m] * i0[m]) / d;
            let gi = (im[m] * r0[m] - re[m] * i0[m]) / d;
            st.gr[m] = gr * g.eps[m] * g.du;
            st.gi[m] = gi * g.eps[m] * g.du;
            st.g2[m] = st.gr[m] * st.gr[m] + st.gi[m] * st.gi[m];
        }
        st.theta = theta;
        // The mean profile breathes about its slow mean with the layer's excursions (the
        // passage of large structures): drawn with the slow mean plus `breathe` times the
        // excursion (kept positive).
        st.theta_slow += self.theta_alpha * (theta - st.theta_slow);
        let theta_probe = (st.theta_slow + g.c.breathe * (theta - st.theta_slow)).max(0.2 * theta);
        st.kt = kt;
        let ub = 0.5 * (self.cfg.flow.u1 + self.cfg.flow.u2);
        let amp = g.du * g.c.c_u * kt.sqrt();
        let inv = 0.5 / theta_probe;
        let h_t = g.c.turb_flat * theta_probe;
        for i in 0..NP {
            let t = fast_tanh(g.y[i] * inv);
            st.ubar[i] = ub + 0.5 * g.du * t;
            // Fine scales fill the turbulent core (half height h_t) and fall off beyond it like
            // the mean shear, sech^2 = 1 - tanh^2 (h_t = 0: the mean shear's own profile).
            let tt = if h_t > 0.0 {
                fast_tanh((g.y[i].abs() - h_t).max(0.0) * inv)
            } else {
                t
            };
            st.turb[i] = amp * (1.0 - tt * tt) * std::f64::consts::FRAC_1_SQRT_2;
        }
        // Transverse shapes: a band's u' is flat across the vorticity layer (half height
        // c_in theta) and, once it has rolled up (saturation degree r), across its vortex cores
        // (r core lambda); outside, it decays like the irrotational field of a wave of its
        // wavelength, exp(-2 pi |y| / lambda). phi holds that decay from y = 0, so the flat part
        // of half height y_c is phi exp(2 pi y_c / lambda), capped at 1.
        let inv_sat = g.inv_sat;
        let core_phase = std::f64::consts::TAU * g.c.core;
        for m in 0..NB {
            let r = ((re[m] * re[m] + im[m] * im[m]) * inv_sat).min(1.0);
            let lift = (g.kwave[m] * g.c.c_in * theta + r * core_phase).exp();
            for i in 0..NP {
                st.shape[m][i] = (g.phi[m][i] * lift).min(1.0);
            }
        }
    }

    #[inline(always)]
    fn write_probes(&mut self, sensors: &mut [f64]) {
        let st = &self.st;
        // Band signals at the rake: the real part of gain x trailing-edge carrier, the gain
        // from the last march. The gain is a ratio of a saturated rake amplitude to a
        // trailing-edge one: a carrier that jumps between two marches (a switching transient)
        // must not carry the rake band past its saturation amplitude.
        let amax2 = self.geo.a_max2;
        let mut ar = [0.0; NB];
        let mut m2 = [0.0; NB];
        for m in 0..NB {
            let (gr, gi, zr, zi) = (st.gr[m], st.gi[m], st.zr[m], st.zi[m]);
            ar[m] = gr * zr - gi * zi;
            m2[m] = st.g2[m] * (zr * zr + zi * zi);
        }
        // Rare (well under 1 % of the bands): test all bands at once, so the common period
        // pays neither the square roots nor the divisions.
        if m2.iter().fold(false, |any, &e| any | (e > amax2)) {
            for m in 0..NB {
                if m2[m] > amax2 {
                    ar[m] *= (amax2 / m2[m]).sqrt();
                }
            }
        }
        // 22 uniforms (unit variance) from 6 draws: neighbours share one, so the turbulence is
        // spatially correlated; the differences give uncorrelated measurement noise.
        let mut bits = [0u64; 24];
        for k in 0..6 {
            let r = self.rng.next_u64();
            for j in 0..4 {
                bits[4 * k + j] = (r >> (16 * j)) & 0xffff;
            }
        }
        let mut w = [0.0; 24];
        for (x, &b) in w.iter_mut().zip(&bits) {
            *x = u16_to_f64(b) * (3.4641016151377544 / 65536.0) - 1.7320508075688772;
        }
        let sm = self.geo.c.sigma_meas * std::f64::consts::FRAC_1_SQRT_2;
        // The two spare uniforms drive the slow environmental modulation.
        let env = self.st.env;
        self.st.env = env * self.env_a + self.env_b * (w[22] + w[23]);
        let st = &self.st;
        // Elementwise passes over the 21 probes (vectorisable): mean, bands, turbulence, noise.
        let mut u = st.ubar;
        for (a, phi) in ar.iter().zip(&st.shape) {
            for i in 0..NP {
                u[i] += a * phi[i];
            }
        }
        let out = &mut sensors[..NP];
        for i in 0..NP {
            let t = st.turb[i];
            let v = u[i] + t * (w[i] + w[i + 1]) + sm * (w[i] - w[i + 1]);
            // A hot wire reads the speed, not its sign: reversed flow (a strong structure
            // at the low-speed edge) reads positive; through its drifted calibration.
            out[i] = quantise(v.abs() * self.wire_gain[i]);
        }
    }
}

/// Whether the AVX2 compilation of the per-period path can run here.
fn wide_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Write the period's `SUBSTEPS` values `q` into the ring at `pos` and read the values written
/// `delay` sub-steps before each into `qd`; advances `pos`. The ring holds `delay + SUBSTEPS`
/// values, so writing the whole period before reading is the same as interleaving write and
/// read per sub-step (a read never meets a slot written later in the same period). Two block
/// copies unless the period straddles the ring's end.
#[inline(always)]
fn delay_line(
    ring: &mut [f64],
    pos: &mut usize,
    delay: usize,
    q: &[f64; SUBSTEPS],
    qd: &mut [f64; SUBSTEPS],
) {
    let n = ring.len();
    debug_assert!(n >= delay + SUBSTEPS);
    let w = *pos;
    if let Some(dst) = ring.get_mut(w..w + SUBSTEPS) {
        dst.copy_from_slice(q);
    } else {
        for (k, &v) in q.iter().enumerate() {
            ring[(w + k) % n] = v;
        }
    }
    let r = if w >= delay { w - delay } else { w + n - delay };
    if let Some(src) = ring.get(r..r + SUBSTEPS) {
        qd.copy_from_slice(src);
    } else {
        for (k, d) in qd.iter_mut().enumerate() {
            *d = ring[(r + k) % n];
        }
    }
    *pos = if w + SUBSTEPS >= n {
        w + SUBSTEPS - n
    } else {
        w + SUBSTEPS
    };
}

/// Round to the hot-wire resolution (round-half-even via the 2^52 trick: no libm call).
#[inline(always)]
fn quantise(u: f64) -> f64 {
    const BIG: f64 = 6755399441055744.0;
    ((u * (1.0 / RESOLUTION) + BIG) - BIG) * RESOLUTION
}

/// The low 16 bits of `r` as f64, exactly `(r & 0xffff) as f64`: the integer in the mantissa of
/// 2^52, less 2^52 (exact), which vectorises where AVX2 has no 64-bit integer conversion.
#[inline(always)]
fn u16_to_f64(r: u64) -> f64 {
    const TWO52: f64 = 4503599627370496.0;
    f64::from_bits(TWO52.to_bits() | (r & 0xffff)) - TWO52
}

/// Sum of the four 16-bit uniforms of `r`, centred and scaled to unit variance.
#[inline(always)]
fn unit_sum4(r: u64) -> f64 {
    let s = (r & 0xffff) + ((r >> 16) & 0xffff) + ((r >> 32) & 0xffff) + (r >> 48);
    (s as f64 / 65536.0 - 2.0) * 1.7320508075688772
}

impl Plant for MixingLayer {
    fn dt(&self) -> f64 {
        self.dt
    }
    fn n_actuators(&self) -> usize {
        1
    }
    fn actuator_kind(&self) -> ActuatorKind {
        ActuatorKind::OnOff
    }
    fn n_sensors(&self) -> usize {
        NP
    }
    fn feedback_sensors(&self) -> &[usize] {
        &FEEDBACK
    }
    fn cost_probes(&self) -> &[usize] {
        &COST
    }
    fn aux_names(&self) -> &[&'static str] {
        &AUX_NAMES
    }
    fn read_aux(&self, out: &mut [f64]) {
        let a = &self.st.act;
        let v = [a.pressure() / 100.0, a.v, a.mdot, a.jet_velocity()];
        for (o, x) in out.iter_mut().zip(v) {
            *o = x;
        }
    }
    /// Restore the warm unforced state and seed the noise; writes the first probe values
    /// (one unforced period). Allocation-free.
    fn reset(&mut self, seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.st.restore_from(&self.warm);
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        // The wires' drift from a stream of its own: the flow's noise for a seed does not
        // depend on it.
        let mut wires = ChaCha8Rng::seed_from_u64(seed);
        wires.set_stream(WIRE_STREAM);
        let drift = self.geo.c.wire_drift;
        for g in self.wire_gain.iter_mut() {
            *g = 1.0 + drift * unit_sum4(wires.next_u64());
        }
        self.write_probes(sensors);
        Ok(())
    }
    /// `actuation[0]` is the jets' command for the whole period: > 0 on (values in (0, 1)
    /// are an on-fraction), NaN or <= 0 off.
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let c = actuation.first().copied().unwrap_or(0.0);
        let c = if c > 0.0 { c.min(1.0) } else { 0.0 };
        self.step_fractions(&[c; SUBSTEPS], sensors);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fine scales' profile with a turbulent core: the same as the mean shear's at the
    /// centre, flat across the core, never below the mean shear's profile, and falling beyond
    /// the core; the flow itself (the march) is the same with and without it.
    #[test]
    fn the_turbulent_core_is_flat_then_falls() {
        let mk = |flat: f64| {
            let c = MlConstants {
                turb_flat: flat,
                ..MlConstants::default()
            };
            MixingLayer::with_constants(MlConfig::ls200(), c, RigConstants::default())
                .expect("valid config")
        };
        let (shear, core) = (mk(0.0), mk(3.0));
        assert_eq!(shear.st.theta.to_bits(), core.st.theta.to_bits());
        let (a, b) = (&shear.st.turb, &core.st.turb);
        let c = NP / 2;
        assert!(b[c] > 0.0);
        assert_eq!(a[c].to_bits(), b[c].to_bits());
        // The core's half height, 3 theta, spans the probes at +-9.2 mm (theta ~ 9 mm at 200 mm).
        let h = 3.0 * core.st.theta;
        let inside: Vec<usize> = (0..NP).filter(|&i| core.geo.y[i].abs() < h).collect();
        assert!(inside.len() >= 3, "{inside:?}");
        for &i in &inside {
            assert!(
                (b[i] - b[c]).abs() < 1e-3 * b[c],
                "probe {i}: {} vs {}",
                b[i],
                b[c]
            );
        }
        for i in 0..NP {
            assert!(b[i] >= a[i], "probe {i}");
            if i != c {
                assert!(a[i] < a[c], "the mean shear's profile peaks at the centre");
            }
        }
        // Beyond the core it falls towards the edges on both sides.
        let (first, last) = (inside[0], inside[inside.len() - 1]);
        for i in last + 1..NP - 1 {
            assert!(b[i + 1] < b[i], "probe {i}");
        }
        for i in 1..first {
            assert!(b[i - 1] < b[i], "probe {i}");
        }
        assert!(b[0] < 0.1 * b[c] && b[NP - 1] < 0.1 * b[c]);
    }

    /// The hot wires' calibration drift changes what the wires read, by a gain per wire and
    /// seed with the configured rms, and nothing of the flow: the march and the bands of a seed
    /// are the same bits with and without it.
    #[test]
    fn wire_drift_changes_the_readings_not_the_flow() {
        let drift = 0.02;
        let mk = |d: f64| {
            let c = MlConstants {
                wire_drift: d,
                ..MlConstants::default()
            };
            MixingLayer::with_constants(MlConfig::ls200(), c, RigConstants::default())
                .expect("valid config")
        };
        let (mut a, mut b) = (mk(0.0), mk(drift));
        let mut all = Vec::new();
        for seed in 0..40 {
            let (mut sa, mut sb) = ([0.0; NP], [0.0; NP]);
            a.reset(seed, &mut sa).expect("reset");
            b.reset(seed, &mut sb).expect("reset");
            assert_eq!(a.wire_gain, [1.0; NP]);
            let (mut ma, mut mb) = ([0.0; NP], [0.0; NP]);
            for t in 0..2000 {
                let c = [(t / 20 % 2) as f64];
                a.step(&c, &mut sa).expect("step");
                b.step(&c, &mut sb).expect("step");
                assert_eq!(a.theta_at_rake().to_bits(), b.theta_at_rake().to_bits());
                assert_eq!(a.kt_at_rake().to_bits(), b.kt_at_rake().to_bits());
                assert_eq!(a.band_amplitudes(), b.band_amplitudes());
                for i in 0..NP {
                    ma[i] += sa[i];
                    mb[i] += sb[i];
                }
            }
            // The mean reading of each wire is its true mean times its gain (up to the
            // quantisation, which averages out over 2000 readings).
            for i in 0..NP {
                let g = mb[i] / ma[i];
                assert!(
                    (g - b.wire_gain[i]).abs() < 2e-3,
                    "seed {seed} wire {i}: {g}"
                );
            }
            all.extend(b.wire_gain.iter().map(|g| g - 1.0));
        }
        let rms = (all.iter().map(|d| d * d).sum::<f64>() / all.len() as f64).sqrt();
        assert!(
            (rms / drift - 1.0).abs() < 0.1,
            "gain rms {rms} for drift {drift}"
        );
        // Another seed, other gains; the same seed, the same.
        let g3 = {
            b.reset(3, &mut [0.0; NP]).expect("reset");
            b.wire_gain
        };
        b.reset(4, &mut [0.0; NP]).expect("reset");
        assert_ne!(g3, b.wire_gain);
        b.reset(3, &mut [0.0; NP]).expect("reset");
        assert_eq!(g3, b.wire_gain);
        for bad in [0.3, -0.01, f64::NAN] {
            let c = MlConstants {
                wire_drift: bad,
                ..MlConstants::default()
            };
            let e = MixingLayer::with_constants(MlConfig::ls200(), c, RigConstants::default())
                .expect_err("out of range");
            assert!(e.to_string().contains("wire_drift"), "{e}");
        }
    }

    /// The AVX2 compilation of the per-period path gives the baseline's bits exactly (on a CPU
    /// without AVX2 both plants run the baseline).
    #[test]
    fn wide_and_baseline_paths_are_bit_identical() {
        let cfgs = [MlConfig::ls200(), MlConfig::new(Flow::hs(), X500)];
        for cfg in cfgs {
            let mut a = MixingLayer::new(cfg).expect("valid config");
            let mut b = a.clone();
            a.wide = false;
            b.wide = wide_available();
            let (mut sa, mut sb) = ([0.0; NP], [0.0; NP]);
            a.reset(3, &mut sa).expect("reset");
            b.reset(3, &mut sb).expect("reset");
            let (mut xa, mut xb) = ([0.0; 4], [0.0; 4]);
            for t in 0..2000 {
                let c = [1.0, 0.0, f64::NAN, 0.4][(t / 9) % 4];
                a.step(&[c], &mut sa).expect("step");
                b.step(&[c], &mut sb).expect("step");
                a.read_aux(&mut xa);
                b.read_aux(&mut xb);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&sa), bits(&sb), "sensors at {t}");
                assert_eq!(bits(&xa), bits(&xb), "aux at {t}");
                assert_eq!(a.theta_at_rake().to_bits(), b.theta_at_rake().to_bits());
                assert_eq!(a.kt_at_rake().to_bits(), b.kt_at_rake().to_bits());
            }
        }
    }
}
