//! `mlc`: machine learning control. Genetic programming evolves closed-loop control laws, each law is
//! compiled to native code with Cranelift, and a control loop runs it against a plant.
//!
//! Layers, lowest first (ARCHITECTURE.md, "Layers"; `tests/layering.rs` checks it): [`law`],
//! [`plant`], [`cost`], [`validate`] and [`store`] import nothing of ours; [`analysis`] knows
//! costs only; [`gp`] knows laws, costs and the validation vocabulary only; [`jit`]
//! compiles gp expressions; [`sim`] are plants (which may compute their own costs with
//! `analysis`); [`rt`] runs a law against a plant (with `analysis`'s streaming cost in the tick);
//! `campaign` ties them together; [`web`] serves it all over HTTP.

pub mod analysis;
pub mod campaign;
pub mod cost;
pub mod gp;
pub mod jit;
pub mod law;
pub mod plant;
pub mod rt;
pub mod sim;
pub mod store;
pub mod validate;
pub mod web;
