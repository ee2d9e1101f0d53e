//! Lowering of one expression to one Cranelift function `(inputs: *const f64, outputs: *mut f64)`.
//! Every operator is translated from its [`Lowering`] in `gp::ops` into exactly the float
//! operations the interpreter executes, in the same order; protected operators become
//! compare+select (never `fmin`/`fmax`); the `libm` kernels are emitted inline by
//! [`super::kernels`] (or called, when the options say so). Subtrees made only of constants are folded at compile time
//! by calling the operator table itself ([`Op::apply1`]/[`Op::apply2`]) — the very computation the
//! interpreter performs at run time, so the result is the same double.

use cranelift_codegen::ir::condcodes::FloatCC;
use cranelift_codegen::ir::{self, FuncRef, InstBuilder, MemFlagsData, Value, types::F64};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use cranelift_module::{FuncId, Linkage, Module};

use crate::gp::expr::{Expr, NodeKind};
use crate::gp::ops::{LIBM, LibmFn, Lowering, Op};
use crate::law::InputLayout;

use super::error::JitError;
use super::kernels::KernelEmitter;

/// The out-of-line kernel entry points of one module: each declared at most once, on first use.
pub(crate) struct LibmImports {
    signature: ir::Signature,
    ids: Vec<(LibmFn, FuncId)>,
}

impl LibmImports {
    pub(crate) fn new(module: &dyn Module) -> LibmImports {
        let mut signature = module.make_signature();
        signature.params.push(ir::AbiParam::new(F64));
        signature.returns.push(ir::AbiParam::new(F64));
        LibmImports {
            signature,
            ids: Vec::with_capacity(LIBM.len()),
        }
    }

    fn id(&mut self, module: &mut dyn Module, f: LibmFn) -> Result<FuncId, JitError> {
        if let Some(&(_, id)) = self.ids.iter().find(|(g, _)| *g == f) {
            return Ok(id);
        }
        let id = module
            .declare_function(f.symbol(), Linkage::Import, &self.signature)
            .map_err(JitError::module)?;
        self.ids.push((f, id));
        Ok(id)
    }
}

/// A pending operand: a compile-time constant (folded) or a Cranelift value.
#[derive(Clone, Copy)]
enum Operand {
    Const(f64),
    Val(Value),
}

struct Emitter<'a, 'b> {
    b: FunctionBuilder<'b>,
    module: &'a mut dyn Module,
    imports: &'a mut LibmImports,
    /// Functions imported into the current function (at most one reference each).
    refs: Vec<(LibmFn, FuncRef)>,
    /// Emit the kernels inline (else call the crate's functions).
    inline: bool,
}

impl Emitter<'_, '_> {
    fn value(&mut self, o: Operand) -> Value {
        match o {
            Operand::Const(c) => self.b.ins().f64const(c),
            Operand::Val(v) => v,
        }
    }

    fn func_ref(&mut self, f: LibmFn) -> Result<FuncRef, JitError> {
        Ok(match self.refs.iter().find(|(g, _)| *g == f) {
            Some(&(_, r)) => r,
            None => {
                let id = self.imports.id(self.module, f)?;
                let r = self.module.declare_func_in_func(id, self.b.func);
                self.refs.push((f, r));
                r
            }
        })
    }

    /// `f(x)`: the kernel inline, or a call to the crate's function.
    fn call(&mut self, f: LibmFn, x: Value) -> Result<Value, JitError> {
        if self.inline {
            let fallback = if f.has_out_of_line_path() {
                Some(self.func_ref(f)?)
            } else {
                None
            };
            return Ok(KernelEmitter { b: &mut self.b }.emit(f, x, fallback));
        }
        let fref = self.func_ref(f)?;
        let call = self.b.ins().call(fref, &[x]);
        Ok(self.b.inst_results(call)[0])
    }

    /// `cond ? k : x` where the condition compares `x`-derived value `lhs` with constant `k`.
    fn select_const(&mut self, cc: FloatCC, lhs: Value, k: f64, otherwise: Value) -> Value {
        let kv = self.b.ins().f64const(k);
        let cond = self.b.ins().fcmp(cc, lhs, kv);
        self.b.ins().select(cond, kv, otherwise)
    }

    fn unary(&mut self, l: Lowering, x: Value) -> Result<Value, JitError> {
        Ok(match l {
            Lowering::Call(f) => self.call(f, x)?,
            Lowering::ClampedExp { max } => {
                // exp(x > max ? max : x)
                let clamped = self.select_const(FloatCC::GreaterThan, x, max, x);
                self.call(LibmFn::Exp, clamped)?
            }
            Lowering::ProtectedLog { eps } => {
                // log(|x| < eps ? eps : |x|)
                let a = self.b.ins().fabs(x);
                let guarded = self.select_const(FloatCC::LessThan, a, eps, a);
                self.call(LibmFn::Log, guarded)?
            }
            Lowering::Abs => self.b.ins().fabs(x),
            Lowering::ProtectedSqrt => {
                let a = self.b.ins().fabs(x);
                self.b.ins().sqrt(a)
            }
            Lowering::Heaviside => {
                // x > 0 ? 1 : 0 (NaN compares false -> 0)
                let zero = self.b.ins().f64const(0.0);
                let one = self.b.ins().f64const(1.0);
                let cond = self.b.ins().fcmp(FloatCC::GreaterThan, x, zero);
                self.b.ins().select(cond, one, zero)
            }
            Lowering::Add | Lowering::Sub | Lowering::Mul | Lowering::ProtectedDiv { .. } => {
                return Err(JitError::ArityMismatch { lowering: l });
            }
        })
    }

    fn binary(&mut self, l: Lowering, a: Value, b: Value) -> Result<Value, JitError> {
        Ok(match l {
            Lowering::Add => self.b.ins().fadd(a, b),
            Lowering::Sub => self.b.ins().fsub(a, b),
            Lowering::Mul => self.b.ins().fmul(a, b),
            Lowering::ProtectedDiv { eps } => {
                // a / (|b| < eps ? copysign(eps, b) : b)
                let abs = self.b.ins().fabs(b);
                let epsv = self.b.ins().f64const(eps);
                let cond = self.b.ins().fcmp(FloatCC::LessThan, abs, epsv);
                let signed = self.b.ins().fcopysign(epsv, b);
                let d = self.b.ins().select(cond, signed, b);
                self.b.ins().fdiv(a, d)
            }
            _ => return Err(JitError::ArityMismatch { lowering: l }),
        })
    }
}

/// One law to lower and how.
pub(crate) struct LawSource<'a> {
    pub expr: &'a Expr,
    pub layout: &'a InputLayout,
    pub fold_constants: bool,
    pub inline_kernels: bool,
    /// Position in the batch, for error messages.
    pub index: usize,
}

/// Build the body of `func` for `expr`: loads each input at most once, writes output `k` to
/// `outputs[k]`. The caller has checked the layout, but positions are re-checked here.
pub(crate) fn build_function(
    func: &mut ir::Function,
    fctx: &mut FunctionBuilderContext,
    module: &mut dyn Module,
    imports: &mut LibmImports,
    law: LawSource<'_>,
) -> Result<(), JitError> {
    let LawSource {
        expr,
        layout,
        fold_constants,
        inline_kernels,
        index: law,
    } = law;
    let frontend_config = module.target_config();
    let (b, params) = entry(func, fctx);
    let [inputs, outputs] = params[..] else {
        return Err(JitError::Malformed { law });
    };
    // The inputs are never written by a law; outputs are written once each.
    let load_flags = MemFlagsData::trusted().with_readonly();
    let store_flags = MemFlagsData::trusted();

    let mut e = Emitter {
        b,
        module,
        imports,
        refs: Vec::with_capacity(LIBM.len()),
        inline: inline_kernels,
    };
    let mut loaded: Vec<Option<Value>> = vec![None; layout.len()];
    let mut stack: Vec<Operand> = Vec::with_capacity(16);
    for (k, tree) in expr.outputs().iter().enumerate() {
        for node in tree.nodes() {
            match node.kind {
                NodeKind::Const(c) => stack.push(Operand::Const(c)),
                NodeKind::Input(kind, i) => {
                    let pos = layout
                        .position(kind, i as usize)
                        .ok_or_else(|| JitError::layout(law, kind, i, layout))?;
                    let v = match loaded[pos] {
                        Some(v) => v,
                        None => {
                            let v = e.b.ins().load(F64, load_flags, inputs, offset(pos)?);
                            loaded[pos] = Some(v);
                            v
                        }
                    };
                    stack.push(Operand::Val(v));
                }
                NodeKind::Op(op) => {
                    let r = apply(&mut e, &mut stack, op, fold_constants)?;
                    stack.push(r);
                }
            }
        }
        let r = stack.pop().ok_or(JitError::Malformed { law })?;
        if !stack.is_empty() {
            return Err(JitError::Malformed { law });
        }
        let v = e.value(r);
        e.b.ins().store(store_flags, v, outputs, offset(k)?);
    }
    e.b.ins().return_(&[]);
    e.b.finalize(frontend_config);
    Ok(())
}

/// A builder positioned in `func`'s sealed entry block, and that block's parameters (the
/// function's).
fn entry<'a>(
    func: &'a mut ir::Function,
    fctx: &'a mut FunctionBuilderContext,
) -> (FunctionBuilder<'a>, Vec<Value>) {
    let mut b = FunctionBuilder::new(func, fctx);
    let block = b.create_block();
    b.append_block_params_for_function_params(block);
    b.switch_to_block(block);
    b.seal_block(block);
    let params = b.block_params(block).to_vec();
    (b, params)
}

/// Build `func` as the bare kernel `f`: `(x: f64) -> f64`, for testing the translation against
/// the crate on many inputs without the law around it.
pub(crate) fn build_kernel_function(
    func: &mut ir::Function,
    fctx: &mut FunctionBuilderContext,
    module: &mut dyn Module,
    imports: &mut LibmImports,
    f: LibmFn,
    inline_kernels: bool,
) -> Result<(), JitError> {
    let frontend_config = module.target_config();
    let (b, params) = entry(func, fctx);
    let [x] = params[..] else {
        return Err(JitError::Malformed { law: 0 });
    };
    let mut e = Emitter {
        b,
        module,
        imports,
        refs: Vec::with_capacity(1),
        inline: inline_kernels,
    };
    let y = e.call(f, x)?;
    e.b.ins().return_(&[y]);
    e.b.finalize(frontend_config);
    Ok(())
}

fn apply(
    e: &mut Emitter<'_, '_>,
    stack: &mut Vec<Operand>,
    op: Op,
    fold: bool,
) -> Result<Operand, JitError> {
    let l = op.lowering();
    let underflow = || JitError::ArityMismatch { lowering: l };
    if op.arity() == 1 {
        let x = stack.pop().ok_or_else(underflow)?;
        if let (true, Operand::Const(c)) = (fold, x) {
            return Ok(Operand::Const(op.apply1(c)));
        }
        let xv = e.value(x);
        Ok(Operand::Val(e.unary(l, xv)?))
    } else {
        let bo = stack.pop().ok_or_else(underflow)?;
        let ao = stack.pop().ok_or_else(underflow)?;
        if let (true, Operand::Const(a), Operand::Const(b)) = (fold, ao, bo) {
            return Ok(Operand::Const(op.apply2(a, b)));
        }
        let av = e.value(ao);
        let bv = e.value(bo);
        Ok(Operand::Val(e.binary(l, av, bv)?))
    }
}

/// Byte offset of slot `i` of an f64 array, as Cranelift's 32-bit immediate.
fn offset(i: usize) -> Result<i32, JitError> {
    i.checked_mul(8)
        .and_then(|o| i32::try_from(o).ok())
        .ok_or(JitError::TooLarge { slot: i })
}
