//! Hashing and the canonical form: the Merkle hash of every subtree (leaves first, each node
//! mixing its kind with its children's hashes), the canonical form GP uses for duplicate
//! detection (constants rounded to the campaign's precision, commutative operands ordered by
//! hash) and its one-pass hash. The values are stored (individuals are keyed by them), so they
//! change only on purpose.

use super::{Expr, Node, NodeKind, Tree};

impl Tree {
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

impl Expr {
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
