//! A small deterministic plant for exercising the loop, the rig protocol and the benchmarks: a
//! noise-driven damped oscillator (20 Hz, 5 % damping) forced by one actuator and seen by five
//! velocity-like probes (mean 3 m/s plus a mix of position and velocity plus measurement noise).
//! It is not a physical model of anything and must never stand in for the mixing layer in a
//! result; it exists so `rt` can be tested without `sim` (and `mlc loop --model osc` and the loop
//! benches run it). `DelayLine`, a noiseless pure delay with known answers for the feedback
//! diagnostics' unit tests, exists in test builds only.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::plant::{ActuatorKind, Plant, PlantFault};

const N_SENSORS: usize = 5;
const FEEDBACK: [usize; 3] = [0, 2, 4];
const PROBES: [usize; N_SENSORS] = [0, 1, 2, 3, 4];
const SUBSTEPS: usize = 4;

/// Noise-driven damped oscillator with five probes; see the module doc.
#[derive(Clone, Debug)]
pub struct Oscillator {
    kind: ActuatorKind,
    dt: f64,
    omega: f64,
    zeta: f64,
    gain: f64,
    x: f64,
    v: f64,
    b: f64,
    rng: ChaCha8Rng,
    cost_sum: f64,
    steps: u64,
}

impl Oscillator {
    /// An oscillator at 1 kHz whose actuator is of `kind`.
    pub fn new(kind: ActuatorKind) -> Oscillator {
        Oscillator {
            kind,
            dt: 1e-3,
            omega: 2.0 * std::f64::consts::PI * 20.0,
            zeta: 0.05,
            gain: 400.0,
            x: 0.0,
            v: 0.0,
            b: 0.0,
            rng: ChaCha8Rng::seed_from_u64(0),
            cost_sum: 0.0,
            steps: 0,
        }
    }

    fn write_sensors(&mut self, sensors: &mut [f64]) {
        let vn = self.v / self.omega;
        for (i, s) in sensors.iter_mut().enumerate().take(N_SENSORS) {
            let w = i as f64 / (N_SENSORS - 1) as f64;
            let noise: f64 = self.rng.random_range(-0.02..0.02);
            *s = 3.0 + 0.1 * i as f64 + 10.0 * ((1.0 - w) * self.x + w * vn) + noise;
        }
    }
}

impl Plant for Oscillator {
    fn dt(&self) -> f64 {
        self.dt
    }
    fn n_actuators(&self) -> usize {
        1
    }
    fn actuator_kind(&self) -> ActuatorKind {
        self.kind
    }
    fn n_sensors(&self) -> usize {
        N_SENSORS
    }
    fn feedback_sensors(&self) -> &[usize] {
        &FEEDBACK
    }
    fn cost_probes(&self) -> &[usize] {
        &PROBES
    }
    fn aux_names(&self) -> &[&'static str] {
        &["x", "forcing"]
    }
    fn read_aux(&self, out: &mut [f64]) {
        if out.len() >= 2 {
            out[0] = self.x;
            out[1] = self.b;
        }
    }
    fn reset(&mut self, seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        // a warm start: the stationary amplitude of the noise-driven oscillator, random phase
        let phase: f64 = self.rng.random_range(0.0..std::f64::consts::TAU);
        self.x = 0.01 * phase.cos();
        self.v = -0.01 * self.omega * phase.sin();
        self.b = 0.0;
        self.cost_sum = 0.0;
        self.steps = 0;
        self.write_sensors(sensors);
        Ok(())
    }
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let b = actuation.first().copied().unwrap_or(0.0);
        // a plant must survive whatever it is sent; the loop never sends NaN, a rig peer might
        self.b = if b.is_finite() { b } else { 0.0 };
        let h = self.dt / SUBSTEPS as f64;
        let force: f64 = self.rng.random_range(-1.0..1.0) * 300.0;
        for _ in 0..SUBSTEPS {
            let a = -2.0 * self.zeta * self.omega * self.v - self.omega * self.omega * self.x
                + self.gain * self.b
                + force;
            self.v += h * a;
            self.x += h * self.v;
        }
        self.cost_sum += self.x * self.x * 1e4 + 0.01 * self.b * self.b;
        self.steps += 1;
        self.write_sensors(sensors);
        Ok(())
    }
    fn own_cost(&self) -> Option<f64> {
        (self.steps > 0).then(|| self.cost_sum / self.steps as f64)
    }
}

/// Sensors of [`DelayLine`].
#[cfg(test)]
const DELAY_SENSORS: usize = 3;
#[cfg(test)]
const DELAY_ALL: [usize; DELAY_SENSORS] = [0, 1, 2];

#[cfg(test)]
/// A pure delay with known answers for the feedback diagnostics: sensor `i` reads the on/off
/// command of `delay + i` periods before (the plant's answer to command `k` is
/// `3 + 0.5 b(k - delay - i)`), with no noise. Periodic forcing makes every sensor a delayed
/// copy of the actuation (coherence 1 at the forcing frequency, phase lag `(delay + i) dt`);
/// the relay `b = -S_i` (on while sensor `i` reads below its mean) inverts the command every
/// `delay + i + 1` periods (the law sees the answer to the previous command), so it closes
/// on itself at `1 / (2 (delay + i + 1) dt)` with a 50 % duty cycle, and `b = +S_i` holds
/// whatever state it starts in. Before the run the jets were on (the first `delay + i` answers
/// read 3.5).
#[derive(Clone, Debug)]
pub struct DelayLine {
    delay: usize,
    /// Past commands, newest at `pos`.
    ring: Vec<f64>,
    pos: usize,
}

#[cfg(test)]
impl DelayLine {
    /// A delay line at 1 kHz; `delay` periods for sensor 0.
    pub fn new(delay: usize) -> DelayLine {
        DelayLine {
            delay,
            ring: vec![0.0; delay + DELAY_SENSORS],
            pos: 0,
        }
    }

    fn write_sensors(&self, sensors: &mut [f64]) {
        let n = self.ring.len();
        for (i, s) in sensors.iter_mut().enumerate().take(DELAY_SENSORS) {
            *s = 3.0 + 0.5 * self.ring[(self.pos + n - self.delay - i) % n];
        }
    }
}

#[cfg(test)]
impl Plant for DelayLine {
    fn dt(&self) -> f64 {
        1e-3
    }
    fn n_actuators(&self) -> usize {
        1
    }
    fn actuator_kind(&self) -> ActuatorKind {
        ActuatorKind::OnOff
    }
    fn n_sensors(&self) -> usize {
        DELAY_SENSORS
    }
    fn feedback_sensors(&self) -> &[usize] {
        &DELAY_ALL
    }
    fn cost_probes(&self) -> &[usize] {
        &DELAY_ALL
    }
    fn reset(&mut self, _seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault> {
        // As if the jets had been on before the run: the sensors drop once the first commands
        // arrive, which starts a relay (a constant start would leave u' = 0 and the relay off).
        self.ring.iter_mut().for_each(|v| *v = 1.0);
        self.pos = 0;
        self.write_sensors(sensors);
        Ok(())
    }
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault> {
        let b = actuation.first().copied().unwrap_or(0.0);
        self.pos = (self.pos + 1) % self.ring.len();
        self.ring[self.pos] = if b > 0.0 { 1.0 } else { 0.0 };
        self.write_sensors(sensors);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_trace_other_seed_other_trace() {
        let run = |seed| {
            let mut p = Oscillator::new(ActuatorKind::OnOff);
            let mut s = [0.0; N_SENSORS];
            let mut out = Vec::new();
            p.reset(seed, &mut s).unwrap();
            for k in 0..500 {
                p.step(&[(k % 7 == 0) as u8 as f64], &mut s).unwrap();
                out.extend_from_slice(&s);
            }
            out
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
        let r = run(3);
        assert!(r.iter().all(|v| v.is_finite() && (0.0..10.0).contains(v)));
    }
}
