//! Why a law could not be compiled: the one error type of the JIT, in a file of its own so that
//! the compiler and the lowering both use it without importing each other.

use cranelift_codegen::settings;
use cranelift_module::ModuleError;
use thiserror::Error;

use crate::gp::interp::LayoutError;
use crate::gp::ops::Lowering;
use crate::law::{InputKind, InputLayout};

/// Why a law could not be compiled.
#[derive(Debug, Error)]
pub enum JitError {
    #[error("law {law}: {source}")]
    Layout {
        /// Index of the law in the batch (0 for [`crate::jit::Compiler::compile`]).
        law: usize,
        #[source]
        source: LayoutError,
    },
    #[error("the host is not supported by Cranelift: {0}")]
    Host(String),
    #[error("invalid Cranelift setting: {0}")]
    Setting(#[from] settings::SetError),
    #[error("cranelift: {0}")]
    Module(#[from] Box<ModuleError>),
    #[error("lowering {lowering:?} met the wrong number of operands")]
    ArityMismatch { lowering: Lowering },
    #[error("law {law}: malformed expression tree")]
    Malformed { law: usize },
    #[error("slot {slot} is beyond the 32-bit offset range")]
    TooLarge { slot: usize },
}

impl JitError {
    pub(crate) fn module(e: ModuleError) -> JitError {
        JitError::Module(Box::new(e))
    }

    pub(crate) fn layout(law: usize, kind: InputKind, index: u16, layout: &InputLayout) -> Self {
        JitError::Layout {
            law,
            source: LayoutError::new(kind, index, layout),
        }
    }
}
