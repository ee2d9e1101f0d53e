//! Genetic programming of control laws: the operator table, expressions, the reference
//! interpreter, and evolution (config, random laws, variation, selection, population
//! bookkeeping, the ask/tell engine). Knows laws, never plants, the JIT or the store: a cost is a
//! number handed back, and lower is better.

pub mod bench;
pub mod config;
pub mod engine;
pub mod expr;
pub mod interp;
pub mod ops;
pub mod population;
pub mod random;
pub mod select;
pub mod variation;

pub use config::{GpConfig, Violation, Violations};
pub use engine::{Engine, EvalRequest, Progress, TellError};
pub use expr::{Expr, Lang, Node, NodeKind, ParseError, ParseErrorKind, Tree};
pub use interp::Interpreter;
pub use ops::Op;
pub use population::{
    BAD_COST, GenerationSnapshot, IndividualId, IndividualView, Operation, Phase, RequestId,
};
