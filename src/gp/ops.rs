//! THE operator table: arity, LISP name, infix form and protected semantics of every operator,
//! written once. The interpreter calls [`Op::apply1`]/[`Op::apply2`]; the JIT emits the same float
//! operations in the same order from [`Op::lowering`]. The transcendental kernels are the pure-Rust
//! `libm` crate's ([`LibmFn`]), never the platform's C library, so results are the same on every
//! machine; the JIT calls those very functions (or, as an option, inlines an operation-for-
//! operation translation of them).
//! Printers and the simplifier read names and algebraic properties from here. Nothing here may
//! allocate.

use std::fmt;

/// `div(a, b) = a / (|b| < DIV_EPS ? copysign(DIV_EPS, b) : b)`.
pub const DIV_EPS: f64 = 1e-3;
/// `log(x) = ln(max(|x|, LOG_EPS))`, written as compare+select so NaN stays NaN.
pub const LOG_EPS: f64 = 1e-3;
/// `exp(x) = exp(min(x, EXP_MAX))`, written as compare+select so NaN stays NaN.
pub const EXP_MAX: f64 = 700.0;

// The out-of-line entry points the JIT calls (every kernel call by default; with inline kernels
// only their rare inputs): the crate's functions behind the C calling convention.
extern "C" fn libm_sin(x: f64) -> f64 {
    libm::sin(x)
}
extern "C" fn libm_cos(x: f64) -> f64 {
    libm::cos(x)
}
extern "C" fn libm_exp(x: f64) -> f64 {
    libm::exp(x)
}
extern "C" fn libm_log(x: f64) -> f64 {
    libm::log(x)
}
extern "C" fn libm_tanh(x: f64) -> f64 {
    libm::tanh(x)
}

/// A kernel of the `libm` crate: the interpreter and the JIT call it (the JIT may inline its
/// translation instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LibmFn {
    Sin,
    Cos,
    Exp,
    Log,
    Tanh,
}

/// Every kernel.
pub const LIBM: [LibmFn; 5] = [
    LibmFn::Sin,
    LibmFn::Cos,
    LibmFn::Exp,
    LibmFn::Log,
    LibmFn::Tanh,
];

impl LibmFn {
    /// The name the JIT registers the crate function's C entry point under.
    pub fn symbol(self) -> &'static str {
        match self {
            LibmFn::Sin => "mlc_libm_sin",
            LibmFn::Cos => "mlc_libm_cos",
            LibmFn::Exp => "mlc_libm_exp",
            LibmFn::Log => "mlc_libm_log",
            LibmFn::Tanh => "mlc_libm_tanh",
        }
    }

    /// The crate function behind the C calling convention (what the JIT links against when it
    /// calls out of line: the huge-argument path of sin/cos, or every call when told not to
    /// inline, for comparison).
    pub fn function(self) -> extern "C" fn(f64) -> f64 {
        match self {
            LibmFn::Sin => libm_sin,
            LibmFn::Cos => libm_cos,
            LibmFn::Exp => libm_exp,
            LibmFn::Log => libm_log,
            LibmFn::Tanh => libm_tanh,
        }
    }

    /// Whether the JIT's inline translation keeps an out-of-line call for some inputs: sin and
    /// cos call the crate for `|x| >= 2^20 * pi/2`, infinities and NaN (its `rem_pio2_large`),
    /// exp for `|x| >= 708.39` and NaN, log for anything but a positive normal finite `x`.
    pub fn has_out_of_line_path(self) -> bool {
        !matches!(self, LibmFn::Tanh)
    }

    #[inline(always)]
    pub fn call(self, x: f64) -> f64 {
        match self {
            LibmFn::Sin => libm::sin(x),
            LibmFn::Cos => libm::cos(x),
            LibmFn::Exp => libm::exp(x),
            LibmFn::Log => libm::log(x),
            LibmFn::Tanh => libm::tanh(x),
        }
    }
}

/// The exact sequence of float operations an operator stands for; the JIT lowers this, the
/// interpreter executes it (see [`Op::apply1`], [`Op::apply2`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lowering {
    Add,
    Sub,
    Mul,
    /// `a / (|b| < eps ? copysign(eps, b) : b)`.
    ProtectedDiv {
        eps: f64,
    },
    /// `f(x)` with a kernel of the `libm` crate.
    Call(LibmFn),
    /// `exp(x > max ? max : x)`.
    ClampedExp {
        max: f64,
    },
    /// `log(|x| < eps ? eps : |x|)`.
    ProtectedLog {
        eps: f64,
    },
    /// `|x|` (clears the sign bit).
    Abs,
    /// `sqrt(|x|)` (IEEE square root, correctly rounded on both sides).
    ProtectedSqrt,
    /// `x > 0 ? 1 : 0` (NaN -> 0).
    Heaviside,
}

/// An operator of the expression language.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Op {
    Add,
    Sub,
    Mul,
    Div,
    Sin,
    Cos,
    Exp,
    Tanh,
    Log,
    Abs,
    Sqrt,
    Heaviside,
}

/// Every operator, in table order.
pub const ALL_OPS: [Op; 12] = [
    Op::Add,
    Op::Sub,
    Op::Mul,
    Op::Div,
    Op::Sin,
    Op::Cos,
    Op::Exp,
    Op::Tanh,
    Op::Log,
    Op::Abs,
    Op::Sqrt,
    Op::Heaviside,
];

/// The paper's operator set (Table 1): `+ - * / sin cos exp tanh log`.
pub const PAPER_OPS: [Op; 9] = [
    Op::Add,
    Op::Sub,
    Op::Mul,
    Op::Div,
    Op::Sin,
    Op::Cos,
    Op::Exp,
    Op::Tanh,
    Op::Log,
];

/// Arithmetic only: `+ - * /`.
pub const ARITH_OPS: [Op; 4] = [Op::Add, Op::Sub, Op::Mul, Op::Div];

/// How an operator prints in infix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Infix {
    /// `a <sym> b` with a binding strength (higher binds tighter).
    Binary {
        symbol: &'static str,
        precedence: u8,
    },
    /// `name(a)`.
    Function(&'static str),
}

impl Op {
    pub fn arity(self) -> usize {
        match self {
            Op::Add | Op::Sub | Op::Mul | Op::Div => 2,
            _ => 1,
        }
    }

    /// The OpenMLC LISP name.
    pub fn name(self) -> &'static str {
        match self {
            Op::Add => "+",
            Op::Sub => "-",
            Op::Mul => "*",
            Op::Div => "/",
            Op::Sin => "sin",
            Op::Cos => "cos",
            Op::Exp => "exp",
            Op::Tanh => "tanh",
            Op::Log => "log",
            Op::Abs => "abs",
            Op::Sqrt => "sqrt",
            Op::Heaviside => "heaviside",
        }
    }

    pub fn from_name(name: &str) -> Option<Op> {
        ALL_OPS.into_iter().find(|op| op.name() == name)
    }

    pub fn infix(self) -> Infix {
        match self {
            Op::Add => Infix::Binary {
                symbol: "+",
                precedence: 1,
            },
            Op::Sub => Infix::Binary {
                symbol: "-",
                precedence: 1,
            },
            Op::Mul => Infix::Binary {
                symbol: "*",
                precedence: 2,
            },
            Op::Div => Infix::Binary {
                symbol: "/",
                precedence: 2,
            },
            other => Infix::Function(other.name()),
        }
    }

    /// `f(a, b) == f(b, a)` bit for bit (IEEE `+` and `*` are commutative), so canonical forms
    /// may order the operands.
    pub fn is_commutative(self) -> bool {
        matches!(self, Op::Add | Op::Mul)
    }

    /// A one-line statement of the protected meaning, for documentation and the API.
    pub fn meaning(self) -> String {
        match self {
            Op::Add => "a + b".into(),
            Op::Sub => "a - b".into(),
            Op::Mul => "a * b".into(),
            Op::Div => format!("a / (|b| < {DIV_EPS:e} ? copysign({DIV_EPS:e}, b) : b)"),
            Op::Sin => "sin(x)".into(),
            Op::Cos => "cos(x)".into(),
            Op::Exp => format!("exp(x > {EXP_MAX} ? {EXP_MAX} : x)"),
            Op::Tanh => "tanh(x)".into(),
            Op::Log => format!("ln(|x| < {LOG_EPS:e} ? {LOG_EPS:e} : |x|)"),
            Op::Abs => "|x|".into(),
            Op::Sqrt => "sqrt(|x|)".into(),
            Op::Heaviside => "x > 0 ? 1 : 0 (NaN -> 0)".into(),
        }
    }

    pub fn lowering(self) -> Lowering {
        match self {
            Op::Add => Lowering::Add,
            Op::Sub => Lowering::Sub,
            Op::Mul => Lowering::Mul,
            Op::Div => Lowering::ProtectedDiv { eps: DIV_EPS },
            Op::Sin => Lowering::Call(LibmFn::Sin),
            Op::Cos => Lowering::Call(LibmFn::Cos),
            Op::Exp => Lowering::ClampedExp { max: EXP_MAX },
            Op::Tanh => Lowering::Call(LibmFn::Tanh),
            Op::Log => Lowering::ProtectedLog { eps: LOG_EPS },
            Op::Abs => Lowering::Abs,
            Op::Sqrt => Lowering::ProtectedSqrt,
            Op::Heaviside => Lowering::Heaviside,
        }
    }

    /// The `libm` kernel this operator uses, if any.
    pub fn libm(self) -> Option<LibmFn> {
        match self.lowering() {
            Lowering::Call(f) => Some(f),
            Lowering::ClampedExp { .. } => Some(LibmFn::Exp),
            Lowering::ProtectedLog { .. } => Some(LibmFn::Log),
            _ => None,
        }
    }

    /// Apply a unary operator. Panics (debug) on a binary one.
    #[inline(always)]
    pub fn apply1(self, x: f64) -> f64 {
        lower1(self.lowering(), x)
    }

    /// Apply a binary operator. Panics (debug) on a unary one.
    #[inline(always)]
    pub fn apply2(self, a: f64, b: f64) -> f64 {
        lower2(self.lowering(), a, b)
    }
}

#[inline(always)]
fn lower1(l: Lowering, x: f64) -> f64 {
    match l {
        Lowering::Call(f) => f.call(x),
        Lowering::ClampedExp { max } => LibmFn::Exp.call(if x > max { max } else { x }),
        Lowering::ProtectedLog { eps } => {
            let a = x.abs();
            LibmFn::Log.call(if a < eps { eps } else { a })
        }
        Lowering::Abs => x.abs(),
        Lowering::ProtectedSqrt => x.abs().sqrt(),
        Lowering::Heaviside => {
            if x > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        _ => {
            debug_assert!(false, "binary lowering {l:?} applied to one operand");
            f64::NAN
        }
    }
}

/// The divisor a protected division uses: `|b| < eps ? copysign(eps, b) : b`. A function of `b`
/// alone, so the JIT computes it at compile time when `b` is a constant.
#[inline(always)]
pub fn protected_divisor(eps: f64, b: f64) -> f64 {
    if b.abs() < eps { eps.copysign(b) } else { b }
}

#[inline(always)]
fn lower2(l: Lowering, a: f64, b: f64) -> f64 {
    match l {
        Lowering::Add => a + b,
        Lowering::Sub => a - b,
        Lowering::Mul => a * b,
        Lowering::ProtectedDiv { eps } => a / protected_divisor(eps, b),
        _ => {
            debug_assert!(false, "unary lowering {l:?} applied to two operands");
            f64::NAN
        }
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A named operator set, as a config names it.
pub fn op_set(name: &str) -> Option<&'static [Op]> {
    match name {
        "paper" | "full" | "default" => Some(&PAPER_OPS),
        "arith" | "arithmetic" => Some(&ARITH_OPS),
        "all" | "extended" => Some(&ALL_OPS),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for op in ALL_OPS {
            assert_eq!(Op::from_name(op.name()), Some(op));
        }
        assert_eq!(Op::from_name("sinh"), None);
    }

    #[test]
    fn protected_semantics() {
        assert_eq!(Op::Div.apply2(1.0, 0.0), 1000.0);
        assert_eq!(Op::Div.apply2(1.0, -0.0), -1000.0);
        assert_eq!(Op::Div.apply2(1.0, 5e-4), 1000.0);
        assert_eq!(Op::Div.apply2(1.0, -5e-4), -1000.0);
        assert_eq!(Op::Div.apply2(1.0, 2.0), 0.5);
        assert!(Op::Div.apply2(1.0, f64::NAN).is_nan());
        assert_eq!(Op::Log.apply1(0.0), 1e-3f64.ln());
        assert_eq!(Op::Log.apply1(-std::f64::consts::E), 1.0);
        assert!(Op::Log.apply1(f64::NAN).is_nan());
        assert_eq!(Op::Exp.apply1(1e6), 700f64.exp());
        assert!(Op::Exp.apply1(f64::NAN).is_nan());
        assert!(Op::Exp.apply1(700.0).is_finite());
        assert_eq!(Op::Heaviside.apply1(f64::NAN), 0.0);
        assert_eq!(Op::Heaviside.apply1(0.0), 0.0);
        assert_eq!(Op::Heaviside.apply1(1e-300), 1.0);
        assert_eq!(Op::Sqrt.apply1(-4.0), 2.0);
    }

    #[test]
    fn kernels_are_the_libm_crate() {
        // The C entry points the JIT links against are the same functions the interpreter calls.
        for f in LIBM {
            for x in [0.1, -2.5, 13.0, 700.0, 1e7, f64::NAN] {
                let (a, b) = (f.call(x), f.function()(x));
                assert!(a.to_bits() == b.to_bits(), "{f:?}({x})");
            }
        }
        assert_eq!(LibmFn::Exp.call(0.0), 1.0);
        assert_eq!(LibmFn::Log.call(1.0), 0.0);
    }

    #[test]
    fn sets() {
        assert_eq!(op_set("paper").unwrap().len(), 9);
        assert_eq!(op_set("arith").unwrap().len(), 4);
        assert!(op_set("nope").is_none());
    }
}
