//! Simulated plants: the mixing-layer surrogate and the verification problems (generalized
//! mean-field model, forced Lorenz system), plus open-loop forcing, the open-loop map and the
//! calibration harness. Plants implement [`crate::plant::Plant`] and may use
//! [`crate::analysis`] for their own costs; they never know about GP, laws, the JIT or the
//! control loop.

pub mod calibrate;
pub mod gmfm;
pub mod lorenz;
pub mod mixing_layer;
pub mod openloop;
pub mod vortex_blob;

pub use gmfm::Gmfm;
pub use lorenz::Lorenz;
pub use mixing_layer::{Flow, MixingLayer, MlConfig};
pub use openloop::{Forcing, OpenLoopMap, open_loop_map, run_openloop};
