//! The law as C and Python source for plant programs (docs/external-plant.md): every operator is
//! printed as a call of a helper whose body is generated from the operator table's `Lowering`
//! (`gp::ops`), so the protected `/`, `log`, `exp`, `sqrt` and `heaviside` compute what the
//! interpreter computes, in the same order (arithmetic fully parenthesised: no reassociation).
//! Transcendentals call the language's `sin`, `cos`, `exp`, `log`, `tanh`; the interpreter's come
//! from the `libm` crate, so those may differ in the last bit: the compiled shared object is the
//! bit-exact form. It must never define an operator's meaning itself.

use std::fmt::Write as _;

use crate::gp::ops::{ALL_OPS, LibmFn, Lowering, Op};
use crate::law::InputLayout;

use super::{Expr, NodeKind, Tree};

/// A target language of [`Expr::to_code`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lang {
    C,
    Python,
}

fn helper_name(op: Op) -> &'static str {
    match op {
        Op::Add => "mlc_add",
        Op::Sub => "mlc_sub",
        Op::Mul => "mlc_mul",
        Op::Div => "mlc_div",
        Op::Sin => "mlc_sin",
        Op::Cos => "mlc_cos",
        Op::Exp => "mlc_exp",
        Op::Tanh => "mlc_tanh",
        Op::Log => "mlc_log",
        Op::Abs => "mlc_abs",
        Op::Sqrt => "mlc_sqrt",
        Op::Heaviside => "mlc_heaviside",
    }
}

fn libm_name(f: LibmFn) -> &'static str {
    match f {
        LibmFn::Sin => "sin",
        LibmFn::Cos => "cos",
        LibmFn::Exp => "exp",
        LibmFn::Log => "log",
        LibmFn::Tanh => "tanh",
    }
}

/// A constant as a literal both languages read back to the same double (`{:e}` is the shortest
/// round-trip form; infinities and NaN never occur in a parsed law).
fn literal(c: f64) -> String {
    format!("{c:e}")
}

/// The helper definitions of every operator, one per line, from the operator table.
pub fn prelude(lang: Lang) -> String {
    let mut out = String::new();
    if lang == Lang::Python {
        out.push_str("import math\n");
    } else {
        out.push_str("#include <math.h>\n");
    }
    for op in ALL_OPS {
        let name = helper_name(op);
        let line = match (lang, op.lowering()) {
            (Lang::C, Lowering::Add) => {
                format!("static double {name}(double a, double b) {{ return a + b; }}")
            }
            (Lang::C, Lowering::Sub) => {
                format!("static double {name}(double a, double b) {{ return a - b; }}")
            }
            (Lang::C, Lowering::Mul) => {
                format!("static double {name}(double a, double b) {{ return a * b; }}")
            }
            (Lang::C, Lowering::ProtectedDiv { eps }) => format!(
                "static double {name}(double a, double b) {{ return a / (fabs(b) < {e} ? copysign({e}, b) : b); }}",
                e = literal(eps)
            ),
            (Lang::C, Lowering::Call(f)) => format!(
                "static double {name}(double x) {{ return {}(x); }}",
                libm_name(f)
            ),
            (Lang::C, Lowering::ClampedExp { max }) => format!(
                "static double {name}(double x) {{ return exp(x > {m} ? {m} : x); }}",
                m = literal(max)
            ),
            (Lang::C, Lowering::ProtectedLog { eps }) => format!(
                "static double {name}(double x) {{ double a = fabs(x); return log(a < {e} ? {e} : a); }}",
                e = literal(eps)
            ),
            (Lang::C, Lowering::Abs) => {
                format!("static double {name}(double x) {{ return fabs(x); }}")
            }
            (Lang::C, Lowering::ProtectedSqrt) => {
                format!("static double {name}(double x) {{ return sqrt(fabs(x)); }}")
            }
            (Lang::C, Lowering::Heaviside) => {
                format!("static double {name}(double x) {{ return x > 0.0 ? 1.0 : 0.0; }}")
            }
            (Lang::Python, Lowering::Add) => format!("def {name}(a, b): return a + b"),
            (Lang::Python, Lowering::Sub) => format!("def {name}(a, b): return a - b"),
            (Lang::Python, Lowering::Mul) => format!("def {name}(a, b): return a * b"),
            (Lang::Python, Lowering::ProtectedDiv { eps }) => format!(
                "def {name}(a, b): return a / (math.copysign({e}, b) if abs(b) < {e} else b)",
                e = literal(eps)
            ),
            // Python raises where C returns NaN (sin(inf)): NaN, as the interpreter gives.
            (Lang::Python, Lowering::Call(f)) => format!(
                "def {name}(x):\n    try: return math.{}(x)\n    except (ValueError, OverflowError): return math.nan",
                libm_name(f)
            ),
            (Lang::Python, Lowering::ClampedExp { max }) => format!(
                "def {name}(x): return math.exp({m} if x > {m} else x)",
                m = literal(max)
            ),
            (Lang::Python, Lowering::ProtectedLog { eps }) => format!(
                "def {name}(x):\n    a = abs(x)\n    return math.nan if a != a else math.log({e} if a < {e} else a)",
                e = literal(eps)
            ),
            (Lang::Python, Lowering::Abs) => format!("def {name}(x): return abs(x)"),
            (Lang::Python, Lowering::ProtectedSqrt) => {
                format!("def {name}(x): return math.sqrt(abs(x))")
            }
            (Lang::Python, Lowering::Heaviside) => {
                format!("def {name}(x): return 1.0 if x > 0.0 else 0.0")
            }
        };
        out.push_str(&line);
        out.push('\n');
    }
    out
}

impl Tree {
    fn write_code(&self, i: usize, layout: &InputLayout, out: &mut String) {
        match self.nodes[i].kind {
            NodeKind::Const(c) => {
                let s = literal(c);
                if c.is_sign_negative() {
                    let _ = write!(out, "({s})");
                } else {
                    out.push_str(&s);
                }
            }
            NodeKind::Input(k, idx) => {
                // A law parsed with this layout has every input in it.
                let pos = layout.position(k, idx as usize).unwrap_or(usize::MAX);
                let _ = write!(out, "x[{pos}]");
            }
            NodeKind::Op(op) => {
                out.push_str(helper_name(op));
                out.push('(');
                for (n, c) in self.children(i).enumerate() {
                    if n > 0 {
                        out.push_str(", ");
                    }
                    self.write_code(c, layout, out);
                }
                out.push(')');
            }
        }
    }
}

impl Expr {
    /// One expression per output, reading the inputs as `x[i]` (the position of the input in
    /// `layout`) and calling the helpers of [`prelude`]: the same text is C and Python (calls,
    /// `x[i]`, literals in exponent form).
    pub fn to_code(&self, layout: &InputLayout) -> Vec<String> {
        self.outputs
            .iter()
            .map(|t| {
                let mut s = String::new();
                t.write_code(t.root(), layout, &mut s);
                s
            })
            .collect()
    }

    /// A whole C function `void law(const double *x, double *out)` with its helpers.
    pub fn to_c_function(&self, layout: &InputLayout) -> String {
        let mut s = prelude(Lang::C);
        s.push_str("void law(const double *x, double *out) {\n");
        for (k, e) in self.to_code(layout).iter().enumerate() {
            let _ = writeln!(s, "    out[{k}] = {e};");
        }
        s.push_str("}\n");
        s
    }

    /// A whole Python function `law(x)` returning the list of outputs, with its helpers.
    pub fn to_python_function(&self, layout: &InputLayout) -> String {
        let mut s = prelude(Lang::Python);
        let outs = self.to_code(layout).join(", ");
        let _ = writeln!(s, "def law(x): return [{outs}]");
        s
    }
}
