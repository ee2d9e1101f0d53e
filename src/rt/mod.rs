//! The control loop: a law meets a plant at the control rate, as the paper's real-time controller
//! did. One tick reads the sensors, builds the input vector ([`inputs`]), calls the law, maps its
//! outputs to actuation (Heaviside for on/off jets, clamp for continuous actuators, the safe
//! command for anything non-finite or while the plant is faulted) and steps the plant
//! ([`control`]). Around it: pacing and timing statistics ([`timing`]), hot swap of laws in a
//! running loop ([`live`]), and a rig over UDP ([`protocol`], [`rig`]).
//!
//! `rt` imports `law`, `plant` and `analysis` only. It must never allocate inside a tick, never
//! stop on a bad law or a dead rig, and never drop a law's code inside the loop thread.

pub mod control;
pub mod inputs;
pub mod live;
pub mod oscillator;
pub mod protocol;
pub mod rig;
pub mod timing;

use thiserror::Error;

use crate::analysis::CostError;
use crate::plant::PlantFault;

pub use control::{
    Counters, Episode, EpisodeConfig, EpisodeRunner, EpisodeStatus, Loop, Traces, UnforcedLaw,
    run_episode,
};
pub use inputs::{InputBuilder, InputConfig};
pub use live::{LiveConfig, LiveLoop, LiveReport, Retired, Segment, SwapError};
pub use rig::{RigConfig, RigPlant, RigServer, RigServerConfig, RigServerStats, RigStats};
pub use timing::{Granted, Pacer, Pacing, RtRequest, TimingReport, TimingStats};

/// Errors of the control loop and the rig (a bad configuration, a law that does not fit the
/// plant, a plant that cannot start, a socket that cannot be opened).
#[derive(Debug, Error)]
pub enum RtError {
    #[error("{field} = {value} is invalid: must be {allowed}")]
    Config {
        field: &'static str,
        value: String,
        allowed: &'static str,
    },
    #[error("the law reads {law} inputs but the loop provides {provided} (layout {layout})")]
    Inputs {
        law: usize,
        provided: usize,
        layout: String,
    },
    #[error("the law has {law} outputs but the plant has {plant} actuators")]
    Outputs { law: usize, plant: usize },
    #[error("plant reset failed: {0}")]
    Reset(PlantFault),
    #[error("cost: {0}")]
    Cost(#[from] CostError),
    #[error("rig socket: {0}")]
    Io(#[from] std::io::Error),
    #[error("rig handshake: {0}")]
    Handshake(String),
}

impl RtError {
    pub(crate) fn config(field: &'static str, value: impl ToString, allowed: &'static str) -> Self {
        RtError::Config {
            field,
            value: value.to_string(),
            allowed,
        }
    }
}
