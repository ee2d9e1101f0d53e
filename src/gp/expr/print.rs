//! Printing: the OpenMLC LISP dialect (what the parser reads back exactly, constants in the
//! shortest form that parses to the same double) and infix for humans, with the parentheses
//! that keep the evaluation order exact.

use std::fmt::{self, Write as _};

use crate::gp::ops::Infix;

use super::{Expr, NodeKind, Tree};

impl Tree {
    fn write_lisp(&self, i: usize, out: &mut String) {
        match self.nodes[i].kind {
            NodeKind::Const(c) => out.push_str(&format_constant(c)),
            NodeKind::Input(k, idx) => {
                let _ = write!(out, "{}{}", k.letter(), idx);
            }
            NodeKind::Op(op) => {
                out.push('(');
                out.push_str(op.name());
                for c in self.children(i) {
                    out.push(' ');
                    self.write_lisp(c, out);
                }
                out.push(')');
            }
        }
    }

    /// The LISP form of this tree alone.
    pub fn to_lisp(&self) -> String {
        let mut s = String::new();
        self.write_lisp(self.root(), &mut s);
        s
    }

    /// Infix for humans: `0.53 * S0 + sin(S1)`. Parentheses keep the evaluation order exact
    /// (floating point is not associative, so `a + (b + c)` keeps its parentheses).
    pub fn to_infix(&self) -> String {
        self.infix_at(self.root()).0
    }

    fn infix_at(&self, i: usize) -> (String, u8) {
        const ATOM: u8 = 9;
        match self.nodes[i].kind {
            NodeKind::Const(c) => {
                let s = format_constant(c);
                if c.is_sign_negative() {
                    (format!("({s})"), ATOM)
                } else {
                    (s, ATOM)
                }
            }
            NodeKind::Input(k, idx) => (format!("{}{}", k.letter(), idx), ATOM),
            NodeKind::Op(op) => {
                let children: Vec<usize> = self.children(i).collect();
                match op.infix() {
                    Infix::Function(name) => {
                        let (a, _) = self.infix_at(children[0]);
                        (format!("{name}({a})"), ATOM)
                    }
                    Infix::Binary { symbol, precedence } => {
                        let (a, pa) = self.infix_at(children[0]);
                        let (b, pb) = self.infix_at(children[1]);
                        let a = if pa < precedence { format!("({a})") } else { a };
                        let b = if pb <= precedence {
                            format!("({b})")
                        } else {
                            b
                        };
                        (format!("{a} {symbol} {b}"), precedence)
                    }
                }
            }
        }
    }
}

/// The shortest text that parses back to the same double (`2`, `0.53`, `-1.5e-7`, `1e300`).
pub fn format_constant(c: f64) -> String {
    let a = c.abs();
    if a != 0.0 && !(1e-5..1e16).contains(&a) {
        format!("{c:e}")
    } else {
        format!("{c}")
    }
}

impl Expr {
    /// The LISP text (same as `Display`).
    pub fn to_lisp(&self) -> String {
        self.to_string()
    }

    /// Infix, outputs separated by `; ` and named `b0 = ...` when there are several.
    pub fn to_infix(&self) -> String {
        if self.outputs.len() == 1 {
            return self.outputs[0].to_infix();
        }
        self.outputs
            .iter()
            .enumerate()
            .map(|(k, t)| format!("b{k} = {}", t.to_infix()))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

impl fmt::Display for Expr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if !self.rooted {
            return f.write_str(&self.outputs[0].to_lisp());
        }
        f.write_str("(root")?;
        for t in &self.outputs {
            write!(f, " {}", t.to_lisp())?;
        }
        f.write_str(")")
    }
}
