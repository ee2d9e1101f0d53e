//! `mlc`: machine learning control. Genetic programming evolves closed-loop control laws, each law is
//! compiled to native code with Cranelift, and a control loop runs it against a plant.
//!
//! Layers, lowest first (the rule below): [`law`], [`plant`] and [`analysis`] import nothing of ours;
//! [`gp`] knows laws only; [`jit`] compiles gp expressions; [`sim`] are plants; [`rt`] runs a law
//! against a plant; [`store`] keeps rows; `campaign` ties them together; [`web`] serves it all over
//! HTTP.

pub mod analysis;
pub mod campaign;
pub mod gp;
pub mod jit;
pub mod law;
pub mod plant;
pub mod rt;
pub mod sim;
pub mod store;
pub mod web;
