//! Genetic programming of control laws: the operator table, expressions, the reference
//! interpreter and (later) evolution. Knows laws, never plants, the JIT or the store: a cost is a
//! number handed back.

pub mod expr;
pub mod interp;
pub mod ops;

pub use expr::{Expr, Node, NodeKind, ParseError, ParseErrorKind, Tree};
pub use interp::Interpreter;
pub use ops::Op;
