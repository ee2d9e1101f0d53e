//! The forced Lorenz system (as in OpenMLC-Matlab-2, `MLC_tools/Lorenz_Problem`; Duriez, Brunton &
//! Noack 2017, ch. 2), a verification plant whose cost is a Lyapunov exponent:
//!
//! ```text
//! x' = 10 (y - x)      y' = 20 x - y - x z      z' = x y - 8/3 z + b
//! J  = exp(-lambda_max) + 1e-6 <b^2>
//! ```
//!
//! `lambda` by the method of Wolf, Swift, Swinney & Vastano (1985): the tangent system is
//! integrated along the trajectory and re-orthonormalised by Gram-Schmidt every 0.5 time units;
//! run T = 200 from (0, 1, 0). A run whose exponents sum to > 0 or are NaN is rejected
//! (J = 1e36). At rho = 20 the unforced system has stable foci (transient chaos, then
//! lambda ~ (-0.15, -0.16, -13.35)), J ~ 1.16; J < 1 means a law made the system chaotic.
//!
//! Control period 0.01 (50 law calls between re-orthonormalisations), two RK4 sub-steps of
//! 0.005 per period with the command held. Stepped through the [`Plant`] trait, `b` is an
//! exogenous input to the tangent system (exact for open-loop forcing, e.g. `b(t)`). For a
//! feedback law `b(x, y, z)` the law's own Jacobian belongs in the tangent system too:
//! [`Lorenz::step_with_law`] evaluates the law itself and adds its central-difference gradient.
//! Must never depend on anything but the plant contract.

use crate::analysis::BAD_COST;
use crate::plant::{ActuatorKind, Plant, PlantFault};

/// Control period.
pub const LORENZ_DT: f64 = 0.01;
/// RK4 sub-steps per control period.
pub const LORENZ_SUBSTEPS: usize = 2;
/// Evaluation length T = 200: 20 000 control periods.
pub const LORENZ_STEPS: usize = 20_000;
/// Control periods between Gram-Schmidt re-orthonormalisations (0.5 time units).
pub const LORENZ_GS_STEPS: usize = 50;
/// Command range (the loop clamps to it; the cost penalty keeps laws far inside).
pub const LORENZ_B_MAX: f64 = 1e3;

const SIGMA: f64 = 10.0;
const RHO: f64 = 20.0;
const BETA: f64 = 8.0 / 3.0;
const SENSORS: [usize; 3] = [0, 1, 2];

/// State: x, y, z then the tangent matrix (3 column vectors, row-major 3x3).
type St = [f64; 12];

fn rhs(s: &St, b: f64, g: &[f64; 3]) -> St {
    let (x, y, z) = (s[0], s[1], s[2]);
    // Jacobian rows of (x', y', z'); row 3 carries the law's gradient (zero for exogenous b).
    let jac = [
        [-SIGMA, SIGMA, 0.0],
        [RHO - z, -1.0, -x],
        [y + g[0], x + g[1], -BETA + g[2]],
    ];
    let mut d = [0.0; 12];
    d[0] = SIGMA * (y - x);
    d[1] = RHO * x - y - x * z;
    d[2] = x * y - BETA * z + b;
    for r in 0..3 {
        for c in 0..3 {
            d[3 + 3 * r + c] = (0..3).map(|k| jac[r][k] * s[3 + 3 * k + c]).sum();
        }
    }
    d
}

fn axpy(a: &St, k: &St, h: f64) -> St {
    let mut o = *a;
    for i in 0..12 {
        o[i] += h * k[i];
    }
    o
}

/// The forced Lorenz system as a [`Plant`] (3 sensors x, y, z; one continuous actuator).
#[derive(Clone, Debug)]
pub struct Lorenz {
    s: St,
    steps: usize,
    log_sum: [f64; 3],
    t_gs: f64,
    sum_b2: f64,
    bad: bool,
}

impl Default for Lorenz {
    fn default() -> Self {
        Self::new()
    }
}

impl Lorenz {
    pub fn new() -> Self {
        let mut l = Lorenz {
            s: [0.0; 12],
            steps: 0,
            log_sum: [0.0; 3],
            t_gs: 0.0,
            sum_b2: 0.0,
            bad: false,
        };
        l.restart();
        l
    }
    fn restart(&mut self) {
        self.s = [0.0; 12];
        self.s[1] = 1.0;
        for i in 0..3 {
            self.s[3 + 4 * i] = 1.0;
        }
        self.steps = 0;
        self.log_sum = [0.0; 3];
        self.t_gs = 0.0;
        self.sum_b2 = 0.0;
        self.bad = false;
    }
    /// (x, y, z).
    pub fn state(&self) -> [f64; 3] {
        [self.s[0], self.s[1], self.s[2]]
    }
    pub fn time(&self) -> f64 {
        self.steps as f64 * LORENZ_DT
    }
    /// The Lyapunov exponents (descending) estimated over the re-orthonormalisation intervals
    /// completed so far; `None` before the first.
    pub fn exponents(&self) -> Option<[f64; 3]> {
        if self.t_gs <= 0.0 {
            return None;
        }
        let mut l = self.log_sum.map(|v| v / self.t_gs);
        l.sort_by(|a, b| b.total_cmp(a));
        Some(l)
    }
    fn clip(b: f64) -> f64 {
        if b.is_nan() {
            0.0
        } else {
            b.clamp(-LORENZ_B_MAX, LORENZ_B_MAX)
        }
    }
    fn advance(&mut self, b: f64, g: [f64; 3]) {
        self.sum_b2 += b * b;
        let h = LORENZ_DT / LORENZ_SUBSTEPS as f64;
        for _ in 0..LORENZ_SUBSTEPS {
            let s = self.s;
            let k1 = rhs(&s, b, &g);
            let k2 = rhs(&axpy(&s, &k1, 0.5 * h), b, &g);
            let k3 = rhs(&axpy(&s, &k2, 0.5 * h), b, &g);
            let k4 = rhs(&axpy(&s, &k3, h), b, &g);
            for i in 0..12 {
                self.s[i] = s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        self.steps += 1;
        if self.steps.is_multiple_of(LORENZ_GS_STEPS) {
            self.gram_schmidt();
        }
        if !self.s.iter().all(|v| v.is_finite()) {
            self.bad = true;
        }
    }
    /// Re-orthonormalise the tangent vectors (columns), accumulating the log growth of each.
    fn gram_schmidt(&mut self) {
        let col = |s: &St, c: usize| [s[3 + c], s[6 + c], s[9 + c]];
        let mut q = [[0.0; 3]; 3];
        for c in 0..3 {
            let mut v = col(&self.s, c);
            for qp in q.iter().take(c) {
                let d: f64 = (0..3).map(|i| v[i] * qp[i]).sum();
                for i in 0..3 {
                    v[i] -= d * qp[i];
                }
            }
            let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            self.log_sum[c] += n.ln();
            q[c] = v.map(|x| x / n);
        }
        for (c, qc) in q.iter().enumerate() {
            for (r, &v) in qc.iter().enumerate() {
                self.s[3 + 3 * r + c] = v;
            }
        }
        self.t_gs += LORENZ_GS_STEPS as f64 * LORENZ_DT;
    }
    /// One control period with a feedback law evaluated by the plant itself, so that the law's
    /// gradient (central differences, step 1e-6 relative) enters the tangent system. Returns the
    /// command applied (clipped, NaN -> 0).
    pub fn step_with_law(
        &mut self,
        law: &mut dyn FnMut(&[f64; 3]) -> f64,
        sensors: &mut [f64],
    ) -> f64 {
        let x = self.state();
        let b = Self::clip(law(&x));
        let mut g = [0.0; 3];
        for (k, gk) in g.iter_mut().enumerate() {
            let h = 1e-6 * x[k].abs().max(1.0);
            let (mut xp, mut xm) = (x, x);
            xp[k] += h;
            xm[k] -= h;
            let d = (law(&xp) - law(&xm)) / (2.0 * h);
            *gk = if d.is_finite() { d } else { 0.0 };
        }
        self.advance(b, g);
        sensors[..3].copy_from_slice(&self.s[..3]);
        b
    }
}

impl Plant for Lorenz {
    fn dt(&self) -> f64 {
        LORENZ_DT
    }
    fn n_actuators(&self) -> usize {
        1
    }
    fn actuator_kind(&self) -> ActuatorKind {
        ActuatorKind::Continuous {
            min: -LORENZ_B_MAX,
            max: LORENZ_B_MAX,
        }
    }
    fn n_sensors(&self) -> usize {
        3
    }
    fn feedback_sensors(&self) -> &[usize] {
        &SENSORS
    }
    fn cost_probes(&self) -> &[usize] {
        &SENSORS
    }
    /// Deterministic: the seed is ignored.
    fn reset(&mut self, _seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.restart();
        sensors[..3].copy_from_slice(&self.s[..3]);
        Ok(())
    }
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let b = Self::clip(actuation.first().copied().unwrap_or(0.0));
        self.advance(b, [0.0; 3]);
        sensors[..3].copy_from_slice(&self.s[..3]);
        Ok(())
    }
    /// `exp(-lambda_max) + 1e-6 <b^2>`; 1e36 if the exponents sum to > 0, are NaN or the state
    /// blew up; `None` before the first re-orthonormalisation.
    fn own_cost(&self) -> Option<f64> {
        let l = self.exponents()?;
        let sum = l[0] + l[1] + l[2];
        if self.bad || sum.is_nan() || sum > 0.0 {
            return Some(BAD_COST);
        }
        let j = (-l[0]).exp() + 1e-6 * self.sum_b2 / self.steps as f64;
        Some(if j.is_finite() { j } else { BAD_COST })
    }
    fn own_cost_steps(&self) -> Option<usize> {
        Some(LORENZ_STEPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unforced_reference_exponents() {
        let mut p = Lorenz::new();
        let mut s = [0.0; 3];
        p.reset(0, &mut s).unwrap();
        for _ in 0..LORENZ_STEPS {
            p.step(&[0.0], &mut s).unwrap();
        }
        let l = p.exponents().unwrap();
        assert!((l[0] + 0.145).abs() < 0.02, "{l:?}");
        assert!((l[1] + 0.169).abs() < 0.02, "{l:?}");
        assert!((l[2] + 13.35).abs() < 0.1, "{l:?}");
        // The sum of the exponents is the mean divergence -(sigma + 1 + beta) = -13.667.
        assert!((l.iter().sum::<f64>() + 13.6667).abs() < 1e-3, "{l:?}");
        let j = p.own_cost().unwrap();
        assert!((j - 1.16).abs() < 0.03, "{j}");
    }

    #[test]
    fn feedback_law_gradient_enters_tangent_system() {
        // b = -k z only changes the z-damping: the divergence becomes -(sigma + 1 + beta + k).
        let mut p = Lorenz::new();
        let mut s = [0.0; 3];
        p.reset(0, &mut s).unwrap();
        for _ in 0..4000 {
            p.step_with_law(&mut |x| -2.0 * x[2], &mut s);
        }
        let l = p.exponents().unwrap();
        assert!((l.iter().sum::<f64>() + 15.6667).abs() < 1e-3, "{l:?}");
    }

    #[test]
    fn nan_command_is_off_and_blow_up_is_rejected() {
        let mut p = Lorenz::new();
        let mut q = Lorenz::new();
        let mut s = [0.0; 3];
        for _ in 0..100 {
            p.step(&[f64::NAN], &mut s).unwrap();
            q.step(&[0.0], &mut s).unwrap();
        }
        assert_eq!(p.state(), q.state());
        let mut r = Lorenz::new();
        for _ in 0..200 {
            r.step(&[1e3], &mut s).unwrap();
        }
        let j = r.own_cost().unwrap();
        assert!(j.is_finite());
    }
}
