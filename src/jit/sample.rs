//! Seeded random laws of a chosen size and the edge-case input values, for the JIT's tests,
//! `mlc bench` and the criterion benches. This is a measuring tool, not GP's initialisation
//! (that lives in `gp`): it must stay deterministic for a seed and never be used to breed laws.

use rand::RngExt;

use crate::gp::expr::{Expr, NodeKind, Tree, round_to};
use crate::gp::ops::Op;
use crate::law::{InputKind, InputLayout};

/// Inputs where protected operators switch branches, overflow, underflow or meet non-numbers:
/// the values the JIT/interpreter equivalence is checked on most.
pub const EDGE_VALUES: [f64; 23] = [
    0.0,
    -0.0,
    1e-4,
    -1e-4,
    1e-3,
    -1e-3,
    9.999e-4,
    -9.999e-4,
    1.0,
    -1.0,
    700.0,
    -700.0,
    710.0,
    -710.0,
    1e-310,
    -1e-310,
    1e300,
    -1e300,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    f64::MAX,
    f64::MIN_POSITIVE,
];

/// Draws random trees with an exact node count from an operator set.
#[derive(Clone, Debug)]
pub struct LawSampler<'a> {
    pub ops: &'a [Op],
    /// Inputs the leaves may use (every kind with a non-zero count).
    pub layout: InputLayout,
    /// Probability that a leaf is a constant rather than an input.
    pub const_prob: f64,
    /// Constants are uniform in `[-const_range, const_range]` ...
    pub const_range: f64,
    /// ... rounded to this precision (the paper: 0.01).
    pub precision: Option<f64>,
}

impl<'a> LawSampler<'a> {
    /// The paper's constants (`[-1, 1]`, 0.01) over `sensors` sensor inputs.
    pub fn new(ops: &'a [Op], sensors: usize) -> LawSampler<'a> {
        LawSampler {
            ops,
            layout: InputLayout::sensors(sensors),
            const_prob: 0.5,
            const_range: 1.0,
            precision: Some(0.01),
        }
    }

    fn has_unary(&self) -> bool {
        self.ops.iter().any(|o| o.arity() == 1)
    }

    fn has_binary(&self) -> bool {
        self.ops.iter().any(|o| o.arity() == 2)
    }

    /// Whether a tree of exactly `n` nodes can be built from this operator set.
    pub fn feasible(&self, n: usize) -> bool {
        match n {
            0 => false,
            1 => true,
            _ if self.has_unary() => true,
            _ => self.has_binary() && n % 2 == 1,
        }
    }

    /// The nearest node count `>= n` that [`feasible`](Self::feasible) accepts.
    pub fn feasible_size(&self, n: usize) -> usize {
        (n.max(1)..n.max(1) + 3)
            .find(|&m| self.feasible(m))
            .unwrap_or(1)
    }

    /// A random tree of exactly `n` nodes (`n` rounded up to a feasible size).
    pub fn tree(&self, rng: &mut impl rand::Rng, n: usize) -> Tree {
        let mut kinds = Vec::with_capacity(n);
        self.grow(rng, self.feasible_size(n), &mut kinds);
        Tree::from_postfix(kinds).expect("grow emits one complete tree")
    }

    /// A random law with `outputs` trees of `n` nodes each.
    pub fn expr(&self, rng: &mut impl rand::Rng, n: usize, outputs: usize) -> Expr {
        let trees = (0..outputs.max(1)).map(|_| self.tree(rng, n)).collect();
        Expr::new(trees)
    }

    fn grow(&self, rng: &mut impl rand::Rng, n: usize, out: &mut Vec<NodeKind>) {
        if n <= 1 || self.ops.is_empty() {
            out.push(self.leaf(rng));
            return;
        }
        let unary_ok = self.feasible(n - 1);
        let binary_ok = n >= 3 && (1..n - 1).any(|l| self.feasible(l) && self.feasible(n - 1 - l));
        let candidates: Vec<Op> = self
            .ops
            .iter()
            .copied()
            .filter(|o| if o.arity() == 1 { unary_ok } else { binary_ok })
            .collect();
        if candidates.is_empty() {
            out.push(self.leaf(rng));
            return;
        }
        let op = candidates[rng.random_range(0..candidates.len())];
        if op.arity() == 1 {
            self.grow(rng, n - 1, out);
        } else {
            let splits: Vec<usize> = (1..n - 1)
                .filter(|&l| self.feasible(l) && self.feasible(n - 1 - l))
                .collect();
            let left = splits[rng.random_range(0..splits.len())];
            self.grow(rng, left, out);
            self.grow(rng, n - 1 - left, out);
        }
        out.push(NodeKind::Op(op));
    }

    fn leaf(&self, rng: &mut impl rand::Rng) -> NodeKind {
        let kinds: Vec<(InputKind, usize)> = InputKind::ALL
            .into_iter()
            .map(|k| (k, self.layout.count(k)))
            .filter(|&(_, c)| c > 0)
            .collect();
        if kinds.is_empty() || rng.random_bool(self.const_prob.clamp(0.0, 1.0)) {
            let r = self.const_range.abs();
            let c = if r > 0.0 {
                rng.random_range(-r..=r)
            } else {
                0.0
            };
            let c = self.precision.map_or(c, |p| round_to(c, p));
            return NodeKind::Const(c);
        }
        let (kind, count) = kinds[rng.random_range(0..kinds.len())];
        NodeKind::Input(
            kind,
            rng.random_range(0..count.min(u16::MAX as usize + 1)) as u16,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::ops::{ALL_OPS, ARITH_OPS};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sizes_are_exact_and_deterministic() {
        for ops in [&ARITH_OPS[..], &ALL_OPS[..]] {
            let s = LawSampler::new(ops, 3);
            for n in [1, 10, 11, 30, 31, 100, 101] {
                let mut a = ChaCha8Rng::seed_from_u64(7);
                let mut b = ChaCha8Rng::seed_from_u64(7);
                let t = s.tree(&mut a, n);
                assert_eq!(t.len(), s.feasible_size(n), "{ops:?} {n}");
                assert!(t.len() >= n && t.len() <= n + 1);
                assert_eq!(t, s.tree(&mut b, n));
            }
        }
    }

    #[test]
    fn leaves_respect_the_layout() {
        let mut s = LawSampler::new(&ALL_OPS, 2);
        s.layout.filtered = 1;
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..50 {
            let e = s.expr(&mut rng, 31, 2);
            assert!(e.check_layout(&s.layout).is_ok());
            assert_eq!(e.n_outputs(), 2);
        }
    }
}
