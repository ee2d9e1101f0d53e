//! The OpenMLC LISP dialect round-trips both ways, as properties:
//! random `Expr` -> print -> parse gives the same law (constants bit for bit), and arbitrary
//! text (odd whitespace, other spellings of the same constants, `(root e)`) -> parse -> print ->
//! parse is stable and denotes the law the text was written from.

mod common;

use common::{expr_strategy, identical, layout_strategy};
use mlc::gp::expr::{Expr, NodeKind, Tree};
use mlc::law::InputKind;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;

/// Noise choices consumed in turn while writing a text.
struct Noise<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Noise<'_> {
    fn next(&mut self) -> u8 {
        let b = self
            .bytes
            .get(self.at % self.bytes.len().max(1))
            .copied()
            .unwrap_or(0);
        self.at += 1;
        b
    }

    fn space(&mut self, required: bool) -> &'static str {
        match (self.next() % 6, required) {
            (0, false) => "",
            (1, _) => "  ",
            (2, _) => "\t",
            (3, _) => "\n ",
            (4, _) => " \r\n\t ",
            _ => " ",
        }
    }

    /// Another spelling of the same double.
    fn constant(&mut self, c: f64) -> String {
        match self.next() % 6 {
            0 => format!("{c:e}"),
            1 => format!("{c:E}"),
            2 if c.is_sign_positive() => format!("+{c}"),
            3 => format!("{c:?}"),
            4 if format!("{c}").contains('.') => format!("{c}000"),
            _ => format!("{c}"),
        }
    }
}

fn write_node(t: &Tree, i: usize, noise: &mut Noise<'_>, out: &mut String) {
    match t.nodes()[i].kind {
        NodeKind::Const(c) => out.push_str(&noise.constant(c)),
        NodeKind::Input(kind, k) => {
            out.push(kind.letter());
            out.push_str(&k.to_string());
        }
        NodeKind::Op(op) => {
            out.push('(');
            out.push_str(noise.space(false));
            out.push_str(op.name());
            for c in t.children(i) {
                out.push_str(noise.space(true));
                write_node(t, c, noise, out);
            }
            out.push_str(noise.space(false));
            out.push(')');
        }
    }
}

fn noisy_text(e: &Expr, bytes: &[u8]) -> String {
    let mut noise = Noise { bytes, at: 0 };
    let mut out = String::from(noise.space(false));
    if e.is_rooted() {
        out.push_str("(root");
        for t in e.outputs() {
            out.push_str(noise.space(true));
            write_node(t, t.root(), &mut noise, &mut out);
        }
        out.push(')');
    } else {
        write_node(&e.outputs()[0], e.outputs()[0].root(), &mut noise, &mut out);
    }
    out.push_str(noise.space(false));
    out
}

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: 400,
        rng_seed: RngSeed::Fixed(0x6c69_7370),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn expr_print_parse_is_identity(e in layout_strategy().prop_flat_map(expr_strategy)) {
        let text = e.to_lisp();
        let back = Expr::parse(&text).map_err(|err| TestCaseError::fail(format!("{text}: {err}")))?;
        prop_assert!(identical(&e, &back), "{} -> {}", text, back);
        prop_assert_eq!(back.to_lisp(), text);
        // The printed law also parses against the layout it was drawn from.
        prop_assert!(Expr::parse_with_layout(&e.to_lisp(), &e.required_layout()).is_ok());
    }

    #[test]
    fn text_parse_print_parse_is_stable(
        e in layout_strategy().prop_flat_map(expr_strategy),
        noise in prop::collection::vec(any::<u8>(), 1..64),
    ) {
        let text = noisy_text(&e, &noise);
        let first = Expr::parse(&text).map_err(|err| TestCaseError::fail(format!("{text:?}: {err}")))?;
        prop_assert!(identical(&first, &e), "{:?} parsed as {}", text, first);
        let printed = first.to_lisp();
        let second = Expr::parse(&printed).map_err(|err| TestCaseError::fail(format!("{printed}: {err}")))?;
        prop_assert!(identical(&first, &second));
        prop_assert_eq!(second.to_lisp(), printed);
    }
}

#[test]
fn input_letters_cover_every_kind() {
    // The strategies above draw every kind; make sure the printer spells each one.
    for kind in InputKind::ALL {
        let e = Expr::parse(&format!("(+ {}3 1)", kind.letter())).unwrap();
        assert_eq!(e.to_lisp(), format!("(+ {}3 1)", kind.letter()));
    }
}
