//! Cranelift: compiles gp expressions to native `unsafe extern "C" fn(*const f64, *mut f64)` laws
//! that agree with the reference interpreter bit for bit (NaN-ness compared, not payloads).
//!
//! The JIT has no semantics of its own: every operator is lowered from [`crate::gp::ops::Lowering`],
//! and the transcendental kernels ([`crate::gp::ops::LibmFn`], the `libm` crate's functions the
//! interpreter calls) are calls to those very functions, or, with
//! [`CompilerOptions::inline_kernels`], an inline operation-for-operation translation of that
//! crate's code (module `kernels`) whose only calls are the crate's functions for rare inputs. Code memory
//! is owned by a shared handle and unmapped (`free_memory`) when the last [`CompiledLaw`] of its
//! module is dropped, so a campaign compiling 100 000 laws keeps memory flat. It must never use
//! Cranelift `fmin`/`fmax` (NaN rules differ from the interpreter's compare+select), never
//! reassociate or fuse float operations, and never allocate in a compiled law.

mod compile;
mod error;
mod kernels;
mod lower;
mod memory;
mod object;
pub mod sample;

pub use compile::{
    CompileStats, CompiledKernel, CompiledLaw, Compiler, CompilerOptions, LawFn, RegAlloc,
};
pub use error::JitError;
pub use object::{LAW_SYMBOL, LawObject, emit_object};
