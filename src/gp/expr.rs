//! Expressions as flat postfix node vectors (Operon-style): every node carries the size of its
//! subtree, so a subtree is a slice, crossover is a splice and hashing is one pass.
//! Also the OpenMLC LISP dialect (parse and print, round trip exact), the infix printer, depth,
//! size, a structural (Merkle) hash and the canonical form used for duplicate detection.
//! Knows nothing of plants, the JIT or the store.

use std::fmt::{self, Write as _};
use std::ops::Range;

use thiserror::Error;

use crate::gp::ops::{ALL_OPS, Infix, Op};
use crate::law::{InputKind, InputLayout};

/// Nesting deeper than this is refused by the parser, so hostile input cannot overflow the stack.
pub const MAX_PARSE_NESTING: usize = 200;

/// What a node is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NodeKind {
    Const(f64),
    Input(InputKind, u16),
    Op(Op),
}

impl NodeKind {
    pub fn arity(self) -> usize {
        match self {
            NodeKind::Op(op) => op.arity(),
            _ => 0,
        }
    }

    pub fn is_leaf(self) -> bool {
        self.arity() == 0
    }
}

/// A node in postfix order with the number of nodes in its subtree (itself included).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    pub kind: NodeKind,
    pub size: u32,
}

/// One output's expression tree: nodes in postfix order, the root last.
#[derive(Clone, Debug, PartialEq)]
pub struct Tree {
    nodes: Vec<Node>,
}

/// A postfix sequence that is not one well-formed tree.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
#[error("malformed postfix sequence: {0}")]
pub struct MalformedTree(&'static str);

impl Tree {
    /// A tree from postfix node kinds; sizes are computed here.
    pub fn from_postfix(kinds: impl IntoIterator<Item = NodeKind>) -> Result<Tree, MalformedTree> {
        let mut nodes: Vec<Node> = Vec::new();
        // Stack of subtree sizes still waiting for their parent.
        let mut pending: Vec<u32> = Vec::new();
        for kind in kinds {
            let arity = kind.arity();
            if pending.len() < arity {
                return Err(MalformedTree("an operator lacks operands"));
            }
            let size = 1 + pending.drain(pending.len() - arity..).sum::<u32>();
            pending.push(size);
            nodes.push(Node { kind, size });
        }
        match pending.len() {
            1 => Ok(Tree { nodes }),
            0 => Err(MalformedTree("empty")),
            _ => Err(MalformedTree("more than one root")),
        }
    }

    /// A single leaf.
    pub fn leaf(kind: NodeKind) -> Tree {
        debug_assert!(kind.is_leaf());
        Tree {
            nodes: vec![Node { kind, size: 1 }],
        }
    }

    /// `op(children...)`.
    pub fn apply(op: Op, children: &[&Tree]) -> Tree {
        assert_eq!(op.arity(), children.len(), "arity of {op}");
        let mut nodes: Vec<Node> =
            Vec::with_capacity(1 + children.iter().map(|c| c.len()).sum::<usize>());
        for c in children {
            nodes.extend_from_slice(&c.nodes);
        }
        nodes.push(Node {
            kind: NodeKind::Op(op),
            size: nodes.len() as u32 + 1,
        });
        Tree { nodes }
    }

    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    pub fn root(&self) -> usize {
        self.nodes.len() - 1
    }

    /// The index range of the subtree rooted at `i`.
    pub fn subtree(&self, i: usize) -> Range<usize> {
        i + 1 - self.nodes[i].size as usize..i + 1
    }

    /// The subtree rooted at `i` as a tree of its own.
    pub fn subtree_tree(&self, i: usize) -> Tree {
        Tree {
            nodes: self.nodes[self.subtree(i)].to_vec(),
        }
    }

    /// Children of node `i`, left to right (at most two for our operators).
    pub fn children(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let arity = self.nodes[i].kind.arity();
        let mut found = [0usize; 2];
        let mut at = i;
        for slot in (0..arity).rev() {
            let child = at - 1;
            found[slot] = child;
            at = child + 1 - self.nodes[child].size as usize;
        }
        found.into_iter().take(arity)
    }

    /// Depth of the subtree at each node (a leaf has depth 1).
    pub fn subtree_depths(&self) -> Vec<u32> {
        let mut depth = vec![0u32; self.nodes.len()];
        for i in 0..self.nodes.len() {
            depth[i] = 1 + self.children(i).map(|c| depth[c]).max().unwrap_or(0);
        }
        depth
    }

    /// Depth of each node below the root (the root is at level 1).
    pub fn levels(&self) -> Vec<u32> {
        let mut level = vec![0u32; self.nodes.len()];
        for i in (0..self.nodes.len()).rev() {
            if i == self.root() {
                level[i] = 1;
            }
            let l = level[i] + 1;
            for c in self.children(i) {
                level[c] = l;
            }
        }
        level
    }

    /// Depth of the tree (a single leaf has depth 1).
    pub fn depth(&self) -> u32 {
        // GP asks for depths after every operation: a machine-stack buffer covers every tree
        // whose pending operands fit (all GP trees); deeper ones take the heap path.
        let mut buf = [0u32; 64];
        let mut sp = 0usize;
        for n in &self.nodes {
            let arity = n.kind.arity();
            if sp < arity || sp - arity >= buf.len() {
                return self.depth_heap();
            }
            let d = buf[sp - arity..sp].iter().copied().max().unwrap_or(0);
            sp -= arity;
            buf[sp] = d + 1;
            sp += 1;
        }
        if sp == 0 { 0 } else { buf[sp - 1] }
    }

    fn depth_heap(&self) -> u32 {
        let mut stack: Vec<u32> = Vec::with_capacity(16);
        for n in &self.nodes {
            let arity = n.kind.arity();
            let d = 1 + stack.drain(stack.len() - arity..).max().unwrap_or(0);
            stack.push(d);
        }
        stack.pop().unwrap_or(0)
    }

    /// Replace the subtree at `i` by `replacement`, fixing the sizes of its ancestors.
    pub fn replace_subtree(&self, i: usize, replacement: &Tree) -> Tree {
        let range = self.subtree(i);
        let old = range.len() as i64;
        let new = replacement.len() as i64;
        let mut nodes = Vec::with_capacity((self.nodes.len() as i64 - old + new) as usize);
        nodes.extend_from_slice(&self.nodes[..range.start]);
        nodes.extend_from_slice(&replacement.nodes);
        nodes.extend_from_slice(&self.nodes[range.end..]);
        // The ancestors of i are exactly the nodes after it whose subtree covers it.
        for j in range.end..self.nodes.len() {
            let n = &self.nodes[j];
            if j + 1 - n.size as usize <= range.start {
                let at = (j as i64 - old + new) as usize;
                nodes[at].size = (n.size as i64 - old + new) as u32;
            }
        }
        Tree { nodes }
    }

    /// Indices of the constant nodes.
    pub fn constants(&self) -> impl Iterator<Item = usize> + '_ {
        self.nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| matches!(n.kind, NodeKind::Const(_)))
            .map(|(i, _)| i)
    }

    /// Overwrite a constant in place.
    pub fn set_constant(&mut self, i: usize, value: f64) {
        assert!(matches!(self.nodes[i].kind, NodeKind::Const(_)));
        self.nodes[i].kind = NodeKind::Const(value);
    }

    /// Merkle hash of every subtree: leaves first, each node mixing its kind with its children.
    pub fn hashes(&self) -> Vec<u64> {
        let mut h = vec![0u64; self.nodes.len()];
        for i in 0..self.nodes.len() {
            let mut acc = kind_hash(self.nodes[i].kind);
            for c in self.children(i) {
                acc = mix(acc ^ h[c].rotate_left(17));
            }
            h[i] = acc;
        }
        h
    }

    /// Hash of the whole tree (structure and exact constants).
    pub fn hash(&self) -> u64 {
        *self.hashes().last().unwrap_or(&0)
    }

    /// The canonical form: constants rounded to `precision` (when given) and the operands of
    /// commutative operators ordered by hash, so `(+ a b)` and `(+ b a)` are the same individual.
    pub fn canonical(&self, precision: Option<f64>) -> Tree {
        let mut rounded = self.clone();
        if let Some(p) = precision {
            for n in &mut rounded.nodes {
                if let NodeKind::Const(c) = n.kind {
                    n.kind = NodeKind::Const(round_to(c, p));
                }
            }
        }
        let mut out = Vec::with_capacity(self.nodes.len());
        rounded.canonical_into(rounded.root(), &mut out);
        Tree { nodes: out }
    }

    fn canonical_into(&self, i: usize, out: &mut Vec<Node>) -> u64 {
        let kind = self.nodes[i].kind;
        let start = out.len();
        let mut child_hashes = [0u64; 2];
        let mut child_ranges = [(0usize, 0usize); 2];
        let children: Vec<usize> = self.children(i).collect();
        for (k, &c) in children.iter().enumerate() {
            let s = out.len();
            child_hashes[k] = self.canonical_into(c, out);
            child_ranges[k] = (s, out.len());
        }
        if let NodeKind::Op(op) = kind
            && op.is_commutative()
            && children.len() == 2
            && child_hashes[1] < child_hashes[0]
        {
            let (a0, a1) = child_ranges[0];
            let first: Vec<Node> = out[a0..a1].to_vec();
            out.drain(a0..a1);
            out.extend_from_slice(&first);
            child_hashes.swap(0, 1);
        }
        let mut acc = kind_hash(kind);
        for h in child_hashes.iter().take(children.len()) {
            acc = mix(acc ^ h.rotate_left(17));
        }
        out.push(Node {
            kind,
            size: (out.len() - start + 1) as u32,
        });
        acc
    }

    /// Hash of [`Tree::canonical`] computed in one pass without building the canonical tree
    /// (GP hashes every bred individual; this keeps breeding allocation-light).
    /// Equal to `self.canonical(precision).hash()`.
    pub fn canonical_hash(&self, precision: Option<f64>) -> u64 {
        let mut stack = [0u64; 64];
        let mut sp = 0usize;
        for n in &self.nodes {
            let kind = match (n.kind, precision) {
                (NodeKind::Const(c), Some(p)) => NodeKind::Const(round_to(c, p)),
                (k, _) => k,
            };
            let arity = kind.arity();
            if sp < arity || sp - arity >= stack.len() {
                // Deeper than the buffer: the slow path gives the same value.
                return self.canonical(precision).hash();
            }
            let mut children = [0u64; 2];
            for slot in (0..arity).rev() {
                sp -= 1;
                children[slot] = stack[sp];
            }
            if let NodeKind::Op(op) = kind
                && op.is_commutative()
                && arity == 2
                && children[1] < children[0]
            {
                children.swap(0, 1);
            }
            let mut acc = kind_hash(kind);
            for h in children.iter().take(arity) {
                acc = mix(acc ^ h.rotate_left(17));
            }
            stack[sp] = acc;
            sp += 1;
        }
        if sp == 0 { 0 } else { stack[sp - 1] }
    }

    /// Round every constant to a multiple of `precision`.
    pub fn round_constants(&mut self, precision: f64) {
        for n in &mut self.nodes {
            if let NodeKind::Const(c) = n.kind {
                n.kind = NodeKind::Const(round_to(c, precision));
            }
        }
    }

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

fn mix(mut z: u64) -> u64 {
    // splitmix64's finaliser: cheap and well distributed.
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn kind_hash(kind: NodeKind) -> u64 {
    match kind {
        NodeKind::Const(c) => mix(0x1000_0000_0000_0001 ^ c.to_bits()),
        NodeKind::Input(k, i) => mix(0x2000_0000_0000_0000 ^ ((k as u64) << 32) ^ i as u64),
        NodeKind::Op(op) => mix(0x3000_0000_0000_0000 ^ op as u64),
    }
}

/// Round `x` to the nearest multiple of `precision`. For decimal precisions (0.01) the result is
/// the double nearest the decimal, so `0.07` prints as `0.07`.
pub fn round_to(x: f64, precision: f64) -> f64 {
    if precision.is_nan() || precision <= 0.0 || !x.is_finite() {
        return x;
    }
    let k = (x / precision).round();
    let inverse = 1.0 / precision;
    if (inverse - inverse.round()).abs() < 1e-9 * inverse {
        k / inverse.round()
    } else {
        k * precision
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

/// A control law's expression: one tree per output.
#[derive(Clone, Debug, PartialEq)]
pub struct Expr {
    outputs: Vec<Tree>,
    /// Whether the text form is `(root ...)`; kept so printing reproduces what was parsed.
    rooted: bool,
}

impl Expr {
    /// One tree per output. Several outputs always print as `(root ...)`.
    pub fn new(outputs: Vec<Tree>) -> Expr {
        assert!(!outputs.is_empty(), "an expression has at least one output");
        let rooted = outputs.len() > 1;
        Expr { outputs, rooted }
    }

    /// Like `new`, printing as `(root ...)` even for one output (the OpenMLC storage form).
    pub fn new_rooted(outputs: Vec<Tree>) -> Expr {
        assert!(!outputs.is_empty(), "an expression has at least one output");
        Expr {
            outputs,
            rooted: true,
        }
    }

    pub fn outputs(&self) -> &[Tree] {
        &self.outputs
    }

    pub fn outputs_mut(&mut self) -> &mut [Tree] {
        &mut self.outputs
    }

    pub fn into_outputs(self) -> Vec<Tree> {
        self.outputs
    }

    pub fn n_outputs(&self) -> usize {
        self.outputs.len()
    }

    pub fn is_rooted(&self) -> bool {
        self.rooted
    }

    /// Parse the OpenMLC LISP dialect without checking input indices against a layout.
    pub fn parse(text: &str) -> Result<Expr, ParseError> {
        Parser::new(text, None).parse_top()
    }

    /// Parse and check that every input exists in `layout`.
    pub fn parse_with_layout(text: &str, layout: &InputLayout) -> Result<Expr, ParseError> {
        Parser::new(text, Some(layout)).parse_top()
    }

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

    /// Maximum depth over the outputs (the `root` is not counted).
    pub fn depth(&self) -> u32 {
        self.outputs.iter().map(Tree::depth).max().unwrap_or(0)
    }

    /// Total number of nodes over the outputs.
    pub fn size(&self) -> usize {
        self.outputs.iter().map(Tree::len).sum()
    }

    /// The smallest layout holding every input the expression uses.
    pub fn required_layout(&self) -> InputLayout {
        let mut l = InputLayout::default();
        for n in self.outputs.iter().flat_map(|t| t.nodes()) {
            if let NodeKind::Input(k, i) = n.kind {
                let need = i as usize + 1;
                let slot = match k {
                    InputKind::Sensor => &mut l.sensors,
                    InputKind::Harmonic => &mut l.harmonics,
                    InputKind::LastActuation => &mut l.last_actuation,
                    InputKind::Filtered => &mut l.filtered,
                };
                *slot = (*slot).max(need);
            }
        }
        l
    }

    /// Check every input against `layout`; the first one out of range is returned.
    pub fn check_layout(&self, layout: &InputLayout) -> Result<(), (InputKind, u16)> {
        for n in self.outputs.iter().flat_map(|t| t.nodes()) {
            if let NodeKind::Input(k, i) = n.kind
                && layout.position(k, i as usize).is_none()
            {
                return Err((k, i));
            }
        }
        Ok(())
    }

    /// Structural hash with exact constants.
    pub fn structural_hash(&self) -> u64 {
        self.outputs
            .iter()
            .fold(0x51ed_270b_u64, |acc, t| mix(acc ^ t.hash()))
    }

    /// The canonical form (see [`Tree::canonical`]); `rooted` is a printing detail and is dropped.
    pub fn canonical(&self, precision: Option<f64>) -> Expr {
        Expr::new(
            self.outputs
                .iter()
                .map(|t| t.canonical(precision))
                .collect(),
        )
    }

    /// Hash of the canonical form: equal for laws GP must treat as duplicates.
    pub fn canonical_hash(&self, precision: Option<f64>) -> u64 {
        // Same value as `self.canonical(precision).structural_hash()` (tested), one pass per tree.
        self.outputs.iter().fold(0x51ed_270b_u64, |acc, t| {
            mix(acc ^ t.canonical_hash(precision))
        })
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
    #[error("input {letter}{index} out of range: the layout has {count} {letter} input(s) ({letter}0..{letter}{last})", last = count.saturating_sub(1))]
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

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Expr {
        Expr::parse(s).unwrap_or_else(|e| panic!("{s}: {e}"))
    }

    #[test]
    fn parse_print_round_trip() {
        for s in [
            "(+ (* 0.53 S0) (sin S1))",
            "(root (* S0 -0.5) (tanh (/ H0 B1)))",
            "(root S0)",
            "S3",
            "-1.5e-7",
            "(log (exp (cos F2)))",
            "(- 1e300 -0)",
        ] {
            assert_eq!(p(s).to_string(), s);
        }
        assert_eq!(p("( +   S0\n 2.1080 )").to_string(), "(+ S0 2.108)");
        assert_eq!(p("(+ S0 1E3)").to_string(), "(+ S0 1000)");
    }

    #[test]
    fn sizes_depths_and_children() {
        let e = p("(+ (* 0.53 S0) (sin S1))");
        let t = &e.outputs()[0];
        assert_eq!(t.len(), 6);
        assert_eq!(t.depth(), 3);
        assert_eq!(t.children(5).collect::<Vec<_>>(), vec![2, 4]);
        assert_eq!(t.subtree(2), 0..3);
        assert_eq!(t.subtree_depths(), vec![1, 1, 2, 1, 2, 3]);
        assert_eq!(t.levels(), vec![3, 3, 2, 3, 2, 1]);
        assert_eq!(p("S0").depth(), 1);
    }

    #[test]
    fn replace_subtree_fixes_sizes() {
        let e = p("(+ (* 0.53 S0) (sin S1))");
        let t = &e.outputs()[0];
        let r = p("(cos (exp S2))").into_outputs().remove(0);
        let n = t.replace_subtree(1, &r);
        assert_eq!(n.to_lisp(), "(+ (* 0.53 (cos (exp S2))) (sin S1))");
        let rebuilt = Tree::from_postfix(n.nodes().iter().map(|x| x.kind)).unwrap();
        assert_eq!(rebuilt, n);
    }

    #[test]
    fn canonical_orders_commutative_operands_and_rounds() {
        let a = p("(+ S0 (* 0.531 S1))");
        let b = p("(+ (* S1 0.529) S0)");
        assert_ne!(a.structural_hash(), b.structural_hash());
        assert_eq!(a.canonical_hash(Some(0.01)), b.canonical_hash(Some(0.01)));
        assert_ne!(a.canonical_hash(None), b.canonical_hash(None));
        // Subtraction is not commutative.
        assert_ne!(
            p("(- S0 S1)").canonical_hash(None),
            p("(- S1 S0)").canonical_hash(None)
        );
        let c = a.canonical(Some(0.01));
        let t = &c.outputs()[0];
        assert_eq!(
            Tree::from_postfix(t.nodes().iter().map(|x| x.kind)).unwrap(),
            *t
        );
    }

    #[test]
    fn one_pass_canonical_hash_equals_the_canonical_tree_hash() {
        for s in [
            "(+ S0 (* 0.531 S1))",
            "(root (* (+ S1 S0) (sin (* S2 -0.333))) (- (/ S0 1.005) (+ 0.5 S2)))",
            "(* (* S0 S1) (* S1 S0))",
            "S0",
            "0.25",
        ] {
            let e = p(s);
            for prec in [None, Some(0.01)] {
                assert_eq!(
                    e.canonical_hash(prec),
                    e.canonical(prec).structural_hash(),
                    "{s}"
                );
                for t in e.outputs() {
                    assert_eq!(t.canonical_hash(prec), t.canonical(prec).hash(), "{s}");
                }
            }
        }
    }

    #[test]
    fn buffered_depth_and_hash_agree_with_the_heap_paths_on_deep_trees() {
        // A right-leaning chain keeps every left operand pending: beyond the 64-slot buffer.
        let mut s = String::from("S0");
        for i in 0..100 {
            s = format!("(+ {}.5 {s})", i % 3);
        }
        let e = p(&s);
        let t = &e.outputs()[0];
        assert_eq!(t.depth(), 101);
        assert_eq!(t.depth(), t.depth_heap());
        assert_eq!(t.canonical_hash(Some(0.1)), t.canonical(Some(0.1)).hash());
        let shallow = &p("(* (sin S0) (+ S1 0.5))").outputs()[0].clone();
        assert_eq!(shallow.depth(), shallow.depth_heap());
    }

    #[test]
    fn rounding_gives_the_nearest_decimal() {
        assert_eq!(round_to(0.0701, 0.01), 0.07);
        assert_eq!(round_to(-0.996, 0.01), -1.0);
        assert_eq!(round_to(0.123456, 0.001), 0.123);
    }

    #[test]
    fn infix() {
        assert_eq!(
            p("(+ (* 0.53 S0) (sin S1))").to_infix(),
            "0.53 * S0 + sin(S1)"
        );
        assert_eq!(p("(- S0 (- S1 S2))").to_infix(), "S0 - (S1 - S2)");
        assert_eq!(p("(* (+ S0 S1) -2)").to_infix(), "(S0 + S1) * (-2)");
        assert_eq!(p("(root S0 (exp B0))").to_infix(), "b0 = S0; b1 = exp(B0)");
    }

    fn err(s: &str) -> ParseError {
        Expr::parse(s).expect_err(s)
    }

    #[test]
    fn errors_name_column_and_expectation() {
        let e = err("(+ S0 (sinh S1))");
        assert_eq!(e.column, 8);
        assert!(matches!(e.kind, ParseErrorKind::UnknownOperator { .. }));
        assert!(e.to_string().contains("sinh"));
        assert!(matches!(err("").kind, ParseErrorKind::Empty));
        assert!(matches!(err("   ").kind, ParseErrorKind::Empty));
        let e = err("(+ S0 (sin S1)");
        assert_eq!(
            (e.column, e.kind),
            (1, ParseErrorKind::Unclosed { open: 1 })
        );
        let e = err("(+ S0 S1))");
        assert_eq!((e.column, e.kind), (10, ParseErrorKind::UnexpectedClose));
        let e = err("(sin S0 S1)");
        assert_eq!(e.column, 2);
        assert!(matches!(
            e.kind,
            ParseErrorKind::WrongArity {
                expected: 1,
                found: 2,
                ..
            }
        ));
        let e = err("(+ S0 S1) S2");
        assert_eq!((e.column, e.kind), (11, ParseErrorKind::TrailingText));
        let e = err("(+ S0 abc)");
        assert_eq!(e.column, 7);
        assert!(matches!(e.kind, ParseErrorKind::InvalidToken { .. }));
        let e = err("(+ S0 sin)");
        assert!(matches!(e.kind, ParseErrorKind::OperatorAsOperand { .. }));
        let e = err("(() S0)");
        assert_eq!((e.column, e.kind), (2, ParseErrorKind::MissingOperator));
        let e = err("(+ S0 (root S1))");
        assert_eq!((e.column, e.kind), (8, ParseErrorKind::NestedRoot));
        let e = err("(root)");
        assert_eq!((e.column, e.kind), (6, ParseErrorKind::EmptyRoot));
        let e = err("(+ S0 1e999)");
        assert!(matches!(e.kind, ParseErrorKind::NonFiniteConstant { .. }));
        let e = err("(+ S0 inf)");
        assert!(matches!(e.kind, ParseErrorKind::InvalidToken { .. }));
        let deep = "(sin ".repeat(300) + "S0" + &")".repeat(300);
        assert!(matches!(err(&deep).kind, ParseErrorKind::TooDeep));
        let layout = InputLayout::sensors(2);
        let e = Expr::parse_with_layout("(+ S0 S2)", &layout).unwrap_err();
        assert_eq!(e.column, 7);
        assert_eq!(
            e.kind,
            ParseErrorKind::InputOutOfRange {
                letter: 'S',
                index: 2,
                count: 2
            }
        );
        assert!(e.to_string().contains("S0..S1"));
    }

    #[test]
    fn columns_count_characters_not_bytes() {
        let e = err("(+ µ S0)");
        assert_eq!(e.column, 4);
        let e = err("(+ S0 S1) µ");
        assert_eq!(e.column, 11);
    }

    #[test]
    fn required_layout() {
        let e = p("(root (+ S3 H1) (* B0 F5))");
        assert_eq!(
            e.required_layout(),
            InputLayout {
                sensors: 4,
                harmonics: 2,
                last_actuation: 1,
                filtered: 6
            }
        );
    }
}
