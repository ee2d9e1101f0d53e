//! The contract of a plant: something stepped at the control rate with actuation commands that
//! answers with raw sensor values. Simulated plants (`sim/`) and a rig over the network (`rt/`)
//! both implement it. Imports nothing of ours; a plant never knows about GP or laws.

use thiserror::Error;

/// Name of the aux signal (see [`Plant::aux_names`]) that carries the jets' mass flow in kg/s;
/// the campaign computes `C_mu` from it.
pub const MASS_FLOW_AUX: &str = "mass_flow_kg_s";
/// Name of the aux signal that carries the plenum pressure in mbar (the plenum figure).
pub const PLENUM_AUX: &str = "plenum_pressure_mbar";

/// How a law's raw output is turned into an actuation command (done by the loop, not the plant).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActuatorKind {
    /// On/off valves: command 1.0 when `b > 0`, else 0.0 (NaN -> off).
    OnOff,
    /// A continuous actuator: `b` clamped to `[min, max]`; NaN -> the safe command.
    Continuous { min: f64, max: f64 },
}

/// Why a plant could not complete a step (a rig that stops answering, a malformed reply).
/// A simulated plant never fails.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum PlantFault {
    #[error("the plant did not answer within its time budget")]
    Timeout,
    #[error("the plant connection is closed")]
    Disconnected,
    #[error("the plant sent a malformed frame")]
    Malformed,
}

/// A plant stepped at its control period.
///
/// `reset` and `step` must not allocate: they run inside the control loop.
pub trait Plant: Send {
    /// Control period in seconds (1e-3 for the 1 kHz mixing-layer loop).
    fn dt(&self) -> f64;
    /// Number of actuation commands `step` takes.
    fn n_actuators(&self) -> usize;
    /// How the loop maps law outputs onto this plant's actuators.
    fn actuator_kind(&self) -> ActuatorKind;
    /// The command the loop sends when a law misbehaves (jets off, zero forcing).
    fn safe_command(&self, out: &mut [f64]) {
        out.iter_mut().for_each(|u| *u = 0.0);
    }
    /// Number of raw sensor values `step` writes.
    fn n_sensors(&self) -> usize;
    /// Indices (into the sensor vector) of the sensors a law sees as `S0..`.
    fn feedback_sensors(&self) -> &[usize];
    /// Indices (into the sensor vector) of the probes the costs are computed from.
    fn cost_probes(&self) -> &[usize];
    /// Names of the auxiliary signals (plenum pressure, jet state, mass flow, ...).
    fn aux_names(&self) -> &[&'static str] {
        &[]
    }
    /// Write the auxiliary signals of the last step, in the order of `aux_names`.
    fn read_aux(&self, _out: &mut [f64]) {}
    /// Restart from the plant's initial (for the mixing layer: warm, stationary unforced) state,
    /// with the noise stream of `seed`, and write the first sensor values.
    fn reset(&mut self, seed: u64, sensors: &mut [f64]) -> Result<(), PlantFault>;
    /// Advance one control period with `actuation` (already mapped by the actuator kind) and write
    /// the new raw sensor values.
    fn step(&mut self, actuation: &[f64], sensors: &mut [f64]) -> Result<(), PlantFault>;
    /// A plant that defines its own cost (mean-field model, Lorenz) returns it for the run since
    /// the last `reset`; plants scored from their probes return `None`.
    fn own_cost(&self) -> Option<f64> {
        None
    }
    /// For a plant with its own cost: the number of `step`s after `reset` its cost is defined
    /// over (the evaluation length the loop should run). `None` for probe-scored plants.
    fn own_cost_steps(&self) -> Option<usize> {
        None
    }
}
