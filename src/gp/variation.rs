//! Variation operators on laws: crossover (subtree swap within the same output index) and the four
//! mutation kinds (subtree replacement, constant perturbation, hoist, shrink). Each works on one
//! randomly chosen output tree and returns `None` when it cannot meet the depth and size limits
//! within the configured attempts; the caller then falls back to replication. A returned law
//! always meets the limits. Never touches costs or the population.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::gp::config::{GpConfig, MutationWeights};
use crate::gp::expr::{Expr, NodeKind, Tree};
use crate::gp::random::{Generator, Method};

/// The four mutation kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MutationKind {
    /// Cut a random subtree and grow a new one in its place (same generator as the first generation).
    Subtree,
    /// Move one constant to a nearby grid value (within +-10 % of the range, range and precision kept).
    Constant,
    /// A random subtree (deep enough for the minimum depth) becomes the whole tree.
    Hoist,
    /// A random operator's subtree is replaced by a random leaf.
    Shrink,
}

impl MutationKind {
    pub const ALL: [MutationKind; 4] = [
        MutationKind::Subtree,
        MutationKind::Constant,
        MutationKind::Hoist,
        MutationKind::Shrink,
    ];
}

/// Koza's bias: crossover points are operators 90 % of the time (leaves would make most swaps
/// trivial).
const INTERNAL_BIAS: f64 = 0.9;

/// The variation operators of one config.
#[derive(Clone, Debug)]
pub struct Variation {
    generator: Generator,
    weights: [f64; 4],
    retries: usize,
}

impl Variation {
    pub fn new(config: &GpConfig) -> Variation {
        let MutationWeights {
            subtree,
            constant,
            hoist,
            shrink,
        } = config.mutation_weights;
        Variation {
            generator: Generator::new(config),
            weights: [subtree, constant, hoist, shrink],
            retries: config.retries.max(1),
        }
    }

    pub fn generator(&self) -> &Generator {
        &self.generator
    }

    /// Whether every output tree of `expr` meets the limits (and the output count is right).
    pub fn fits(&self, expr: &Expr) -> bool {
        expr.n_outputs() == self.generator.n_outputs()
            && expr.outputs().iter().all(|t| self.generator.fits(t))
    }

    /// A mutation kind drawn by the configured weights.
    pub fn mutation_kind(&self, rng: &mut ChaCha8Rng) -> MutationKind {
        let total: f64 = self.weights.iter().sum();
        if total <= 0.0 {
            return MutationKind::Subtree;
        }
        let mut x = rng.random_range(0.0..total);
        for (k, w) in MutationKind::ALL.iter().zip(self.weights) {
            if x < w {
                return *k;
            }
            x -= w;
        }
        // Rounding at the top end.
        *MutationKind::ALL
            .iter()
            .zip(self.weights)
            .rev()
            .find(|(_, w)| *w > 0.0)
            .map(|(k, _)| k)
            .unwrap_or(&MutationKind::Subtree)
    }

    /// Swap random subtrees of the same output tree of `a` and `b`; both children meet the limits
    /// or, after `retries` attempts, `None`.
    pub fn crossover(&self, rng: &mut ChaCha8Rng, a: &Expr, b: &Expr) -> Option<(Expr, Expr)> {
        let k = rng.random_range(0..a.n_outputs().min(b.n_outputs()));
        let (ta, tb) = (&a.outputs()[k], &b.outputs()[k]);
        let (la, da) = (ta.levels(), ta.subtree_depths());
        let (lb, db) = (tb.levels(), tb.subtree_depths());
        let g = &self.generator;
        for _ in 0..self.retries {
            let i = pick_point(rng, ta);
            let j = pick_point(rng, tb);
            // Cheap checks first: the deepest path through the swapped point and the sizes.
            if la[i] - 1 + db[j] > g.max_depth() || lb[j] - 1 + da[i] > g.max_depth() {
                continue;
            }
            let (si, sj) = (ta.nodes()[i].size as usize, tb.nodes()[j].size as usize);
            if ta.len() - si + sj > g.max_size() || tb.len() - sj + si > g.max_size() {
                continue;
            }
            let ca = ta.replace_subtree(i, &tb.subtree_tree(j));
            let cb = tb.replace_subtree(j, &ta.subtree_tree(i));
            if g.fits(&ca) && g.fits(&cb) {
                return Some((with_output(a, k, ca), with_output(b, k, cb)));
            }
        }
        None
    }

    /// Mutate one random output tree of `a` with `kind`; `None` when the kind does not apply (no
    /// constant to perturb, no subtree deep enough to hoist) or the limits fail `retries` times.
    pub fn mutate(&self, rng: &mut ChaCha8Rng, a: &Expr, kind: MutationKind) -> Option<Expr> {
        let k = rng.random_range(0..a.n_outputs());
        let t = &a.outputs()[k];
        let new = match kind {
            MutationKind::Subtree => self.subtree_mutation(rng, t),
            MutationKind::Constant => self.constant_mutation(rng, t),
            MutationKind::Hoist => self.hoist(rng, t),
            MutationKind::Shrink => self.shrink(rng, t),
        }?;
        debug_assert!(self.generator.fits(&new));
        Some(with_output(a, k, new))
    }

    fn subtree_mutation(&self, rng: &mut ChaCha8Rng, t: &Tree) -> Option<Tree> {
        let g = &self.generator;
        let levels = t.levels();
        for _ in 0..self.retries {
            let i = rng.random_range(0..t.len());
            // The new subtree may reach the maximum depth from where it hangs.
            let room = g.max_depth() + 1 - levels[i];
            let sub = g.subtree(rng, Method::Grow, 1, room);
            let new = t.replace_subtree(i, &sub);
            if g.fits(&new) {
                return Some(new);
            }
        }
        None
    }

    fn constant_mutation(&self, rng: &mut ChaCha8Rng, t: &Tree) -> Option<Tree> {
        let g = &self.generator;
        let consts: Vec<usize> = t.constants().collect();
        let (lo, hi) = g.grid();
        if consts.is_empty() || lo == hi {
            return None;
        }
        let i = consts[rng.random_range(0..consts.len())];
        let NodeKind::Const(c) = t.nodes()[i].kind else {
            return None;
        };
        let old = g.grid_index(c);
        let width = ((hi - lo) / 10).max(1);
        let step = rng.random_range(1..=width) * if rng.random_bool(0.5) { 1 } else { -1 };
        let mut k = (old + step).clamp(lo, hi);
        if k == old {
            // Pushed against an end of the range: go the other way.
            k = (old - step).clamp(lo, hi);
        }
        let mut new = t.clone();
        new.set_constant(i, g.grid_value(k));
        Some(new)
    }

    fn hoist(&self, rng: &mut ChaCha8Rng, t: &Tree) -> Option<Tree> {
        let g = &self.generator;
        let depths = t.subtree_depths();
        let root = t.root();
        let candidates: Vec<usize> = (0..root)
            .filter(|&i| depths[i] >= g.min_depth() && !t.nodes()[i].kind.is_leaf())
            .collect();
        if candidates.is_empty() {
            return None;
        }
        let i = candidates[rng.random_range(0..candidates.len())];
        Some(t.subtree_tree(i))
    }

    fn shrink(&self, rng: &mut ChaCha8Rng, t: &Tree) -> Option<Tree> {
        let g = &self.generator;
        let ops: Vec<usize> = (0..t.len())
            .filter(|&i| !t.nodes()[i].kind.is_leaf())
            .collect();
        if ops.is_empty() {
            return None;
        }
        for _ in 0..self.retries {
            let i = ops[rng.random_range(0..ops.len())];
            let new = t.replace_subtree(i, &Tree::leaf(g.leaf(rng)));
            if g.fits(&new) {
                return Some(new);
            }
        }
        None
    }
}

fn pick_point(rng: &mut ChaCha8Rng, t: &Tree) -> usize {
    let n = t.len();
    if n > 1 && rng.random_bool(INTERNAL_BIAS) {
        // Operators are a minority of nodes; rejection sampling stays cheap.
        loop {
            let i = rng.random_range(0..n);
            if !t.nodes()[i].kind.is_leaf() {
                return i;
            }
        }
    }
    rng.random_range(0..n)
}

fn with_output(e: &Expr, k: usize, tree: Tree) -> Expr {
    // Clone only the trees that stay.
    let mut tree = Some(tree);
    let outputs: Vec<Tree> = e
        .outputs()
        .iter()
        .enumerate()
        .map(|(j, t)| {
            if j == k {
                tree.take().unwrap_or_else(|| t.clone())
            } else {
                t.clone()
            }
        })
        .collect();
    if e.is_rooted() {
        Expr::new_rooted(outputs)
    } else {
        Expr::new(outputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::random::{Purpose, stream};
    use crate::law::InputLayout;

    #[test]
    fn each_mutation_kind_changes_one_tree_within_limits() {
        let c = GpConfig {
            inputs: InputLayout::sensors(2),
            outputs: 2,
            ..GpConfig::default()
        };
        let v = Variation::new(&c);
        let mut rng = stream(3, Purpose::Breed, &[1]);
        for kind in MutationKind::ALL {
            let mut applied = 0;
            for _ in 0..200 {
                let a = v.generator().expr(&mut rng, Method::Grow, 6);
                if let Some(m) = v.mutate(&mut rng, &a, kind) {
                    applied += 1;
                    assert!(v.fits(&m), "{kind:?}: {m}");
                    let changed = (0..2).filter(|&k| a.outputs()[k] != m.outputs()[k]).count();
                    assert!(changed <= 1, "{kind:?} changed {changed} trees");
                    if kind == MutationKind::Constant {
                        assert_eq!(changed, 1);
                    }
                }
            }
            assert!(applied > 50, "{kind:?} applied only {applied} times of 200");
        }
    }

    #[test]
    fn crossover_swaps_within_the_same_output() {
        let c = GpConfig {
            inputs: InputLayout::sensors(2),
            outputs: 2,
            ..GpConfig::default()
        };
        let v = Variation::new(&c);
        let mut rng = stream(4, Purpose::Breed, &[1]);
        let mut done = 0;
        for _ in 0..200 {
            let a = v.generator().expr(&mut rng, Method::Grow, 6);
            let b = v.generator().expr(&mut rng, Method::Grow, 6);
            if let Some((ca, cb)) = v.crossover(&mut rng, &a, &b) {
                done += 1;
                assert!(v.fits(&ca) && v.fits(&cb));
                // The untouched output is the parent's; total size is conserved per output.
                let k = (0..2).find(|&k| {
                    ca.outputs()[k] != a.outputs()[k] || cb.outputs()[k] != b.outputs()[k]
                });
                if let Some(k) = k {
                    let o = 1 - k;
                    assert_eq!(ca.outputs()[o], a.outputs()[o]);
                    assert_eq!(cb.outputs()[o], b.outputs()[o]);
                    assert_eq!(
                        ca.outputs()[k].len() + cb.outputs()[k].len(),
                        a.outputs()[k].len() + b.outputs()[k].len()
                    );
                }
            }
        }
        assert!(done > 150, "crossover succeeded only {done} of 200 times");
    }
}
