//! A law as a relocatable object file (Cranelift's object backend), for plant programs in C,
//! C++ or Fortran that link the exact law: one exported function
//! `void law(const double *in, double *out)`, lowered by the very code the JIT uses
//! ([`super::lower::build_function`]) with the kernels inline ([`CompilerOptions::inline_kernels`]),
//! so the object needs no `mlc` symbol. The only calls left are the kernels' cold, out-of-line
//! paths: sin's and cos's (|x| >= 2^20 pi/2, infinities, NaN), exp's (|x| >= 708.39, NaN; the
//! protected exp clamps at 700, so only results below the normal range and NaN reach it) and
//! log's (anything but a positive normal number; after the protection only inf and NaN). Here
//! they go to local wrappers around the C library's function of the same name: the same value
//! for the special inputs, possibly a last bit off the interpreter for huge sin/cos arguments
//! and subnormal exp results. [`LawObject::imports`] lists every symbol the object leaves
//! undefined. It must never lower an operator itself.

use cranelift_codegen::Context;
use cranelift_codegen::ir::{self, InstBuilder, types::F64};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use cranelift_module::{FuncOrDataId, Linkage, Module, default_libcall_names};
use cranelift_object::{ObjectBuilder, ObjectModule};

use crate::gp::expr::Expr;
use crate::gp::ops::LibmFn;
use crate::law::InputLayout;

use super::compile::{CompilerOptions, host_isa};
use super::error::JitError;
use super::lower::{Calls, LawSource, LibmImports, build_function};

/// The symbol of the law in the object.
pub const LAW_SYMBOL: &str = "law";

/// A law compiled to a relocatable object for the machine `mlc` runs on.
#[derive(Clone, Debug)]
pub struct LawObject {
    /// The object file (ELF on Linux).
    pub bytes: Vec<u8>,
    /// Symbols the object leaves undefined (for the linker: `-lm` provides them), sorted.
    pub imports: Vec<String>,
}

/// The C library function behind a kernel's out-of-line path.
fn c_library_name(f: LibmFn) -> Option<&'static str> {
    match f {
        LibmFn::Sin => Some("sin"),
        LibmFn::Cos => Some("cos"),
        LibmFn::Exp => Some("exp"),
        LibmFn::Log => Some("log"),
        LibmFn::Tanh => None,
    }
}

/// Compile `expr` (inputs in the order of `layout`) to an object exporting [`LAW_SYMBOL`].
pub fn emit_object(expr: &Expr, layout: &InputLayout) -> Result<LawObject, JitError> {
    expr.check_layout(layout)
        .map_err(|(kind, i)| JitError::layout(0, kind, i, layout))?;
    let options = CompilerOptions {
        inline_kernels: true,
        ..CompilerOptions::default()
    };
    // Position-independent, so the object links into a shared library.
    let isa = host_isa(&options, true)?;
    let builder =
        ObjectBuilder::new(isa, "mlc_law", default_libcall_names()).map_err(JitError::module)?;
    let mut module = ObjectModule::new(builder);

    let ptr = module.target_config().pointer_type();
    let mut signature = module.make_signature();
    signature.params.push(ir::AbiParam::new(ptr));
    signature.params.push(ir::AbiParam::new(ptr));
    let id = module
        .declare_function(LAW_SYMBOL, Linkage::Export, &signature)
        .map_err(JitError::module)?;
    let mut ctx: Context = module.make_context();
    let mut fctx = FunctionBuilderContext::new();
    let mut imports = LibmImports::new(&module);
    ctx.func.signature = signature;
    ctx.func.name = ir::UserFuncName::user(0, id.as_u32());
    build_function(
        &mut ctx.func,
        &mut fctx,
        &mut module,
        &mut imports,
        LawSource {
            expr,
            layout,
            fold_constants: options.fold_constants,
            inline_kernels: options.inline_kernels,
            calls: Calls::Imported,
            index: 0,
        },
    )?;
    module
        .define_function(id, &mut ctx)
        .map_err(JitError::module)?;
    module.clear_context(&mut ctx);

    // The out-of-line kernels the law called become local functions of the object.
    let mut unary = module.make_signature();
    unary.params.push(ir::AbiParam::new(F64));
    unary.returns.push(ir::AbiParam::new(F64));
    for f in crate::gp::ops::LIBM {
        let Some(FuncOrDataId::Func(kernel)) = module.get_name(f.symbol()) else {
            continue;
        };
        let Some(c_name) = c_library_name(f) else {
            // Only sin, cos, exp and log have an out-of-line path in the inline lowering.
            return Err(JitError::Host(format!(
                "the inline lowering called {} out of line",
                f.symbol()
            )));
        };
        module
            .declare_function(f.symbol(), Linkage::Local, &unary)
            .map_err(JitError::module)?;
        let target = module
            .declare_function(c_name, Linkage::Import, &unary)
            .map_err(JitError::module)?;
        ctx.func.signature = unary.clone();
        ctx.func.name = ir::UserFuncName::user(0, kernel.as_u32());
        {
            let mut b = FunctionBuilder::new(&mut ctx.func, &mut fctx);
            let block = b.create_block();
            b.append_block_params_for_function_params(block);
            b.switch_to_block(block);
            b.seal_block(block);
            let x = b.block_params(block)[0];
            let callee = module.declare_func_in_func(target, b.func);
            let call = b.ins().call(callee, &[x]);
            let y = b.inst_results(call)[0];
            b.ins().return_(&[y]);
            b.finalize(module.target_config());
        }
        module
            .define_function(kernel, &mut ctx)
            .map_err(JitError::module)?;
        module.clear_context(&mut ctx);
    }

    let mut undefined: Vec<String> = module
        .declarations()
        .get_functions()
        .filter(|(_, d)| d.linkage == Linkage::Import)
        .map(|(fid, d)| d.linkage_name(fid).into_owned())
        .collect();
    undefined.sort();
    undefined.dedup();
    let bytes = module
        .finish()
        .emit()
        .map_err(|e| JitError::Host(format!("writing the object: {e}")))?;
    Ok(LawObject {
        bytes,
        imports: undefined,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_object_exports_law_and_imports_only_the_c_library() {
        let e = Expr::parse("(+ (sin S0) (exp (log S1)))").unwrap();
        let o = emit_object(&e, &InputLayout::sensors(2)).unwrap();
        assert_eq!(&o.bytes[..4], b"\x7fELF");
        assert_eq!(o.imports, ["exp", "log", "sin"].map(String::from));
        let plain = emit_object(&Expr::parse("(* S0 2)").unwrap(), &InputLayout::sensors(1));
        assert!(plain.unwrap().imports.is_empty());
        assert!(emit_object(&Expr::parse("S3").unwrap(), &InputLayout::sensors(1)).is_err());
    }
}
