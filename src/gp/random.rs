//! Random laws and random streams. Trees come from the *full* and *grow* methods (ramped
//! half-and-half for the first generation), MIMO-aware (one tree per output, each within the depth
//! and size limits); constants lie on the config's grid. Every random stream is a ChaCha8 seeded
//! from (campaign seed, purpose, generation, ...) through [`derive_seed`], so no stream depends on
//! the order in which anything else happened. Also the behavioural fingerprint (outputs on 1000
//! fixed random inputs to 6 significant digits). Never uses an unseeded source.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::gp::config::GpConfig;
use crate::gp::expr::{Expr, NodeKind, Tree, round_to};
use crate::gp::interp::Interpreter;
use crate::gp::ops::Op;
use crate::law::{InputKind, InputLayout, Law};

/// What a random stream is for; part of its seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u64)]
pub enum Purpose {
    /// The random first generation.
    Initial = 1,
    /// Breeding generation `g` from generation `g - 1`.
    Breed = 2,
    /// The seed handed to the evaluator (plant noise).
    Evaluation = 3,
    /// The fixed input points of the behavioural fingerprint.
    Fingerprint = 4,
}

fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A 64-bit seed from the campaign seed, a purpose and any number of indices (generation, slot,
/// repetition, ...). Different argument lists give unrelated seeds.
pub fn derive_seed(seed: u64, purpose: Purpose, indices: &[u64]) -> u64 {
    let mut h = splitmix(seed ^ splitmix(purpose as u64));
    for &i in indices {
        h = splitmix(h ^ splitmix(i.wrapping_add(0x632b_e59b_d9b4_e019)));
    }
    h
}

/// The ChaCha8 stream for one purpose and index list.
pub fn stream(seed: u64, purpose: Purpose, indices: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, purpose, indices))
}

/// Tree construction method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Every leaf exactly at the given depth.
    Full,
    /// Leaves anywhere between the minimum and the given depth.
    Grow,
}

/// Random trees and leaves for one config (operator set, inputs, constant grid, limits).
#[derive(Clone, Debug)]
pub struct Generator {
    ops: Vec<Op>,
    inputs: Vec<NodeKind>,
    grid: (i64, i64),
    precision: f64,
    input_probability: f64,
    leaf_probability: f64,
    min_depth: u32,
    max_depth: u32,
    max_size: usize,
    outputs: usize,
}

impl Generator {
    /// Assumes a validated config (an unknown operator set falls back to the paper's).
    pub fn new(config: &GpConfig) -> Generator {
        let ops = config
            .op_set()
            .unwrap_or(&crate::gp::ops::PAPER_OPS)
            .to_vec();
        let layout = config.inputs;
        let mut inputs = Vec::with_capacity(layout.len());
        for kind in InputKind::ALL {
            for i in 0..layout.count(kind) {
                inputs.push(NodeKind::Input(kind, i as u16));
            }
        }
        Generator {
            ops,
            inputs,
            grid: config.constants.grid(),
            precision: config.constants.precision,
            input_probability: config.input_probability,
            leaf_probability: config.leaf_probability,
            min_depth: config.depth.min,
            max_depth: config.depth.max,
            max_size: config.max_size,
            outputs: config.outputs,
        }
    }

    pub fn min_depth(&self) -> u32 {
        self.min_depth
    }

    pub fn max_depth(&self) -> u32 {
        self.max_depth
    }

    pub fn max_size(&self) -> usize {
        self.max_size
    }

    pub fn n_outputs(&self) -> usize {
        self.outputs
    }

    /// Whether a tree meets the depth and size limits.
    pub fn fits(&self, tree: &Tree) -> bool {
        if tree.len() > self.max_size {
            return false;
        }
        let d = tree.depth();
        d >= self.min_depth && d <= self.max_depth
    }

    /// The grid index range of constants.
    pub fn grid(&self) -> (i64, i64) {
        self.grid
    }

    /// The constant at grid index `k` (the double nearest `k * precision`).
    pub fn grid_value(&self, k: i64) -> f64 {
        let v = round_to(k as f64 * self.precision, self.precision);
        // -0.0 and 0.0 would hash differently.
        if v == 0.0 { 0.0 } else { v }
    }

    /// The grid index nearest `c`.
    pub fn grid_index(&self, c: f64) -> i64 {
        ((c / self.precision).round() as i64).clamp(self.grid.0, self.grid.1)
    }

    pub fn constant(&self, rng: &mut ChaCha8Rng) -> f64 {
        self.grid_value(rng.random_range(self.grid.0..=self.grid.1))
    }

    pub fn leaf(&self, rng: &mut ChaCha8Rng) -> NodeKind {
        if !self.inputs.is_empty() && rng.random_bool(self.input_probability) {
            self.inputs[rng.random_range(0..self.inputs.len())]
        } else {
            NodeKind::Const(self.constant(rng))
        }
    }

    fn op(&self, rng: &mut ChaCha8Rng) -> Op {
        self.ops[rng.random_range(0..self.ops.len())]
    }

    /// Append a random subtree in postfix order: operators down to level `min` (relative, 1 = this
    /// node), a leaf at `max`, in between a leaf with `leaf_probability` (grow) or never (full).
    fn build(
        &self,
        rng: &mut ChaCha8Rng,
        level: u32,
        min: u32,
        max: u32,
        full: bool,
    ) -> Vec<NodeKind> {
        let mut out = Vec::new();
        self.build_into(rng, level, min, max, full, &mut out);
        out
    }

    fn build_into(
        &self,
        rng: &mut ChaCha8Rng,
        level: u32,
        min: u32,
        max: u32,
        full: bool,
        out: &mut Vec<NodeKind>,
    ) {
        let leaf = if level >= max {
            true
        } else if level < min || full {
            false
        } else {
            rng.random_bool(self.leaf_probability)
        };
        if leaf {
            out.push(self.leaf(rng));
            return;
        }
        let op = self.op(rng);
        for _ in 0..op.arity() {
            self.build_into(rng, level + 1, min, max, full, out);
        }
        out.push(NodeKind::Op(op));
    }

    /// A random subtree of depth between `min` and `max` (both >= 1).
    pub fn subtree(&self, rng: &mut ChaCha8Rng, method: Method, min: u32, max: u32) -> Tree {
        let max = max.max(1);
        let min = min.clamp(1, max);
        let kinds = match method {
            Method::Full => self.build(rng, 1, max, max, true),
            Method::Grow => self.build(rng, 1, min, max, false),
        };
        Tree::from_postfix(kinds).expect("generator emits complete postfix trees")
    }

    /// A random output tree within the limits: `depth` is the full depth or the grow ceiling
    /// (clamped to the limits). Trees above the size limit are redrawn (a few times, then the
    /// grow method at the minimum depth, which is always small).
    pub fn tree(&self, rng: &mut ChaCha8Rng, method: Method, depth: u32) -> Tree {
        let depth = depth.clamp(self.min_depth, self.max_depth);
        for _ in 0..20 {
            let t = self.subtree(rng, method, self.min_depth, depth);
            if t.len() <= self.max_size {
                return t;
            }
        }
        loop {
            let t = self.subtree(rng, Method::Full, self.min_depth, self.min_depth);
            if t.len() <= self.max_size {
                return t;
            }
        }
    }

    /// A random law: one tree per output, same method and depth for each.
    pub fn expr(&self, rng: &mut ChaCha8Rng, method: Method, depth: u32) -> Expr {
        Expr::new(
            (0..self.outputs)
                .map(|_| self.tree(rng, method, depth))
                .collect(),
        )
    }

    /// Method and depth of slot `i` under ramped half-and-half: depths cycle over
    /// `min..=max`, and each depth alternates full and grow.
    pub fn ramp(&self, i: usize) -> (Method, u32) {
        let k = (self.max_depth - self.min_depth + 1) as usize;
        let depth = self.min_depth + (i % k) as u32;
        let method = if (i / k).is_multiple_of(2) {
            Method::Full
        } else {
            Method::Grow
        };
        (method, depth)
    }
}

/// Number of fixed input points of the behavioural fingerprint.
pub const FINGERPRINT_POINTS: usize = 1000;
/// Inputs of the fingerprint are uniform in `[-FINGERPRINT_SCALE, FINGERPRINT_SCALE]`: the scale of
/// sensor fluctuations (u' of order 1 m/s), harmonic inputs (exactly [-1, 1]) and actuation commands.
pub const FINGERPRINT_SCALE: f64 = 1.0;
/// Fixed seed of the fingerprint points: the same points for every campaign, so fingerprints are
/// comparable across campaigns.
pub const FINGERPRINT_SEED: u64 = 0x6d6c_635f_6670_7473;

/// Behavioural fingerprints: hash of a law's outputs on fixed random inputs, each output rounded
/// to 6 significant digits (NaN and infinities have their own codes).
#[derive(Clone, Debug)]
pub struct Fingerprinter {
    layout: InputLayout,
    points: Vec<f64>,
}

impl Fingerprinter {
    pub fn new(layout: InputLayout) -> Fingerprinter {
        let mut rng = stream(
            FINGERPRINT_SEED,
            Purpose::Fingerprint,
            &[layout.len() as u64],
        );
        let points = (0..FINGERPRINT_POINTS * layout.len())
            .map(|_| rng.random_range(-FINGERPRINT_SCALE..=FINGERPRINT_SCALE))
            .collect();
        Fingerprinter { layout, points }
    }

    /// The fingerprint of `expr` (which must only use inputs of the layout; inputs outside it are
    /// a bug of the caller and give a fingerprint of the structure instead).
    pub fn fingerprint(&self, expr: &Expr) -> u64 {
        let Ok(law) = Interpreter::new(expr, &self.layout) else {
            return expr.canonical_hash(None);
        };
        let n = self.layout.len().max(1);
        let mut out = vec![0.0; expr.n_outputs()];
        let mut h = 0x243f_6a88_85a3_08d3u64;
        for x in self.points.chunks_exact(n) {
            law.eval(x, &mut out);
            for &y in &out {
                h = splitmix(h ^ round6(y));
            }
        }
        h
    }
}

/// A code for `y` rounded to 6 significant digits: mantissa in 100000..=999999 and the decimal
/// exponent, so values equal to 6 digits get equal codes.
fn round6(y: f64) -> u64 {
    if y.is_nan() {
        return 0x7ff8_0000_0000_0001;
    }
    if y.is_infinite() {
        return if y > 0.0 {
            0x7ff0_0000_0000_0001
        } else {
            0xfff0_0000_0000_0001
        };
    }
    if y == 0.0 || y.abs() < 1e-300 {
        return 0;
    }
    let mut e = y.abs().log10().floor() as i32;
    let mut m = (y.abs() / 10f64.powi(e - 5)).round() as i64;
    // log10/powi can be one off near powers of ten: renormalise.
    if m >= 1_000_000 {
        e += 1;
        m = (y.abs() / 10f64.powi(e - 5)).round() as i64;
    } else if m < 100_000 {
        e -= 1;
        m = (y.abs() / 10f64.powi(e - 5)).round() as i64;
    }
    let sign = if y < 0.0 { 1u64 << 63 } else { 0 };
    sign ^ ((e as i64 as u64) << 32) ^ (m as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> GpConfig {
        GpConfig {
            inputs: InputLayout::sensors(3),
            ..GpConfig::default()
        }
    }

    #[test]
    fn trees_meet_limits_for_both_methods_and_every_depth() {
        let c = config();
        let g = Generator::new(&c);
        let mut rng = stream(1, Purpose::Initial, &[]);
        for i in 0..2000 {
            let (m, d) = g.ramp(i);
            let t = g.tree(&mut rng, m, d);
            assert!(g.fits(&t), "{}", t.to_lisp());
            if m == Method::Full {
                assert_eq!(t.depth(), d);
            }
            for k in t.constants() {
                let NodeKind::Const(v) = t.nodes()[k].kind else {
                    unreachable!()
                };
                assert!((-1.0..=1.0).contains(&v));
                assert_eq!(round_to(v, 0.01), v);
            }
        }
    }

    #[test]
    fn derived_seeds_differ_by_every_argument() {
        let a = derive_seed(1, Purpose::Evaluation, &[2, 3, 0]);
        assert_ne!(a, derive_seed(2, Purpose::Evaluation, &[2, 3, 0]));
        assert_ne!(a, derive_seed(1, Purpose::Breed, &[2, 3, 0]));
        assert_ne!(a, derive_seed(1, Purpose::Evaluation, &[3, 2, 0]));
        assert_ne!(a, derive_seed(1, Purpose::Evaluation, &[2, 3, 1]));
        assert_eq!(a, derive_seed(1, Purpose::Evaluation, &[2, 3, 0]));
    }

    #[test]
    fn six_digit_rounding() {
        assert_eq!(round6(1.234_567_1), round6(1.234_567_4));
        assert_ne!(round6(1.234_56), round6(1.234_57));
        assert_eq!(round6(999_999.6), round6(1_000_000.0));
        assert_ne!(round6(-2.0), round6(2.0));
        assert_eq!(round6(0.0), round6(-0.0));
        assert_ne!(round6(f64::NAN), round6(f64::INFINITY));
    }

    #[test]
    fn fingerprint_sees_behaviour_not_structure() {
        let f = Fingerprinter::new(InputLayout::sensors(2));
        let e = |s: &str| Expr::parse(s).unwrap();
        assert_eq!(
            f.fingerprint(&e("(* 2 S0)")),
            f.fingerprint(&e("(+ S0 S0)"))
        );
        assert_ne!(f.fingerprint(&e("(* 2 S0)")), f.fingerprint(&e("(* 2 S1)")));
        assert_ne!(
            f.fingerprint(&e("(* 2 S0)")),
            f.fingerprint(&e("(* 2.00001 S0)"))
        );
    }
}
