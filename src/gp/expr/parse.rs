//! The parser of the OpenMLC LISP dialect: `(+ (* 0.53 S0) (sin S1))`, several outputs as
//! `(root e0 e1 ...)`. Errors name the 1-based character column and what was expected; nesting
//! is bounded so hostile input cannot overflow the stack. Laws are read as written: nothing here
//! rounds a constant.

use thiserror::Error;

use crate::gp::ops::{ALL_OPS, Op};
use crate::law::{InputKind, InputLayout};

use super::{Expr, NodeKind, Tree};

/// Nesting deeper than this is refused by the parser, so hostile input cannot overflow the stack.
pub const MAX_PARSE_NESTING: usize = 200;

impl Expr {
    /// Parse the OpenMLC LISP dialect without checking input indices against a layout.
    pub fn parse(text: &str) -> Result<Expr, ParseError> {
        Parser::new(text, None).parse_top()
    }

    /// Parse and check that every input exists in `layout`.
    pub fn parse_with_layout(text: &str, layout: &InputLayout) -> Result<Expr, ParseError> {
        Parser::new(text, Some(layout)).parse_top()
    }
}

impl std::str::FromStr for Expr {
    type Err = ParseError;
    fn from_str(s: &str) -> Result<Expr, ParseError> {
        Expr::parse(s)
    }
}

/// A parse error: where (1-based character column) and what was expected.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("column {column}: {kind}")]
pub struct ParseError {
    pub column: usize,
    pub kind: ParseErrorKind,
}

#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum ParseErrorKind {
    #[error("empty input, expected an expression such as (+ S0 0.5)")]
    Empty,
    #[error("unbalanced parenthesis: '(' at column {open} is never closed")]
    Unclosed { open: usize },
    #[error("unbalanced parenthesis: ')' without a matching '('")]
    UnexpectedClose,
    #[error("unknown operator '{name}', expected one of {}", operator_names())]
    UnknownOperator { name: String },
    #[error("operator '{op}' takes {expected} operand(s), found {found}")]
    WrongArity {
        op: String,
        expected: usize,
        found: usize,
    },
    #[error(
        "'(' must be followed by an operator, expected one of {}",
        operator_names()
    )]
    MissingOperator,
    #[error("operator '{name}' used as an operand; write ({name} ...)")]
    OperatorAsOperand { name: String },
    #[error("input {letter}{index} out of range: {}", layout_range(*letter, *count))]
    InputOutOfRange {
        letter: char,
        index: usize,
        count: usize,
    },
    #[error(
        "'{token}' is not a number or an input, expected a number, S<i>, H<i>, B<i>, F<i> or '('"
    )]
    InvalidToken { token: String },
    #[error("constant '{token}' is not finite")]
    NonFiniteConstant { token: String },
    #[error("'root' may only enclose the whole expression")]
    NestedRoot,
    #[error("'root' needs at least one output expression")]
    EmptyRoot,
    #[error("trailing text after the expression")]
    TrailingText,
    #[error("nesting deeper than {MAX_PARSE_NESTING} levels")]
    TooDeep,
}

fn layout_range(letter: char, count: usize) -> String {
    match count {
        0 => format!("the layout has no {letter} inputs"),
        1 => format!("the layout has 1 {letter} input ({letter}0)"),
        n => format!(
            "the layout has {n} {letter} inputs ({letter}0..{letter}{})",
            n - 1
        ),
    }
}

fn operator_names() -> String {
    ALL_OPS
        .iter()
        .map(|o| o.name())
        .collect::<Vec<_>>()
        .join(" ")
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Token<'a> {
    Open,
    Close,
    Atom(&'a str),
    End,
}

struct Parser<'a> {
    tokens: Vec<(Token<'a>, usize)>,
    pos: usize,
    layout: Option<&'a InputLayout>,
}

impl<'a> Parser<'a> {
    fn new(text: &'a str, layout: Option<&'a InputLayout>) -> Parser<'a> {
        let mut tokens = Vec::new();
        let mut atom_start: Option<(usize, usize)> = None; // (byte, column)
        let mut column = 0usize;
        let mut end_byte = text.len();
        for (byte, ch) in text.char_indices() {
            column += 1;
            let delimiter = ch == '(' || ch == ')' || ch.is_whitespace();
            if delimiter {
                if let Some((b, c)) = atom_start.take() {
                    tokens.push((Token::Atom(&text[b..byte]), c));
                }
                match ch {
                    '(' => tokens.push((Token::Open, column)),
                    ')' => tokens.push((Token::Close, column)),
                    _ => {}
                }
            } else if atom_start.is_none() {
                atom_start = Some((byte, column));
            }
            end_byte = byte + ch.len_utf8();
        }
        if let Some((b, c)) = atom_start {
            tokens.push((Token::Atom(&text[b..end_byte]), c));
        }
        tokens.push((Token::End, column + 1));
        Parser {
            tokens,
            pos: 0,
            layout,
        }
    }

    fn peek(&self) -> (Token<'a>, usize) {
        self.tokens[self.pos]
    }

    fn next(&mut self) -> (Token<'a>, usize) {
        let t = self.tokens[self.pos];
        if !matches!(t.0, Token::End) {
            self.pos += 1;
        }
        t
    }

    fn parse_top(mut self) -> Result<Expr, ParseError> {
        let expr = match self.peek() {
            (Token::End, column) => {
                return Err(ParseError {
                    column,
                    kind: ParseErrorKind::Empty,
                });
            }
            (Token::Open, open) if matches!(self.tokens[self.pos + 1].0, Token::Atom("root")) => {
                self.pos += 2;
                let mut outputs = Vec::new();
                loop {
                    match self.peek() {
                        (Token::Close, column) => {
                            self.pos += 1;
                            if outputs.is_empty() {
                                return Err(ParseError {
                                    column,
                                    kind: ParseErrorKind::EmptyRoot,
                                });
                            }
                            break;
                        }
                        (Token::End, column) => {
                            return Err(ParseError {
                                column,
                                kind: ParseErrorKind::Unclosed { open },
                            });
                        }
                        _ => {
                            let mut kinds = Vec::new();
                            self.parse_operand(&mut kinds, 1)?;
                            outputs.push(tree_of(kinds));
                        }
                    }
                }
                Expr::new_rooted(outputs)
            }
            _ => {
                let mut kinds = Vec::new();
                self.parse_operand(&mut kinds, 1)?;
                Expr::new(vec![tree_of(kinds)])
            }
        };
        match self.peek() {
            (Token::End, _) => Ok(expr),
            (Token::Close, column) => Err(ParseError {
                column,
                kind: ParseErrorKind::UnexpectedClose,
            }),
            (_, column) => Err(ParseError {
                column,
                kind: ParseErrorKind::TrailingText,
            }),
        }
    }

    /// Parse one operand, appending its postfix node kinds.
    fn parse_operand(&mut self, out: &mut Vec<NodeKind>, nesting: usize) -> Result<(), ParseError> {
        let (token, column) = self.next();
        let err = |kind| Err(ParseError { column, kind });
        match token {
            Token::End => {
                // Only reachable inside an open form; the caller reports the unclosed '('.
                err(ParseErrorKind::Empty)
            }
            Token::Close => err(ParseErrorKind::UnexpectedClose),
            Token::Atom(a) => {
                out.push(self.leaf(a, column)?);
                Ok(())
            }
            Token::Open => {
                if nesting > MAX_PARSE_NESTING {
                    return err(ParseErrorKind::TooDeep);
                }
                let (op_token, op_column) = self.next();
                let op = match op_token {
                    Token::Atom("root") => {
                        return Err(ParseError {
                            column: op_column,
                            kind: ParseErrorKind::NestedRoot,
                        });
                    }
                    Token::Atom(name) => Op::from_name(name).ok_or_else(|| ParseError {
                        column: op_column,
                        kind: ParseErrorKind::UnknownOperator {
                            name: name.to_string(),
                        },
                    })?,
                    Token::End => {
                        return Err(ParseError {
                            column,
                            kind: ParseErrorKind::Unclosed { open: column },
                        });
                    }
                    _ => {
                        return Err(ParseError {
                            column: op_column,
                            kind: ParseErrorKind::MissingOperator,
                        });
                    }
                };
                let mut found = 0usize;
                loop {
                    match self.peek() {
                        (Token::Close, _) => {
                            self.pos += 1;
                            break;
                        }
                        (Token::End, _) => {
                            return err(ParseErrorKind::Unclosed { open: column });
                        }
                        _ => {
                            self.parse_operand(out, nesting + 1)?;
                            found += 1;
                        }
                    }
                }
                if found != op.arity() {
                    return Err(ParseError {
                        column: op_column,
                        kind: ParseErrorKind::WrongArity {
                            op: op.name().to_string(),
                            expected: op.arity(),
                            found,
                        },
                    });
                }
                out.push(NodeKind::Op(op));
                Ok(())
            }
        }
    }

    fn leaf(&self, atom: &str, column: usize) -> Result<NodeKind, ParseError> {
        let err = |kind| Err(ParseError { column, kind });
        let mut chars = atom.chars();
        let first = chars.next().unwrap_or(' ');
        let rest = chars.as_str();
        if let Some(kind) = InputKind::from_letter(first)
            && !rest.is_empty()
            && rest.bytes().all(|b| b.is_ascii_digit())
        {
            let index: usize = rest.parse().unwrap_or(usize::MAX);
            if let Some(layout) = self.layout
                && layout.position(kind, index).is_none()
            {
                return err(ParseErrorKind::InputOutOfRange {
                    letter: first,
                    index,
                    count: layout.count(kind),
                });
            }
            if index > u16::MAX as usize {
                return err(ParseErrorKind::InputOutOfRange {
                    letter: first,
                    index,
                    count: u16::MAX as usize + 1,
                });
            }
            return Ok(NodeKind::Input(kind, index as u16));
        }
        if Op::from_name(atom).is_some() || atom == "root" {
            return err(ParseErrorKind::OperatorAsOperand {
                name: atom.to_string(),
            });
        }
        // Only decimal notation: Rust would also accept "inf" and "NaN".
        let numeric = atom
            .bytes()
            .all(|b| b.is_ascii_digit() || matches!(b, b'.' | b'-' | b'+' | b'e' | b'E'))
            && atom.bytes().any(|b| b.is_ascii_digit());
        match atom.parse::<f64>() {
            Ok(v) if numeric && v.is_finite() => Ok(NodeKind::Const(v)),
            Ok(_) if numeric => err(ParseErrorKind::NonFiniteConstant {
                token: atom.to_string(),
            }),
            _ => err(ParseErrorKind::InvalidToken {
                token: atom.to_string(),
            }),
        }
    }
}

fn tree_of(kinds: Vec<NodeKind>) -> Tree {
    // The parser only emits complete operands, so this cannot fail.
    Tree::from_postfix(kinds).expect("parser produced a well-formed postfix sequence")
}
