//! The actuator chain: 96 on/off micro-jets fed from one plenum whose pressure a PI controller
//! holds through an electric valve and long tubing.
//!
//! ```text
//! valves     dv/dt = (c - v) / tau_{open|close}       (exact per sub-step, c = commanded on-fraction)
//! jets       U_j = U_j,nom sqrt(P / P_nom),  mdot = rho A_jets v U_j
//! plenum     C dP/dt = mdot_in(t - tau_tube) - mdot       (C = V / (R T), isothermal)
//! supply     mdot_in = mdot_max s,  s in [0, 1] the electric-valve opening
//! PI @100 Hz s = clamp(Kp e + Ki int e),  e = P_set - P     (anti-windup by clamping)
//! forcing    q = v P / P_nom     (jet momentum flux relative to nominal, what the flow feels)
//! ```
//!
//! Allocation happens only in `new` (the tubing delay line); `step` is allocation-free.

use super::flow::PiSetting;

/// Valve sub-steps per 1 ms control period.
pub const SUBSTEPS: usize = 8;

/// Physical constants of the rig (not calibrated against the map; chosen from the facts).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RigConstants {
    /// Air density (kg/m^3).
    pub rho: f64,
    /// Number of jets and nozzle diameter (m).
    pub n_jets: f64,
    pub d_jet: f64,
    /// Span l_z (m) over which the jets act (for C_mu).
    pub span: f64,
    /// Jet velocity at the nominal 15 mbar (m/s): the paper's ~3 m/s.
    pub uj_nom: f64,
    /// Solenoid valve opening / closing time constants (s).
    pub tau_open: f64,
    pub tau_close: f64,
    /// Plenum capacity V/(R T) (kg/Pa).
    pub capacity: f64,
    /// Mass flow of the fully open supply valve (kg/s).
    pub mdot_max: f64,
    /// Tubing transport delay between the electric valve and the plenum (s).
    pub tau_tube: f64,
    /// Nominal PI gains (1/Pa, 1/(Pa s)); the high-gain setting multiplies both by 10.
    pub kp: f64,
    pub ki: f64,
}

impl Default for RigConstants {
    fn default() -> Self {
        RigConstants {
            rho: 1.2,
            n_jets: 96.0,
            d_jet: 1.5e-3,
            span: 0.3,
            uj_nom: 3.0,
            tau_open: 1.2e-3,
            tau_close: 0.7e-3,
            capacity: 1.0e-7,
            mdot_max: 2.0e-3,
            tau_tube: 0.3,
            kp: 2.5e-5,
            ki: 2.5e-5,
        }
    }
}

impl RigConstants {
    /// Total nozzle area (m^2).
    pub fn jet_area(&self) -> f64 {
        self.n_jets * std::f64::consts::FRAC_PI_4 * self.d_jet * self.d_jet
    }
}

/// Dynamic state of the actuator chain.
#[derive(Clone, Debug)]
pub struct Actuator {
    rig: RigConstants,
    p_nom: f64,
    p_set: f64,
    kp: f64,
    ki: f64,
    dt: f64,
    // Valve relaxation factors per sub-step and the matching mean-over-sub-step factors.
    a_open: f64,
    m_open: f64,
    a_close: f64,
    m_close: f64,
    /// `rho A_jets`: the mass flow per unit opening and jet velocity.
    rho_area: f64,
    /// Powers a^0..a^SUBSTEPS of the relaxation factors (closed-form sub-steps).
    pow_open: [f64; SUBSTEPS + 1],
    pow_close: [f64; SUBSTEPS + 1],
    /// Valve opening in [0, 1].
    pub v: f64,
    /// Plenum pressure (Pa); private and set only through `set_p`, which keeps `pr` and `uj`
    /// with it (read it with `pressure`).
    p: f64,
    /// `max(P, 0) / P_nom` and the jet velocity of the present pressure: computed once when `p`
    /// changes, read by the next period and by every `read_aux` of the loop.
    pr: f64,
    uj: f64,
    integ: f64,
    supply: f64,
    tube: Vec<f64>,
    tube_pos: usize,
    tick: usize,
    /// Jets' mass flow over the last control period (kg/s).
    pub mdot: f64,
    /// Mean valve opening over the last control period.
    pub v_mean: f64,
}

impl Actuator {
    pub fn new(rig: RigConstants, pi: PiSetting, p_set: f64, dt: f64) -> Self {
        let h = dt / SUBSTEPS as f64;
        let relax = |tau: f64| {
            let a = (-h / tau).exp();
            // Mean over the sub-step of v(t) = c + (v0 - c) e^{-t/tau}: c + (v0 - c) m.
            (a, tau / h * (1.0 - a))
        };
        let (a_open, m_open) = relax(rig.tau_open);
        let (a_close, m_close) = relax(rig.tau_close);
        let gain = match pi {
            PiSetting::Nominal => 1.0,
            PiSetting::HighGain => 10.0,
        };
        let n_tube = ((rig.tau_tube / dt).round() as usize).max(1);
        let mut a = Actuator {
            rig,
            p_nom: 1500.0,
            p_set,
            kp: rig.kp * gain,
            ki: rig.ki * gain,
            dt,
            a_open,
            m_open,
            a_close,
            m_close,
            rho_area: rig.rho * rig.jet_area(),
            pow_open: std::array::from_fn(|k| a_open.powi(k as i32)),
            pow_close: std::array::from_fn(|k| a_close.powi(k as i32)),
            v: 0.0,
            p: p_set,
            pr: 0.0,
            uj: 0.0,
            integ: 0.0,
            supply: 0.0,
            tube: vec![0.0; n_tube],
            tube_pos: 0,
            tick: 0,
            mdot: 0.0,
            v_mean: 0.0,
        };
        a.set_p(p_set);
        a
    }
    pub fn rig(&self) -> &RigConstants {
        &self.rig
    }
    /// Copy `o`'s state into `self` without allocating (same construction parameters).
    pub fn restore_from(&mut self, o: &Actuator) {
        let mut tube = std::mem::take(&mut self.tube);
        tube.clone_from(&o.tube);
        // Every other field is plain data.
        *self = Actuator { tube, ..*o };
    }
    /// Bring the chain to the steady state of long operation at a mean valve opening `v_mean`
    /// (pressure at the set point, PI integrator and tubing carrying the balancing inflow), as
    /// in a campaign where evaluations follow each other. The valves themselves end closed.
    pub fn precondition(&mut self, v_mean: f64) {
        let uj = self.jet_velocity_at(self.p_set / self.p_nom);
        let m = self.rig.rho * self.rig.jet_area() * v_mean * uj;
        let s = (m / self.rig.mdot_max).clamp(0.0, 1.0);
        self.set_p(self.p_set);
        self.integ = s;
        self.supply = s;
        self.tube
            .iter_mut()
            .for_each(|v| *v = s * self.rig.mdot_max);
        self.v = 0.0;
    }
    /// Plenum pressure (Pa).
    pub fn pressure(&self) -> f64 {
        self.p
    }
    /// Jet exit velocity at the present plenum pressure (m/s).
    #[inline(always)]
    pub fn jet_velocity(&self) -> f64 {
        self.uj
    }
    /// Set the plenum pressure and what follows from it.
    #[inline(always)]
    fn set_p(&mut self, p: f64) {
        self.p = p;
        self.pr = p.max(0.0) / self.p_nom;
        self.uj = self.jet_velocity_at(self.pr);
    }
    /// Jet exit velocity (m/s) at the pressure ratio `pr = P / P_nom` (>= 0).
    #[inline(always)]
    fn jet_velocity_at(&self, pr: f64) -> f64 {
        self.rig.uj_nom * pr.sqrt()
    }
    /// Advance one control period. `frac[k]` is the commanded on-fraction of sub-step `k`
    /// (0 or 1 for an on/off command; exact fractions for open-loop square waves). Writes the
    /// jets' momentum flux relative to nominal for each sub-step into `q`.
    #[inline(always)]
    pub fn step(&mut self, frac: &[f64; SUBSTEPS], q: &mut [f64; SUBSTEPS]) {
        let pr = self.pr;
        let mut vsum = 0.0;
        let c0 = frac[0];
        if frac.iter().all(|&c| c == c0) && (self.v - c0).abs() < 1e-6 {
            // Settled valve under a constant command (most periods of an on/off law; reached
            // ~14 ms after a switch): snaps the last 1e-6 of the opening, skips the serial
            // sub-step chain.
            self.v = c0;
            q.iter_mut().for_each(|qk| *qk = c0 * pr);
            vsum = c0 * SUBSTEPS as f64;
        } else if frac.iter().all(|&c| c == c0) && (0.0..=1.0).contains(&c0) {
            // One command for the whole period: the valve relaxes monotonically towards it, so
            // the sub-steps have a closed form (independent, vectorisable) instead of a chain.
            let (pw, m) = if c0 > self.v {
                (&self.pow_open, self.m_open)
            } else {
                (&self.pow_close, self.m_close)
            };
            let d = self.v - c0;
            for k in 0..SUBSTEPS {
                let vm = c0 + d * pw[k] * m;
                vsum += vm;
                q[k] = vm * pr;
            }
            self.v = c0 + d * pw[SUBSTEPS];
        } else {
            self.substeps(frac, pr, q, &mut vsum);
        }
        self.finish_period(vsum, pr);
    }

    #[inline(always)]
    fn substeps(
        &mut self,
        frac: &[f64; SUBSTEPS],
        pr: f64,
        q: &mut [f64; SUBSTEPS],
        vsum: &mut f64,
    ) {
        for (qk, &c) in q.iter_mut().zip(frac) {
            // NaN or out-of-range commands: NaN -> off, clamp to [0, 1].
            let c = if c > 0.0 { c.min(1.0) } else { 0.0 };
            let (a, m) = if c > self.v {
                (self.a_open, self.m_open)
            } else {
                (self.a_close, self.m_close)
            };
            let vm = c + (self.v - c) * m;
            self.v = c + (self.v - c) * a;
            *vsum += vm;
            *qk = vm * pr;
        }
    }

    /// `pr = max(P, 0) / P_nom` of the period (P is unchanged since `step` read it).
    #[inline(always)]
    fn finish_period(&mut self, vsum: f64, pr: f64) {
        debug_assert_eq!(pr.to_bits(), self.pr.to_bits());
        self.v_mean = vsum / SUBSTEPS as f64;
        self.mdot = self.rho_area * self.v_mean * self.uj;
        // Plenum: inflow that entered the tubing tau_tube ago.
        let m_in = self.tube[self.tube_pos];
        self.tube[self.tube_pos] = self.supply * self.rig.mdot_max;
        self.tube_pos += 1;
        if self.tube_pos == self.tube.len() {
            self.tube_pos = 0;
        }
        let p = self.p + self.dt * (m_in - self.mdot) / self.rig.capacity;
        self.set_p(if p < 0.0 { 0.0 } else { p });
        // PI at 100 Hz (every 10 ms of plant time).
        self.tick += 1;
        if self.tick.is_multiple_of(10) {
            let e = self.p_set - self.p;
            let h = 10.0 * self.dt;
            let integ = self.integ + self.ki * e * h;
            let u = self.kp * e + integ;
            // Anti-windup: integrate only while the valve command is not saturated.
            if (0.0..=1.0).contains(&u) {
                self.integ = integ;
            }
            self.supply = u.clamp(0.0, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(act: &mut Actuator, frac: f64, ms: usize) -> (f64, f64) {
        let mut q = [0.0; SUBSTEPS];
        let (mut pmax, mut pmin) = (0.0f64, f64::MAX);
        for _ in 0..ms {
            act.step(&[frac; SUBSTEPS], &mut q);
            pmax = pmax.max(act.p);
            pmin = pmin.min(act.p);
        }
        (pmin, pmax)
    }

    #[test]
    fn pi_holds_the_mean_pressure() {
        let mut a = Actuator::new(RigConstants::default(), PiSetting::Nominal, 1500.0, 1e-3);
        run(&mut a, 0.5, 30_000);
        assert!((a.p - 1500.0).abs() < 30.0, "{}", a.p);
        assert!((a.jet_velocity() - 3.0).abs() < 0.05);
    }

    #[test]
    fn high_gain_overshoots_more() {
        // Preconditioned at 50 % duty, then continuous blowing: the nominal PI recovers the set
        // point from below; the ten times more sensitive PI overshoots through the tubing delay.
        let mut over = [0.0; 2];
        for (k, pi) in [PiSetting::Nominal, PiSetting::HighGain]
            .into_iter()
            .enumerate()
        {
            let mut a = Actuator::new(RigConstants::default(), pi, 1500.0, 1e-3);
            a.precondition(0.5);
            let (_, hi) = run(&mut a, 1.0, 20_000);
            over[k] = hi - 1500.0;
        }
        assert!(over[0] < 30.0, "{over:?}");
        assert!(over[1] > 50.0, "{over:?}");
    }

    /// The pressure ratio and jet velocity kept with `p` are, at every period, the bits the
    /// formula gives from the present pressure (through steps, a settled valve, the plenum
    /// emptied to zero by a long close, and `precondition`).
    #[test]
    fn cached_jet_velocity_follows_the_pressure() {
        // A supply too weak for continuous blowing: the jets empty the plenum.
        let rig = RigConstants {
            mdot_max: 1e-6,
            ..RigConstants::default()
        };
        let mut a = Actuator::new(rig, PiSetting::HighGain, 1500.0, 1e-3);
        let check = |a: &Actuator| {
            let pr = a.p.max(0.0) / a.p_nom;
            assert_eq!(a.pr.to_bits(), pr.to_bits(), "p {}", a.p);
            assert_eq!(
                a.jet_velocity().to_bits(),
                (a.rig.uj_nom * pr.sqrt()).to_bits()
            );
        };
        check(&a);
        let mut q = [0.0; SUBSTEPS];
        let mut zero = false;
        for t in 0..6000 {
            let c = if t < 3000 { (t / 7 % 2) as f64 } else { 1.0 };
            a.step(&[c; SUBSTEPS], &mut q);
            check(&a);
            zero |= a.p == 0.0;
            if t == 4000 {
                a.precondition(0.3);
                check(&a);
            }
        }
        assert!(zero, "the jets never emptied the plenum");
    }

    #[test]
    fn nan_command_is_off() {
        let mut a = Actuator::new(RigConstants::default(), PiSetting::Nominal, 1500.0, 1e-3);
        let mut q = [0.0; SUBSTEPS];
        a.step(&[f64::NAN; SUBSTEPS], &mut q);
        assert_eq!(q, [0.0; SUBSTEPS]);
        assert_eq!(a.mdot, 0.0);
    }
}
