//! The generalized mean-field model (Duriez, Parezanovic, Laurentie, Fourment, Delville, Bonnet,
//! Cordier & Noack 2014; executable form as in xMLC's `Plant/GMFM`): a slow, self-excited
//! oscillator (a1, a2) and a fast, damped one (a3, a4) that share the energy of the mean flow,
//!
//! ```text
//! a1' = s a1 - a2        a3' = -0.1 a3 - 10 a4
//! a2' = s a2 + a1        a4' = -0.1 a4 + 10 a3 + b        s = 0.1 - a1^2 - a2^2 - a3^2 - a4^2
//! ```
//!
//! with `b` clipped to [-1, 1], start (sqrt(0.1), 0, 0, 0), evaluation over 25 slow periods and
//! cost `J = <a1^2 + a2^2> + 0.01 <b^2>`. A verification plant with known answers; it must never
//! depend on anything but the plant contract.
//!
//! Control period `dt = 2 pi / 200` (200 law calls per slow period, 20 per fast one), one
//! classical RK4 step per period with the command held (zero-order hold). Averages are over the
//! states at the start of each step and the commands applied during it (k = 0 .. N-1).

use crate::plant::{ActuatorKind, Plant, PlantFault};
use std::f64::consts::PI;

/// Control period: 2 pi / 200.
pub const GMFM_DT: f64 = 2.0 * PI / 200.0;
/// Evaluation length: 25 slow periods = 5000 control periods.
pub const GMFM_STEPS: usize = 5000;

const SENSORS: [usize; 4] = [0, 1, 2, 3];

/// The generalized mean-field model as a [`Plant`] (4 sensors a1..a4, one continuous actuator).
#[derive(Clone, Debug)]
pub struct Gmfm {
    a: [f64; 4],
    t: f64,
    steps: usize,
    sum_energy: f64,
    sum_b2: f64,
}

impl Default for Gmfm {
    fn default() -> Self {
        Self::new()
    }
}

fn rhs(a: &[f64; 4], b: f64) -> [f64; 4] {
    let s = 0.1 - a[0] * a[0] - a[1] * a[1] - a[2] * a[2] - a[3] * a[3];
    [
        s * a[0] - a[1],
        s * a[1] + a[0],
        -0.1 * a[2] - 10.0 * a[3],
        -0.1 * a[3] + 10.0 * a[2] + b,
    ]
}

fn axpy(a: &[f64; 4], k: &[f64; 4], h: f64) -> [f64; 4] {
    [
        a[0] + h * k[0],
        a[1] + h * k[1],
        a[2] + h * k[2],
        a[3] + h * k[3],
    ]
}

impl Gmfm {
    pub fn new() -> Self {
        let mut g = Gmfm {
            a: [0.0; 4],
            t: 0.0,
            steps: 0,
            sum_energy: 0.0,
            sum_b2: 0.0,
        };
        g.restart();
        g
    }
    fn restart(&mut self) {
        self.a = [0.1f64.sqrt(), 0.0, 0.0, 0.0];
        self.t = 0.0;
        self.steps = 0;
        self.sum_energy = 0.0;
        self.sum_b2 = 0.0;
    }
    /// The state (a1, a2, a3, a4).
    pub fn state(&self) -> [f64; 4] {
        self.a
    }
    /// Plant time since reset.
    pub fn time(&self) -> f64 {
        self.t
    }
    /// Clip to [-1, 1]; NaN -> 0 (the safe command).
    fn clip(b: f64) -> f64 {
        if b.is_nan() { 0.0 } else { b.clamp(-1.0, 1.0) }
    }
}

impl Plant for Gmfm {
    fn dt(&self) -> f64 {
        GMFM_DT
    }
    fn n_actuators(&self) -> usize {
        1
    }
    fn actuator_kind(&self) -> ActuatorKind {
        ActuatorKind::Continuous {
            min: -1.0,
            max: 1.0,
        }
    }
    fn n_sensors(&self) -> usize {
        4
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
        sensors[..4].copy_from_slice(&self.a);
        Ok(())
    }
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let b = Self::clip(actuation.first().copied().unwrap_or(0.0));
        let a = self.a;
        self.sum_energy += a[0] * a[0] + a[1] * a[1];
        self.sum_b2 += b * b;
        let h = GMFM_DT;
        let k1 = rhs(&a, b);
        let k2 = rhs(&axpy(&a, &k1, 0.5 * h), b);
        let k3 = rhs(&axpy(&a, &k2, 0.5 * h), b);
        let k4 = rhs(&axpy(&a, &k3, h), b);
        for i in 0..4 {
            self.a[i] = a[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        self.t += h;
        self.steps += 1;
        sensors[..4].copy_from_slice(&self.a);
        Ok(())
    }
    /// `J = <a1^2 + a2^2> + 0.01 <b^2>` over the steps since reset; `None` before the first.
    fn own_cost(&self) -> Option<f64> {
        if self.steps == 0 {
            return None;
        }
        let n = self.steps as f64;
        let j = self.sum_energy / n + 0.01 * self.sum_b2 / n;
        Some(if j.is_finite() {
            j
        } else {
            crate::analysis::BAD_COST
        })
    }
    fn own_cost_steps(&self) -> Option<usize> {
        Some(GMFM_STEPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Drive the plant with `b(t, a)` for the whole evaluation and return J.
    fn run(mut law: impl FnMut(f64, &[f64; 4]) -> f64) -> f64 {
        let mut p = Gmfm::new();
        let mut s = [0.0; 4];
        p.reset(0, &mut s).unwrap();
        for _ in 0..GMFM_STEPS {
            let b = law(p.time(), &p.state());
            p.step(&[b], &mut s).unwrap();
        }
        p.own_cost().unwrap()
    }

    #[test]
    fn reference_values() {
        let j0 = run(|_, _| 0.0);
        assert!((j0 - 0.100).abs() < 5e-4, "b = 0: {j0}");
        let jk = run(|_, a| 3.0 * a[3]);
        assert!((jk - 0.100).abs() < 5e-4, "b = K a4: {jk}");
        let j1 = run(|t, _| 0.1 * (10.0 * t).cos());
        assert!((j1 - 0.0078).abs() < 4e-4, "b = 0.1 cos 10t: {j1}");
        let j2 = run(|t, _| 0.2 * (10.0 * t).cos());
        assert!((j2 - 0.0041).abs() < 3e-4, "b = 0.2 cos 10t: {j2}");
    }

    #[test]
    fn nan_and_out_of_range_commands_are_clipped() {
        let jn = run(|_, _| f64::NAN);
        assert!((jn - 0.100).abs() < 5e-4);
        // b clipped to 1: the penalty counts the clipped command.
        let mut p = Gmfm::new();
        let mut s = [0.0; 4];
        p.reset(0, &mut s).unwrap();
        p.step(&[7.0], &mut s).unwrap();
        let j = p.own_cost().unwrap();
        assert!((j - (0.1 + 0.01)).abs() < 1e-12, "{j}");
    }
}
