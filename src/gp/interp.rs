//! The reference interpreter: a postfix stack machine over [`Expr`] that calls the operator table
//! ([`Op::apply1`], [`Op::apply2`]) and nothing else. It is the meaning of a law; the JIT is checked
//! against it bit for bit. `eval` does not allocate for any law of fewer than
//! [`INLINE_STACK`] pending operands (every GP law and every corpus law).

use thiserror::Error;

use crate::gp::expr::{Expr, NodeKind};
use crate::gp::ops::Op;
use crate::law::{InputKind, InputLayout, Law};

/// Stack slots kept on the machine stack; deeper laws fall back to a heap stack.
pub const INLINE_STACK: usize = 64;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Instr {
    Const(f64),
    Input(u32),
    Unary(Op),
    Binary(Op),
}

/// An expression refers to an input the layout does not have.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("input {letter}{index} is not in the layout ({count} {letter} input(s))")]
pub struct LayoutError {
    pub letter: char,
    pub index: usize,
    pub count: usize,
}

impl LayoutError {
    pub fn new(kind: InputKind, index: u16, layout: &InputLayout) -> LayoutError {
        LayoutError {
            letter: kind.letter(),
            index: index as usize,
            count: layout.count(kind),
        }
    }
}

/// An expression prepared for interpretation against one input layout.
#[derive(Clone, Debug)]
pub struct Interpreter {
    code: Vec<Instr>,
    /// End of each output's instructions in `code`.
    ends: Vec<usize>,
    n_inputs: usize,
    max_stack: usize,
}

impl Interpreter {
    pub fn new(expr: &Expr, layout: &InputLayout) -> Result<Interpreter, LayoutError> {
        let mut code = Vec::with_capacity(expr.size());
        let mut ends = Vec::with_capacity(expr.n_outputs());
        let mut max_stack = 0usize;
        for tree in expr.outputs() {
            let mut depth = 0usize;
            for n in tree.nodes() {
                let instr = match n.kind {
                    NodeKind::Const(c) => Instr::Const(c),
                    NodeKind::Input(kind, i) => {
                        let pos = layout
                            .position(kind, i as usize)
                            .ok_or_else(|| LayoutError::new(kind, i, layout))?;
                        Instr::Input(pos as u32)
                    }
                    NodeKind::Op(op) if op.arity() == 1 => Instr::Unary(op),
                    NodeKind::Op(op) => Instr::Binary(op),
                };
                depth = depth + 1 - n.kind.arity();
                max_stack = max_stack.max(depth);
                code.push(instr);
            }
            ends.push(code.len());
        }
        Ok(Interpreter {
            code,
            ends,
            n_inputs: layout.len(),
            max_stack,
        })
    }

    /// Evaluate one output at a time with a caller's stack of at least `max_stack` slots.
    #[inline]
    fn run(&self, inputs: &[f64], outputs: &mut [f64], stack: &mut [f64]) {
        let mut start = 0;
        for (k, &end) in self.ends.iter().enumerate() {
            let mut sp = 0usize;
            for instr in &self.code[start..end] {
                match *instr {
                    Instr::Const(c) => {
                        stack[sp] = c;
                        sp += 1;
                    }
                    Instr::Input(i) => {
                        stack[sp] = inputs[i as usize];
                        sp += 1;
                    }
                    Instr::Unary(op) => stack[sp - 1] = op.apply1(stack[sp - 1]),
                    Instr::Binary(op) => {
                        sp -= 1;
                        stack[sp - 1] = op.apply2(stack[sp - 1], stack[sp]);
                    }
                }
            }
            outputs[k] = stack[0];
            start = end;
        }
    }
}

impl Law for Interpreter {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    fn n_outputs(&self) -> usize {
        self.ends.len()
    }

    fn eval(&self, inputs: &[f64], outputs: &mut [f64]) {
        assert!(inputs.len() >= self.n_inputs && outputs.len() >= self.ends.len());
        if self.max_stack <= INLINE_STACK {
            let mut stack = [0.0f64; INLINE_STACK];
            self.run(inputs, outputs, &mut stack);
        } else {
            let mut stack = vec![0.0f64; self.max_stack];
            self.run(inputs, outputs, &mut stack);
        }
    }
}

/// Evaluate an expression once (convenience for tests and the CLI).
pub fn eval_once(
    expr: &Expr,
    layout: &InputLayout,
    inputs: &[f64],
) -> Result<Vec<f64>, LayoutError> {
    let interp = Interpreter::new(expr, layout)?;
    let mut out = vec![0.0; expr.n_outputs()];
    interp.eval(inputs, &mut out);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(s: &str, inputs: &[f64]) -> Vec<f64> {
        let e = Expr::parse(s).unwrap();
        eval_once(&e, &e.required_layout(), inputs).unwrap()
    }

    #[test]
    fn evaluates_with_protected_operators() {
        assert_eq!(run("(+ (* 0.5 S0) S1)", &[2.0, 3.0]), vec![4.0]);
        assert_eq!(run("(/ S0 S1)", &[1.0, 0.0]), vec![1000.0]);
        assert_eq!(run("(- S0 S1)", &[1.0, 3.0]), vec![-2.0]);
        assert_eq!(run("(root S0 (log S0))", &[0.0]), vec![0.0, 1e-3f64.ln()]);
        assert_eq!(run("(exp S0)", &[800.0]), vec![700f64.exp()]);
    }

    #[test]
    fn layout_positions_are_respected() {
        let e = Expr::parse("(- H0 S1)").unwrap();
        let layout = InputLayout {
            sensors: 2,
            harmonics: 1,
            ..Default::default()
        };
        assert_eq!(eval_once(&e, &layout, &[9.0, 1.0, 5.0]).unwrap(), vec![4.0]);
        let err = eval_once(&e, &InputLayout::sensors(2), &[0.0, 0.0]).unwrap_err();
        assert_eq!(err.letter, 'H');
    }

    #[test]
    fn deep_laws_use_the_heap_stack() {
        // A right-leaning chain keeps every left operand pending: 100 deep.
        let mut s = String::from("S0");
        for _ in 0..100 {
            s = format!("(+ S0 {s})");
        }
        assert_eq!(run(&s, &[1.0]), vec![101.0]);
    }
}
