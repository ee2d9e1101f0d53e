//! Strategies and comparisons shared by the JIT integration tests: random laws over every
//! operator and input kind, inputs drawn often from the edge values, and the bitwise comparison
//! (NaN-ness compared, not NaN payloads).
#![allow(dead_code)] // each test binary uses a subset

use mlc::gp::expr::{Expr, NodeKind, Tree};
use mlc::gp::ops::{ALL_OPS, Op};
use mlc::jit::sample::EDGE_VALUES;
use mlc::law::{InputKind, InputLayout};
use proptest::prelude::*;
use proptest::sample::select;

/// Bit-identical, or both NaN (payloads and NaN signs differ between compilers).
pub fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Structurally equal with bit-identical constants (`==` would accept `0.0` for `-0.0`).
pub fn identical(a: &Expr, b: &Expr) -> bool {
    a == b
        && a.outputs()
            .iter()
            .zip(b.outputs())
            .flat_map(|(x, y)| x.nodes().iter().zip(y.nodes()))
            .all(|(m, n)| match (m.kind, n.kind) {
                (NodeKind::Const(c), NodeKind::Const(d)) => c.to_bits() == d.to_bits(),
                _ => true,
            })
}

/// A layout with every input kind present.
pub fn layout_strategy() -> impl Strategy<Value = InputLayout> {
    (1usize..=3, 1usize..=2, 1usize..=2, 1usize..=2).prop_map(|(s, h, b, f)| InputLayout {
        sensors: s,
        harmonics: h,
        last_actuation: b,
        filtered: f,
    })
}

/// A constant as GP writes it, as users write it, or at a protected operator's boundary.
pub fn constant_strategy() -> impl Strategy<Value = f64> {
    prop_oneof![
        2 => (-100i32..=100).prop_map(|k| f64::from(k) / 100.0),
        1 => select(vec![
            0.0, -0.0, 1e-3, -1e-3, 9.999e-4, 1e-4, 700.0, 710.0, -710.0, 1e300, 1e-310, 0.5,
        ]),
        1 => any::<f64>().prop_filter("finite", |c| c.is_finite()),
    ]
}

pub fn leaf_strategy(layout: InputLayout) -> impl Strategy<Value = NodeKind> {
    let inputs: Vec<NodeKind> = InputKind::ALL
        .into_iter()
        .flat_map(|k| (0..layout.count(k)).map(move |i| NodeKind::Input(k, i as u16)))
        .collect();
    prop_oneof![
        1 => constant_strategy().prop_map(NodeKind::Const),
        2 => select(inputs),
    ]
}

fn ops(arity: usize) -> Vec<Op> {
    ALL_OPS.into_iter().filter(|o| o.arity() == arity).collect()
}

/// Deepest tree the strategies draw (the paper's GP depth limit).
pub const MAX_DEPTH: usize = 10;

/// Trees of exactly depth `d` for `d` in 1..=MAX_DEPTH, index `d - 1`.
fn trees_by_depth(layout: InputLayout) -> Vec<BoxedStrategy<Tree>> {
    let mut by_depth: Vec<BoxedStrategy<Tree>> =
        vec![leaf_strategy(layout).prop_map(Tree::leaf).boxed()];
    for d in 2..=MAX_DEPTH {
        let deeper = by_depth[d - 2].clone();
        let shallower = by_depth.clone();
        // The other operand of a binary node has any depth below d.
        let any_below = (0..d - 1).prop_flat_map(move |k| shallower[k].clone());
        let unary = (select(ops(1)), deeper.clone()).prop_map(|(op, a)| Tree::apply(op, &[&a]));
        let binary = (select(ops(2)), deeper, any_below, any::<bool>()).prop_map(
            |(op, deep, other, deep_left)| {
                if deep_left {
                    Tree::apply(op, &[&deep, &other])
                } else {
                    Tree::apply(op, &[&other, &deep])
                }
            },
        );
        by_depth.push(prop_oneof![unary, binary].boxed());
    }
    by_depth
}

/// Trees of depth uniform in 1..=MAX_DEPTH over every operator and every input of `layout`.
pub fn tree_strategy(layout: InputLayout) -> impl Strategy<Value = Tree> {
    let by_depth = trees_by_depth(layout);
    (1..=MAX_DEPTH).prop_flat_map(move |d| by_depth[d - 1].clone())
}

/// A law with one to three outputs (a third of them MIMO); single-output laws are sometimes
/// written as `(root e)` like OpenMLC stores them.
pub fn expr_strategy(layout: InputLayout) -> impl Strategy<Value = Expr> {
    prop_oneof![
        2 => tree_strategy(layout).prop_map(|t| Expr::new(vec![t])),
        1 => tree_strategy(layout).prop_map(|t| Expr::new_rooted(vec![t])),
        1 => prop::collection::vec(tree_strategy(layout), 2..=3).prop_map(Expr::new),
    ]
}

/// An input value: half the time an edge value, otherwise ordinary, large or arbitrary bits.
pub fn input_strategy() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => select(EDGE_VALUES.to_vec()),
        2 => -2.0f64..2.0,
        1 => -800.0f64..800.0,
        1 => any::<f64>(),
    ]
}

/// A fresh directory in the system's temporary directory, removed on drop. Its name holds the
/// test binary's name, `tag` and the process id, so test binaries running at once never share
/// one.
pub struct TempDir(pub std::path::PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        let binary = std::env::current_exe()
            .ok()
            .and_then(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "test".to_string());
        let d = std::env::temp_dir().join(format!("mlc-{binary}-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }

    /// `name` inside the directory.
    pub fn path(&self, name: &str) -> std::path::PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Whether the system tool `name` (cc, python3) can run. On CI (`CI=true`) a missing tool fails
/// the test instead: there, its absence is a broken setup, not a skip.
pub fn have_tool(name: &str) -> bool {
    let ok = std::process::Command::new(name)
        .arg("--version")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "{name} is missing on CI (.ci/run installs it)"
        );
        eprintln!("skipped: {name} is not installed");
    }
    ok
}
