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
    let e = Expr::parse_with_layout("(+ S0 H0)", &layout).unwrap_err();
    assert!(e.to_string().contains("no H inputs"), "{e}");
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
