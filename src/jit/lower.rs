//! Lowering of one expression to one Cranelift function `(inputs: *const f64, outputs: *mut f64)`.
//! Every operator is translated from its [`Lowering`] in `gp::ops` into exactly the float
//! operations the interpreter executes, in the same order; protected operators become
//! compare+select (never `fmin`/`fmax`); the `libm` kernels are emitted inline by
//! [`super::kernels`] (or called, when the options say so). Subtrees made only of constants are folded at compile time
//! by calling the operator table itself ([`Op::apply1`]/[`Op::apply2`]) — the very computation the
//! interpreter performs at run time, so the result is the same double.

use cranelift_codegen::ir::condcodes::FloatCC;
use cranelift_codegen::ir::{self, FuncRef, InstBuilder, MemFlagsData, SigRef, Value, types::F64};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use cranelift_module::{FuncId, Linkage, Module};

use crate::gp::expr::{Expr, Node, NodeKind};
use crate::gp::ops::{LIBM, LibmFn, Lowering, Op, protected_divisor};
use crate::law::{InputKind, InputLayout};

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

impl Operand {
    /// Identity for value numbering: a constant by its bits, a value by its number.
    fn key(self) -> Key {
        match self {
            Operand::Const(c) => Key::Const(c.to_bits()),
            Operand::Val(v) => Key::Val(v),
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Key {
    Const(u64),
    Val(Value),
    None,
}

/// How called kernels are reached.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Calls {
    /// Through module imports, resolved by symbol at finalisation (object files).
    Imported,
    /// Through the function's address as a constant (`call_indirect`): no import, no
    /// relocation, no symbol lookup. Only for code that runs in this process (the JIT).
    Direct,
}

struct Emitter<'a, 'b> {
    b: FunctionBuilder<'b>,
    module: &'a mut dyn Module,
    imports: &'a mut LibmImports,
    /// Functions imported into the current function (at most one reference each).
    refs: Vec<(LibmFn, FuncRef)>,
    /// Emit the kernels inline (else call the crate's functions).
    inline: bool,
    calls: Calls,
    /// The kernels' signature in this function, for direct calls.
    kernel_sig: Option<SigRef>,
    /// Value numbering: every operator applied to the same operands (constants by bits) is
    /// emitted once. Exact: each operator, kernels included, is a pure function of its operands,
    /// so a second occurrence computes the very same double. A short list searched linearly
    /// (cheaper than hashing at GP sizes), bounded so huge laws stay linear.
    memo: Vec<(MemoKey, Value)>,
}

type MemoKey = (Op, Key, Key);

/// Operations value numbering remembers per function.
const MEMO_LEN: usize = 256;

impl Emitter<'_, '_> {
    fn recall(&self, key: &MemoKey) -> Option<Value> {
        self.memo.iter().find(|(k, _)| k == key).map(|&(_, v)| v)
    }

    fn remember(&mut self, key: MemoKey, v: Value) {
        if self.memo.len() < MEMO_LEN {
            self.memo.push((key, v));
        }
    }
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
        let call = match self.calls {
            Calls::Imported => {
                let fref = self.func_ref(f)?;
                self.b.ins().call(fref, &[x])
            }
            Calls::Direct => {
                let sig = match self.kernel_sig {
                    Some(s) => s,
                    None => {
                        let s = self.b.import_signature(self.imports.signature.clone());
                        self.kernel_sig = Some(s);
                        s
                    }
                };
                let ptr = self.module.target_config().pointer_type();
                // The address of a function of this binary: valid as long as the process.
                let callee = self.b.ins().iconst(ptr, f.function() as usize as i64);
                self.b.ins().call_indirect(sig, callee, &[x])
            }
        };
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

    /// `|b| < eps ? copysign(eps, b) : b`, once per divisor value (laws divide by the same
    /// input or subtree often).
    fn divisor(&mut self, eps: f64, b: Value) -> Value {
        let key = (Op::Div, Key::None, Key::Val(b));
        if let Some(d) = self.recall(&key) {
            return d;
        }
        let abs = self.b.ins().fabs(b);
        let epsv = self.b.ins().f64const(eps);
        let cond = self.b.ins().fcmp(FloatCC::LessThan, abs, epsv);
        let signed = self.b.ins().fcopysign(epsv, b);
        let d = self.b.ins().select(cond, signed, b);
        self.remember(key, d);
        d
    }

    fn binary(&mut self, l: Lowering, a: Value, b: Value) -> Result<Value, JitError> {
        Ok(match l {
            Lowering::Add => self.b.ins().fadd(a, b),
            Lowering::Sub => self.b.ins().fsub(a, b),
            Lowering::Mul => self.b.ins().fmul(a, b),
            Lowering::ProtectedDiv { eps } => {
                let d = self.divisor(eps, b);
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
    pub calls: Calls,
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
        calls,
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
        calls,
        kernel_sig: None,
        memo: Vec::new(),
    };
    let mut leaves = Leaves {
        inputs,
        flags: load_flags,
        loaded: vec![None; layout.len()],
        layout,
        law,
    };
    let mut stack: Vec<Operand> = Vec::with_capacity(16);
    let mut pending: Vec<Pending> = Vec::with_capacity(16);
    for (k, tree) in expr.outputs().iter().enumerate() {
        let nodes = tree.nodes();
        // Subtrees without a kernel call are emitted where their value is used, after the
        // calls of their sibling: so their values are not live across those calls (which
        // clobber every float register: a spill and a reload each). Independent subtrees
        // compute the same doubles in any order, so this changes no bit.
        let pure = call_free(nodes, fold_constants);
        for (i, node) in nodes.iter().enumerate() {
            if pure[i] {
                let arity = node.kind.arity();
                pending.truncate(pending.len().saturating_sub(arity));
                pending.push(Pending::Lazy(i));
                continue;
            }
            let NodeKind::Op(op) = node.kind else {
                return Err(JitError::Malformed { law });
            };
            let arity = op.arity();
            if pending.len() < arity {
                return Err(JitError::Malformed { law });
            }
            for p in pending.split_off(pending.len() - arity) {
                let o = match p {
                    Pending::Ready(o) => o,
                    Pending::Lazy(j) => eager(&mut e, &mut leaves, nodes, j, fold_constants)?,
                };
                stack.push(o);
            }
            let r = apply(&mut e, &mut stack, op, fold_constants)?;
            pending.push(Pending::Ready(r));
        }
        let r = match pending.pop() {
            Some(Pending::Ready(o)) => o,
            Some(Pending::Lazy(j)) => eager(&mut e, &mut leaves, nodes, j, fold_constants)?,
            None => return Err(JitError::Malformed { law }),
        };
        if !pending.is_empty() || !stack.is_empty() {
            return Err(JitError::Malformed { law });
        }
        let v = e.value(r);
        e.b.ins().store(store_flags, v, outputs, offset(k)?);
    }
    e.b.ins().return_(&[]);
    e.b.finalize(frontend_config);
    Ok(())
}

/// An operand of an operator whose subtree calls a kernel: emitted, or a call-free subtree (by
/// its root's index) not emitted yet.
#[derive(Clone, Copy)]
enum Pending {
    Ready(Operand),
    Lazy(usize),
}

/// Whether each node's subtree calls no kernel (constant subtrees fold to no call).
fn call_free(nodes: &[Node], fold: bool) -> Vec<bool> {
    // (call-free, constants only) of the subtrees waiting for their parent.
    let mut stack: Vec<(bool, bool)> = Vec::with_capacity(16);
    let mut out = Vec::with_capacity(nodes.len());
    for node in nodes {
        let (free, constant) = match node.kind {
            NodeKind::Const(_) => (true, true),
            NodeKind::Input(..) => (true, false),
            NodeKind::Op(op) => {
                let children = stack.split_off(stack.len().saturating_sub(op.arity()));
                let constant = children.iter().all(|c| c.1);
                let free =
                    (fold && constant) || (op.libm().is_none() && children.iter().all(|c| c.0));
                (free, constant)
            }
        };
        stack.push((free, constant));
        out.push(free);
    }
    out
}

/// Input loads of one function: each input loaded at most once.
struct Leaves<'l> {
    inputs: Value,
    flags: MemFlagsData,
    loaded: Vec<Option<Value>>,
    layout: &'l InputLayout,
    law: usize,
}

impl Leaves<'_> {
    fn input(
        &mut self,
        e: &mut Emitter<'_, '_>,
        kind: InputKind,
        i: u16,
    ) -> Result<Value, JitError> {
        let pos = self
            .layout
            .position(kind, i as usize)
            .ok_or_else(|| JitError::layout(self.law, kind, i, self.layout))?;
        Ok(match self.loaded[pos] {
            Some(v) => v,
            None => {
                let v = e.b.ins().load(F64, self.flags, self.inputs, offset(pos)?);
                self.loaded[pos] = Some(v);
                v
            }
        })
    }
}

/// Emit the subtree rooted at `root` now, in postfix order.
fn eager(
    e: &mut Emitter<'_, '_>,
    leaves: &mut Leaves<'_>,
    nodes: &[Node],
    root: usize,
    fold: bool,
) -> Result<Operand, JitError> {
    let mut stack: Vec<Operand> = Vec::with_capacity(8);
    let start = root + 1 - nodes[root].size as usize;
    for node in &nodes[start..=root] {
        match node.kind {
            NodeKind::Const(c) => stack.push(Operand::Const(c)),
            NodeKind::Input(kind, i) => stack.push(Operand::Val(leaves.input(e, kind, i)?)),
            NodeKind::Op(op) => {
                let r = apply(e, &mut stack, op, fold)?;
                stack.push(r);
            }
        }
    }
    match (stack.pop(), stack.is_empty()) {
        (Some(o), true) => Ok(o),
        _ => Err(JitError::Malformed { law: leaves.law }),
    }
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
        calls: Calls::Imported,
        kernel_sig: None,
        memo: Vec::new(),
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
        let key = (op, x.key(), Key::None);
        if let Some(v) = e.recall(&key) {
            return Ok(Operand::Val(v));
        }
        let xv = e.value(x);
        let v = e.unary(l, xv)?;
        e.remember(key, v);
        Ok(Operand::Val(v))
    } else {
        let bo = stack.pop().ok_or_else(underflow)?;
        let ao = stack.pop().ok_or_else(underflow)?;
        if let (true, Operand::Const(a), Operand::Const(b)) = (fold, ao, bo) {
            return Ok(Operand::Const(op.apply2(a, b)));
        }
        let key = (op, ao.key(), bo.key());
        if let Some(v) = e.recall(&key) {
            return Ok(Operand::Val(v));
        }
        let v = match (fold, l, bo) {
            // The guard depends on the divisor alone: with a constant divisor it is decided
            // here, by the interpreter's own function, and one division remains.
            (true, Lowering::ProtectedDiv { eps }, Operand::Const(b)) => {
                let av = e.value(ao);
                let d = e.b.ins().f64const(protected_divisor(eps, b));
                e.b.ins().fdiv(av, d)
            }
            _ => {
                let av = e.value(ao);
                let bv = e.value(bo);
                e.binary(l, av, bv)?
            }
        };
        e.remember(key, v);
        Ok(Operand::Val(v))
    }
}

/// Byte offset of slot `i` of an f64 array, as Cranelift's 32-bit immediate.
fn offset(i: usize) -> Result<i32, JitError> {
    i.checked_mul(8)
        .and_then(|o| i32::try_from(o).ok())
        .ok_or(JitError::TooLarge { slot: i })
}
