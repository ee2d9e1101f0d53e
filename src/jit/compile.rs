//! The compiler (ISA and flags built once), the compiled-law handle and its code-memory owner.
//! A module's code is unmapped with `free_memory` exactly once, when the last handle into it is
//! dropped; nothing here may hand out a pointer that outlives that handle without saying so.

use std::any::Any;
use std::borrow::Borrow;
use std::cell::Cell;
use std::fmt;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use cranelift_codegen::Context;
use cranelift_codegen::ir;
use cranelift_codegen::isa::OwnedTargetIsa;
use cranelift_codegen::settings::{self, Configurable};
use cranelift_codegen::timing;
use cranelift_frontend::FunctionBuilderContext;
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{FuncId, Module, default_libcall_names};

use crate::gp::expr::Expr;
use crate::gp::ops::{LIBM, LibmFn};
use crate::law::{InputLayout, Law};

use super::error::JitError;
use super::lower::{Calls, LawSource, LibmImports, build_function, build_kernel_function};
use super::memory::{CodePool, PooledMemory};

/// The native signature of a compiled law: reads `n_inputs` doubles from `inputs`, writes
/// `n_outputs` doubles to `outputs`. Calling it is `unsafe`: the pointers must be valid for those
/// lengths, must not overlap, and the code must still be mapped (see [`CompiledLaw::raw`]).
pub type LawFn = unsafe extern "C" fn(inputs: *const f64, outputs: *mut f64);

/// Register allocator, the main compile-time/code-quality trade-off.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RegAlloc {
    /// regalloc2's backtracking allocator: better code, slower to compile.
    Backtracking,
    /// regalloc2's single-pass allocator: ~2x faster compiles, a few more spills.
    SinglePass,
}

impl RegAlloc {
    fn setting(self) -> &'static str {
        match self {
            RegAlloc::Backtracking => "backtracking",
            RegAlloc::SinglePass => "single_pass",
        }
    }
}

/// How the compiler is configured. `Default` is what campaigns use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CompilerOptions {
    pub regalloc: RegAlloc,
    /// Run Cranelift's IR verifier (costs ~20 % of compile time). Default: on in debug builds.
    pub verifier: bool,
    /// Fold constant-only subtrees at compile time through the operator table (bit-exact: it is
    /// the interpreter's own computation). Off only to test the lowering of every operator.
    pub fold_constants: bool,
    /// Emit the `libm` kernels inline as IR (`jit::kernels`) instead of calling the crate's
    /// functions. Both give the interpreter's bits. Off by default: measured, the inline
    /// translation (the crate's branches real on the common paths) compiles 10-80x slower and
    /// runs no faster than the calls; with the single-pass allocator every block boundary
    /// spills like a call (docs/kernels.md).
    pub inline_kernels: bool,
    /// Cranelift's mid-end optimiser (`opt_level = speed`: e-graph rewrites, value numbering)
    /// instead of `opt_level = none`. Off by default: the lowering does the exact part of what
    /// the e-graph did for laws (constant folding, value numbering, constant divisors, call-free
    /// subtrees after the calls), so calls are as fast and compiles ~25 % faster
    /// (docs/performance.md, "compile time").
    pub optimize: bool,
    /// Keep Cranelift's per-pass timing (`cranelift_codegen::timing::take_current`) on the
    /// compiling threads. Off by default: each pass then costs no clock reads and no allocation.
    pub pass_timing: bool,
    /// Write each module's code into pages freed modules left (x86_64), instead of a fresh
    /// mapping per module. On by default: ~12 us less per compile here (`jit::memory`).
    pub reuse_code_memory: bool,
}

impl Default for CompilerOptions {
    fn default() -> Self {
        CompilerOptions {
            regalloc: RegAlloc::SinglePass,
            verifier: cfg!(debug_assertions),
            fold_constants: true,
            inline_kernels: false,
            optimize: false,
            pass_timing: false,
            reuse_code_memory: true,
        }
    }
}

/// What compiling a law cost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CompileStats {
    /// Wall time of the whole compile call: for a batch, the batch's time (shared by its laws).
    pub compile_time: Duration,
    /// Time spent generating this law's function (IR build + Cranelift codegen), excluding the
    /// module's setup and finalisation.
    pub function_time: Duration,
    /// Bytes of machine code of this law's function.
    pub code_bytes: usize,
    /// Number of laws in the module this law lives in (1 for [`Compiler::compile`]).
    pub module_laws: usize,
}

/// Owns a finalised module and unmaps its code when dropped.
///
/// `JITModule` is `Send` but not `Sync`; the `Mutex` makes the owner `Sync` so it can sit in an
/// `Arc`. It is never locked: after finalisation nothing touches the module until `Drop`, which
/// has exclusive access anyway.
struct CodeMemory(Mutex<Option<JITModule>>);

impl CodeMemory {
    fn module_mut(&mut self) -> &mut JITModule {
        self.0
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner)
            .as_mut()
            .expect("the module lives until drop")
    }
}

impl Drop for CodeMemory {
    fn drop(&mut self) {
        if let Some(module) = self
            .0
            .get_mut()
            .unwrap_or_else(PoisonError::into_inner)
            .take()
        {
            // SAFETY: every pointer into this module is held by a `CompiledLaw` that also holds
            // this owner (via `Arc`); the last of them is being dropped, so no code of the module
            // can run or be called again. `raw()` documents that its pointer dies with the handle.
            unsafe { module.free_memory() };
        }
    }
}

/// A compiled law: an owned, cheaply clonable handle to native code implementing [`Law`].
/// The code is freed when the last handle into its module (clones and batch siblings) is dropped.
#[derive(Clone)]
pub struct CompiledLaw {
    func: LawFn,
    n_inputs: usize,
    n_outputs: usize,
    stats: CompileStats,
    _code: Arc<CodeMemory>,
}

impl CompiledLaw {
    /// The native function, for callers that cannot afford [`Law::eval`]'s slice checks.
    ///
    /// Lifetime rule: the pointer is valid only while this `CompiledLaw` (or a clone of it, or
    /// another law compiled in the same batch) is alive — keep the handle next to the pointer and
    /// drop it only once no thread can call the pointer any more. Calling it requires `inputs`
    /// to point at [`Law::n_inputs`] readable doubles and `outputs` at [`Law::n_outputs`]
    /// writable doubles, not overlapping. It allocates nothing, takes no lock and is callable
    /// from any thread.
    pub fn raw(&self) -> LawFn {
        self.func
    }

    pub fn stats(&self) -> &CompileStats {
        &self.stats
    }

    /// Whether `self` and `other` live in the same module (and so free their code together).
    pub fn same_module(&self, other: &CompiledLaw) -> bool {
        Arc::ptr_eq(&self._code, &other._code)
    }
}

/// One `libm` kernel compiled alone as `extern "C" fn(f64) -> f64`, exactly as it is emitted
/// inside laws: for testing the translation against the crate on millions of inputs.
#[derive(Clone)]
pub struct CompiledKernel {
    func: extern "C" fn(f64) -> f64,
    _code: Arc<CodeMemory>,
}

impl CompiledKernel {
    #[inline]
    pub fn call(&self, x: f64) -> f64 {
        (self.func)(x)
    }
}

impl fmt::Debug for CompiledKernel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CompiledKernel")
            .field("func", &(self.func as *const u8))
            .finish()
    }
}

impl fmt::Debug for CompiledLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CompiledLaw")
            .field("func", &(self.func as *const u8))
            .field("n_inputs", &self.n_inputs)
            .field("n_outputs", &self.n_outputs)
            .field("stats", &self.stats)
            .finish()
    }
}

impl Law for CompiledLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    #[inline]
    fn eval(&self, inputs: &[f64], outputs: &mut [f64]) {
        assert!(
            inputs.len() >= self.n_inputs && outputs.len() >= self.n_outputs,
            "law needs {} inputs and {} outputs, got {} and {}",
            self.n_inputs,
            self.n_outputs,
            inputs.len(),
            outputs.len()
        );
        // SAFETY: lengths checked above; `&[f64]` and `&mut [f64]` cannot overlap; `self._code`
        // keeps the code mapped for the duration of the call.
        unsafe { (self.func)(inputs.as_ptr(), outputs.as_mut_ptr()) }
    }
}

/// The host's ISA with the flags of `options`; `pic` for code that goes into a shared library
/// (`jit::emit_object`), not for the JIT.
pub(crate) fn host_isa(options: &CompilerOptions, pic: bool) -> Result<OwnedTargetIsa, JitError> {
    let mut flags = settings::builder();
    flags.set("opt_level", if options.optimize { "speed" } else { "none" })?;
    flags.set("is_pic", if pic { "true" } else { "false" })?;
    // Absolute calls (libm may be far from the code).
    flags.set("use_colocated_libcalls", "false")?;
    flags.set(
        "enable_verifier",
        if options.verifier { "true" } else { "false" },
    )?;
    flags.set("regalloc_algorithm", options.regalloc.setting())?;
    // Nothing ever unwinds through a law (libm does not throw), so skip unwind tables.
    flags.set("unwind_info", "false")?;
    cranelift_native::builder()
        .map_err(|m| JitError::Host(m.to_string()))?
        .finish(settings::Flags::new(flags))
        .map_err(|e| JitError::Host(e.to_string()))
}

/// A pass profiler that measures nothing: Cranelift's default one reads the clock twice and
/// allocates a token per pass.
struct NoPassTiming;

impl timing::Profiler for NoPassTiming {
    fn start_pass(&self, _pass: timing::Pass) -> Box<dyn Any> {
        // A zero-sized box does not allocate.
        Box::new(())
    }
}

thread_local! {
    /// Whether this thread's Cranelift profiler is [`NoPassTiming`].
    static NO_PASS_TIMING: Cell<bool> = const { Cell::new(false) };
}

/// Install the pass profiler `timing` asks for on this thread, if it is not already there.
fn set_pass_timing(timing: bool) {
    NO_PASS_TIMING.with(|quiet| {
        if quiet.get() == timing {
            quiet.set(!timing);
            let profiler: Box<dyn timing::Profiler> = if timing {
                Box::new(timing::DefaultProfiler)
            } else {
                Box::new(NoPassTiming)
            };
            drop(timing::set_thread_profiler(profiler));
        }
    });
}

/// Compiles expressions to native code. Build it once (ISA detection and flag parsing happen
/// here) and share it: it is `Send + Sync`, and compiles on several threads at once.
pub struct Compiler {
    isa: OwnedTargetIsa,
    options: CompilerOptions,
    /// Cranelift contexts kept warm between compiles (their buffers stay allocated); one per
    /// concurrently compiling thread at most. Boxed: a `Context` is ~7 kB, moved in and out of
    /// this list at every compile.
    scratch: Mutex<Vec<Box<Scratch>>>,
    /// Pages of freed modules, for the next ones (`reuse_code_memory`).
    code_pool: Arc<CodePool>,
}

struct Scratch {
    ctx: Context,
    fctx: FunctionBuilderContext,
}

impl fmt::Debug for Compiler {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Compiler")
            .field("isa", &self.isa.name())
            .field("options", &self.options)
            .finish()
    }
}

impl Compiler {
    /// A compiler with the default options (opt_level none, single-pass register allocation).
    pub fn new() -> Result<Compiler, JitError> {
        Compiler::with_options(CompilerOptions::default())
    }

    pub fn with_options(options: CompilerOptions) -> Result<Compiler, JitError> {
        // JITModule requires non-PIC code.
        let isa = host_isa(&options, false)?;
        Ok(Compiler {
            isa,
            options,
            scratch: Mutex::new(Vec::new()),
            code_pool: Arc::new(CodePool::default()),
        })
    }

    pub fn options(&self) -> &CompilerOptions {
        &self.options
    }

    /// A module; `imports` when its code calls the kernels by name (the inline kernels' rare
    /// paths, `compile_kernel`) rather than by address.
    fn new_module(&self, imports: bool) -> CodeMemory {
        let mut builder = JITBuilder::with_isa(self.isa.clone(), default_libcall_names());
        if imports {
            for f in LIBM {
                builder.symbol(f.symbol(), f.function() as *const u8);
            }
        }
        if self.options.reuse_code_memory && cfg!(target_arch = "x86_64") {
            builder.memory_provider(Box::new(PooledMemory::new(Arc::clone(&self.code_pool))));
        }
        CodeMemory(Mutex::new(Some(JITModule::new(builder))))
    }

    /// Compile the bare kernel `f` (inline or called, as the options say) into a module of its
    /// own.
    pub fn compile_kernel(&self, f: LibmFn) -> Result<CompiledKernel, JitError> {
        // An error drops `code`, which frees whatever was already emitted.
        let mut code = self.new_module(true);
        let module = code.module_mut();
        let mut signature = module.make_signature();
        signature.params.push(ir::AbiParam::new(ir::types::F64));
        signature.returns.push(ir::AbiParam::new(ir::types::F64));
        let mut imports = LibmImports::new(module);
        let mut ctx = module.make_context();
        let mut fctx = FunctionBuilderContext::new();
        let id = module
            .declare_anonymous_function(&signature)
            .map_err(JitError::module)?;
        ctx.func.signature = signature;
        ctx.func.name = ir::UserFuncName::user(0, id.as_u32());
        build_kernel_function(
            &mut ctx.func,
            &mut fctx,
            module,
            &mut imports,
            f,
            self.options.inline_kernels,
        )?;
        module
            .define_function(id, &mut ctx)
            .map_err(JitError::module)?;
        module.finalize_definitions().map_err(JitError::module)?;
        let ptr = module.get_finalized_function(id);
        Ok(CompiledKernel {
            // SAFETY: `ptr` is a finalised function of `code` defined with the signature
            // `(f64) -> f64` in the platform's default C calling convention; `code` is kept alive
            // by the returned handle.
            func: unsafe { std::mem::transmute::<*const u8, extern "C" fn(f64) -> f64>(ptr) },
            _code: Arc::new(code),
        })
    }

    /// Compile one law into a module of its own.
    pub fn compile(&self, expr: &Expr, layout: &InputLayout) -> Result<CompiledLaw, JitError> {
        let mut laws = self.compile_batch(std::slice::from_ref(expr), layout)?;
        laws.pop().ok_or(JitError::Malformed { law: 0 })
    }

    /// Compile several laws into one module (one mapping, one finalisation): faster per law and
    /// fewer pages. The code is freed when the last of the returned laws is dropped. Takes
    /// `&[Expr]` or `&[&Expr]`; the result is in the same order.
    pub fn compile_batch<E: Borrow<Expr>>(
        &self,
        exprs: &[E],
        layout: &InputLayout,
    ) -> Result<Vec<CompiledLaw>, JitError> {
        let start = Instant::now();
        if exprs.is_empty() {
            return Ok(Vec::new());
        }
        for (law, e) in exprs.iter().enumerate() {
            e.borrow()
                .check_layout(layout)
                .map_err(|(kind, i)| JitError::layout(law, kind, i, layout))?;
        }

        set_pass_timing(self.options.pass_timing);
        // From here on an error drops `code`, which frees whatever was already emitted.
        let mut code = self.new_module(self.options.inline_kernels);
        let module = code.module_mut();

        let ptr_type = module.target_config().pointer_type();
        let mut signature = module.make_signature();
        signature.params.push(ir::AbiParam::new(ptr_type));
        signature.params.push(ir::AbiParam::new(ptr_type));

        let mut imports = LibmImports::new(module);
        let mut scratch = self
            .scratch
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pop()
            .unwrap_or_else(|| {
                Box::new(Scratch {
                    ctx: module.make_context(),
                    fctx: FunctionBuilderContext::new(),
                })
            });
        module.clear_context(&mut scratch.ctx);
        let Scratch { ctx, fctx } = &mut *scratch;
        let mut defined: Vec<(FuncId, Duration, usize)> = Vec::with_capacity(exprs.len());
        for (law, expr) in exprs.iter().enumerate() {
            let expr = expr.borrow();
            let t = Instant::now();
            let id = module
                .declare_anonymous_function(&signature)
                .map_err(JitError::module)?;
            ctx.func.signature = signature.clone();
            ctx.func.name = ir::UserFuncName::user(0, id.as_u32());
            build_function(
                &mut ctx.func,
                fctx,
                module,
                &mut imports,
                LawSource {
                    expr,
                    layout,
                    fold_constants: self.options.fold_constants,
                    inline_kernels: self.options.inline_kernels,
                    calls: Calls::Direct,
                    index: law,
                },
            )?;
            module.define_function(id, ctx).map_err(JitError::module)?;
            let bytes = ctx
                .compiled_code()
                .map_or(0, |c| c.code_info().total_size as usize);
            module.clear_context(ctx);
            defined.push((id, t.elapsed(), bytes));
        }
        self.scratch
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(scratch);
        module.finalize_definitions().map_err(JitError::module)?;
        let pointers: Vec<*const u8> = defined
            .iter()
            .map(|&(id, _, _)| module.get_finalized_function(id))
            .collect();

        let code = Arc::new(code);
        let compile_time = start.elapsed();
        let n_inputs = layout.len();
        Ok(exprs
            .iter()
            .zip(defined)
            .zip(pointers)
            .map(
                |((expr, (_, function_time, code_bytes)), ptr)| CompiledLaw {
                    // SAFETY: `ptr` is a finalised function of `code` defined with the signature
                    // `(ptr, ptr) -> ()` in the platform's default C calling convention.
                    func: unsafe { std::mem::transmute::<*const u8, LawFn>(ptr) },
                    n_inputs,
                    n_outputs: expr.borrow().n_outputs(),
                    stats: CompileStats {
                        compile_time,
                        function_time,
                        code_bytes,
                        module_laws: exprs.len(),
                    },
                    _code: Arc::clone(&code),
                },
            )
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::interp::Interpreter;

    fn both(s: &str, inputs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let e = Expr::parse(s).unwrap();
        let layout = e.required_layout();
        let jit = Compiler::new().unwrap().compile(&e, &layout).unwrap();
        let interp = Interpreter::new(&e, &layout).unwrap();
        let mut a = vec![0.0; e.n_outputs()];
        let mut b = vec![0.0; e.n_outputs()];
        jit.eval(inputs, &mut a);
        interp.eval(inputs, &mut b);
        (a, b)
    }

    #[test]
    fn compiles_protected_operators_like_the_interpreter() {
        let (j, i) = both(
            "(root (/ S0 S1) (log S1) (exp S0) (heaviside S1) (sqrt S1) (abs S1) (tanh S0))",
            &[800.0, -0.0],
        );
        assert_eq!(j.len(), 7);
        for (a, b) in j.iter().zip(&i) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(j[0], -800_000.0); // 800 / copysign(1e-3, -0)
        assert_eq!(j[1], 1e-3f64.ln());
    }

    #[test]
    fn batch_laws_share_one_module_and_report_stats() {
        let c = Compiler::new().unwrap();
        let exprs: Vec<Expr> = ["(+ S0 1)", "(sin S0)", "(* S0 S0)"]
            .iter()
            .map(|s| Expr::parse(s).unwrap())
            .collect();
        let laws = c.compile_batch(&exprs, &InputLayout::sensors(1)).unwrap();
        assert_eq!(laws.len(), 3);
        let refs: Vec<&Expr> = exprs.iter().rev().collect();
        let reversed = c.compile_batch(&refs, &InputLayout::sensors(1)).unwrap();
        assert_eq!(reversed[0].stats().code_bytes, laws[2].stats().code_bytes);
        assert!(laws[0].same_module(&laws[2]));
        assert!(laws.iter().all(|l| l.stats().code_bytes > 0));
        assert!(laws.iter().all(|l| l.stats().module_laws == 3));
        let mut out = [0.0];
        laws[2].eval(&[3.0], &mut out);
        assert_eq!(out[0], 9.0);
        // A clone outlives its siblings and keeps the code mapped.
        let keep = laws[1].clone();
        drop(laws);
        keep.eval(&[0.5], &mut out);
        assert_eq!(out[0], 0.5f64.sin());
    }

    #[test]
    fn layout_errors_name_the_law_and_input() {
        let c = Compiler::new().unwrap();
        let exprs = vec![Expr::parse("S0").unwrap(), Expr::parse("H1").unwrap()];
        let err = c
            .compile_batch(&exprs, &InputLayout::sensors(1))
            .unwrap_err();
        match err {
            JitError::Layout { law, source } => {
                assert_eq!(law, 1);
                assert_eq!(source.letter, 'H');
                assert_eq!(source.index, 1);
            }
            other => panic!("unexpected {other}"),
        }
        assert!(
            c.compile_batch::<Expr>(&[], &InputLayout::sensors(1))
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn the_lowerings_rewrites_keep_the_bits() {
        // Repeated subtrees and divisors (value numbering), constant divisors at and around the
        // guard's threshold (decided at compile time), call-free subtrees beside calls (emitted
        // after them), at both opt levels and with folding off.
        let laws = [
            "(+ (sin S0) (sin S0))",
            "(* (/ S0 S1) (/ S2 S1))",
            "(root (/ S0 1e-3) (/ S0 -1e-3) (/ S0 9.999e-4) (/ S0 -9.999e-4) (/ S0 0) (/ S0 -0))",
            "(- (* (+ S0 S1) (- S2 0.5)) (tanh (exp (cos S1))))",
            "(/ (log (* S0 S2)) (+ (sin (* S0 S2)) (* S0 S2)))",
            "(root (sin S0) (* (sin S0) S1) (/ S1 (sin S0)))",
        ];
        let inputs = [
            [0.5, -0.25, 1e-4],
            [-0.0, 0.0, 9.999e-4],
            [710.0, -1e300, f64::NAN],
            [1e-310, f64::INFINITY, -1.0],
        ];
        for options in [
            CompilerOptions::default(),
            CompilerOptions {
                optimize: true,
                ..CompilerOptions::default()
            },
            CompilerOptions {
                fold_constants: false,
                ..CompilerOptions::default()
            },
        ] {
            let c = Compiler::with_options(options).unwrap();
            for s in laws {
                let e = Expr::parse(s).unwrap();
                let layout = InputLayout::sensors(3);
                let law = c.compile(&e, &layout).unwrap();
                let interp = Interpreter::new(&e, &layout).unwrap();
                for x in &inputs {
                    let mut a = vec![0.0; e.n_outputs()];
                    let mut b = vec![0.0; e.n_outputs()];
                    law.eval(x, &mut a);
                    interp.eval(x, &mut b);
                    for (p, q) in a.iter().zip(&b) {
                        assert!(
                            p.to_bits() == q.to_bits() || (p.is_nan() && q.is_nan()),
                            "{s} at {x:?} ({options:?}): {p} vs {q}"
                        );
                    }
                }
            }
        }
        // Value numbering did happen: the repeated call is emitted once.
        let c = Compiler::new().unwrap();
        let bytes = |s: &str| {
            c.compile(&Expr::parse(s).unwrap(), &InputLayout::sensors(2))
                .unwrap()
                .stats()
                .code_bytes
        };
        assert!(bytes("(+ (sin S0) (sin S0))") < bytes("(+ (sin S0) (sin S1))"));
    }

    #[test]
    fn freed_code_memory_is_reused_and_stays_correct() {
        let c = Compiler::new().unwrap();
        let layout = InputLayout::sensors(2);
        let a = Expr::parse("(+ S0 S1)").unwrap();
        let b = Expr::parse("(* (sin S0) S1)").unwrap();
        let first = c.compile(&a, &layout).unwrap();
        let address = first.raw() as usize;
        drop(first);
        // The next module writes into the pages the freed one left (x86_64), and runs.
        let second = c.compile(&b, &layout).unwrap();
        if cfg!(target_arch = "x86_64") {
            assert_eq!(second.raw() as usize, address);
        }
        let mut out = [0.0];
        second.eval(&[0.5, 2.0], &mut out);
        assert_eq!(out[0], libm::sin(0.5) * 2.0);
        // A batch larger than one region, and laws kept while others are freed.
        let exprs: Vec<Expr> = (0..400)
            .map(|i| Expr::parse(&format!("(+ (* S0 {}) (sin S1))", i as f64 * 0.01)).unwrap())
            .collect();
        let batch = c.compile_batch(&exprs, &layout).unwrap();
        let keep = batch[399].clone();
        drop(batch);
        let again = c.compile_batch(&exprs[..10], &layout).unwrap();
        for (i, law) in again.iter().enumerate().chain([(399, &keep)]) {
            law.eval(&[1.5, -0.5], &mut out);
            assert_eq!(out[0], 1.5 * (i as f64 * 0.01) + libm::sin(-0.5), "law {i}");
        }
    }

    #[test]
    fn very_deep_and_wide_laws_compile() {
        use crate::gp::expr::{NodeKind, Tree};
        use crate::gp::ops::Op;
        use crate::law::InputKind;
        // Right-leaning chains keep every left operand live at once (register pressure, spills);
        // left-leaning ones are deep. Both far beyond anything GP makes.
        let s0 = Tree::leaf(NodeKind::Input(InputKind::Sensor, 0));
        let s1 = Tree::leaf(NodeKind::Input(InputKind::Sensor, 1));
        let (mut right, mut left) = (s0.clone(), s0.clone());
        for i in 0..3000 {
            let op = [Op::Add, Op::Mul, Op::Div, Op::Sub][i % 4];
            // Distinct left operands, so common-subexpression elimination cannot merge them.
            let c = Tree::leaf(NodeKind::Const(1.0 + i as f64 * 1e-3));
            let pending = Tree::apply(Op::Mul, &[&s1, &c]);
            right = Tree::apply(op, &[&pending, &Tree::apply(Op::Sin, &[&right])]);
            left = Tree::apply(op, &[&left, &s1]);
        }
        let e = Expr::new(vec![right, left]);
        let layout = InputLayout::sensors(2);
        let law = Compiler::new().unwrap().compile(&e, &layout).unwrap();
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        law.eval(&[0.3, 0.9], &mut a);
        Interpreter::new(&e, &layout)
            .unwrap()
            .eval(&[0.3, 0.9], &mut b);
        assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    }

    #[test]
    fn flags_are_the_documented_ones() {
        let c = Compiler::new().unwrap();
        let f = c.isa.flags();
        assert!(!f.is_pic());
        assert!(!f.use_colocated_libcalls());
        assert_eq!(f.opt_level(), settings::OptLevel::None);
        assert_eq!(f.enable_verifier(), cfg!(debug_assertions));
        assert_eq!(
            f.regalloc_algorithm(),
            settings::RegallocAlgorithm::SinglePass
        );
        let optimised = Compiler::with_options(CompilerOptions {
            optimize: true,
            ..CompilerOptions::default()
        })
        .unwrap();
        assert_eq!(optimised.isa.flags().opt_level(), settings::OptLevel::Speed);
    }

    #[test]
    fn generated_ir_passes_the_verifier() {
        // Release builds skip the verifier; run it here over every operator, unfolded, MIMO.
        for inline_kernels in [false, true] {
            verifier_run(CompilerOptions {
                verifier: true,
                fold_constants: false,
                inline_kernels,
                ..CompilerOptions::default()
            });
        }
    }

    fn verifier_run(options: CompilerOptions) {
        use crate::gp::ops::ALL_OPS;
        use crate::jit::sample::LawSampler;
        use rand::SeedableRng;
        let c = Compiler::with_options(options).unwrap();
        let mut sampler = LawSampler::new(&ALL_OPS, 2);
        sampler.layout.harmonics = 1;
        sampler.layout.last_actuation = 2;
        sampler.layout.filtered = 2;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let exprs: Vec<Expr> = (0..60)
            .map(|i| sampler.expr(&mut rng, 5 + i, 1 + i % 3))
            .collect();
        let laws = c.compile_batch(&exprs, &sampler.layout).unwrap();
        let x = [0.5, -0.25, 1e-4, 0.0, -0.0, 710.0, -1e300];
        for (e, law) in exprs.iter().zip(&laws) {
            let mut a = vec![0.0; e.n_outputs()];
            let mut b = vec![0.0; e.n_outputs()];
            law.eval(&x, &mut a);
            Interpreter::new(e, &sampler.layout)
                .unwrap()
                .eval(&x, &mut b);
            for (p, q) in a.iter().zip(&b) {
                assert!(
                    p.to_bits() == q.to_bits() || (p.is_nan() && q.is_nan()),
                    "{e}"
                );
            }
        }
    }

    #[test]
    fn compiled_laws_are_send_sync_and_callable_from_threads() {
        fn assert_send_sync<T: Send + Sync>() {}
        fn assert_clone<T: Clone>() {}
        assert_send_sync::<CompiledLaw>();
        assert_clone::<CompiledLaw>();
        assert_send_sync::<Compiler>();
        let c = Compiler::new().unwrap();
        let law = c
            .compile(&Expr::parse("(- S1 S0)").unwrap(), &InputLayout::sensors(2))
            .unwrap();
        let handles: Vec<_> = (0..2)
            .map(|k| {
                let l = law.clone();
                std::thread::spawn(move || {
                    let mut out = [0.0];
                    l.eval(&[k as f64, 10.0], &mut out);
                    out[0]
                })
            })
            .collect();
        let r: Vec<f64> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        assert_eq!(r, vec![10.0, 9.0]);
    }
}
