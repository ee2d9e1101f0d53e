//! Expressions as flat postfix node vectors (Operon-style): every node carries the size of its
//! subtree, so a subtree is a slice, crossover is a splice and hashing is one pass.
//! Also the OpenMLC LISP dialect (parse and print, round trip exact), the infix printer, depth,
//! size, a structural (Merkle) hash and the canonical form used for duplicate detection.
//!
//! This file holds the nodes, trees and their editing; `hash` the hashes and the canonical
//! form, `print` the LISP and infix printers, `parse` the LISP parser.
//! Knows nothing of plants, the JIT or the store.

use std::ops::Range;

use thiserror::Error;

use crate::gp::ops::Op;
use crate::law::{InputKind, InputLayout};

mod code;
mod hash;
mod parse;
mod print;
#[cfg(test)]
mod tests;

pub use code::{Lang, prelude as code_prelude};
pub use hash::round_to;
pub use parse::{MAX_PARSE_NESTING, ParseError, ParseErrorKind};
pub use print::format_constant;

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

    /// Round every constant to a multiple of `precision`.
    pub fn round_constants(&mut self, precision: f64) {
        for n in &mut self.nodes {
            if let NodeKind::Const(c) = n.kind {
                n.kind = NodeKind::Const(round_to(c, precision));
            }
        }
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
}
