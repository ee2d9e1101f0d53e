//! Signal figures: slices in, figures out. Imports nothing of ours.
//!
//! [`costs`] turns probe records into the paper's costs (u', K, W, J_K, J_W) with a streaming
//! accumulator the control loop feeds one tick at a time; [`stats`] holds the small statistics,
//! actuator figures (duty cycle, C_mu) and the actuation spectrum; [`figures`] assembles a run's
//! figures (variance profile, spectrum, pseudo-visualisation, plenum trace) and [`plot`] writes
//! them as CSV and PNG; [`coherence`] the coherence of two signals at one frequency. Nothing here may know about a
//! plant, a law or GP: callers pass numbers.

pub mod coherence;
pub mod costs;
pub mod figures;
pub mod plot;
pub mod stats;
pub mod sysid;

pub use costs::{
    BAD_COST, CostAccumulator, CostError, CostSpec, Costs, Goal, MovingMean, costs_of_record, j_k,
    j_w,
};
pub use figures::{FigureWindow, Figures, PseudoVis, RunRecord, SpectrumFigure, TraceFigure};
pub use stats::{
    Spectrum, c_mu, dominant_frequency, duty_cycle, mean, rms, spectrum, std_dev, switch_rate,
};
