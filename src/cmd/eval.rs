//! `mlc eval`: parse one law, print its infix form and evaluate it with both the JIT and the
//! reference interpreter on the given inputs. A disagreement between the two is reported and
//! makes the command fail: it would be a JIT bug. Never evaluates anything but the law as typed.

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;

use mlc::gp::expr::{Expr, ParseError, format_constant};
use mlc::gp::interp::Interpreter;
use mlc::jit::Compiler;
use mlc::law::{InputKind, InputLayout, Law};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The law in OpenMLC LISP, e.g. '(+ (* 0.53 S0) (sin S1))' or '(root e0 e1)'.
    pub law: String,
    /// Input vector in layout order S.. H.. B.. F.., comma separated (nan, inf, -inf allowed).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub inputs: Vec<f64>,
    /// Print JSON {"lisp","infix","jit":[..],"interp":[..],"agree"}; non-finite outputs are the
    /// strings "NaN", "inf", "-inf".
    #[arg(long)]
    pub json: bool,
    /// Number of sensor inputs S (giving any count fixes the layout; otherwise it is inferred
    /// from the highest index of each kind the law uses).
    #[arg(long)]
    pub sensors: Option<usize>,
    /// Number of harmonic inputs H.
    #[arg(long)]
    pub harmonics: Option<usize>,
    /// Number of last-actuation inputs B.
    #[arg(long)]
    pub last: Option<usize>,
    /// Number of filtered-sensor inputs F.
    #[arg(long)]
    pub filtered: Option<usize>,
}

/// The parser's message with the offending text and a caret under the column.
pub fn describe_parse_error(text: &str, err: &ParseError) -> String {
    // Columns count characters from 1 over the whole text (newlines included); show the line
    // that holds the column.
    let chars: Vec<char> = text.chars().collect();
    let idx = err.column.saturating_sub(1).min(chars.len());
    let line_start = chars[..idx]
        .iter()
        .rposition(|&c| c == '\n')
        .map_or(0, |p| p + 1);
    let line_end = chars[line_start..]
        .iter()
        .position(|&c| c == '\n')
        .map_or(chars.len(), |p| line_start + p);
    let line: String = chars[line_start..line_end].iter().collect();
    let pad: String = chars[line_start..idx]
        .iter()
        .map(|&c| if c == '\t' { '\t' } else { ' ' })
        .collect();
    let at = if text.contains('\n') {
        let line_no = chars[..idx].iter().filter(|&&c| c == '\n').count() + 1;
        format!(" (line {line_no})")
    } else {
        String::new()
    };
    format!("{err}{at}\n  {}\n  {pad}^", line.trim_end_matches('\r'))
}

fn layout_of(args: &EvalArgs) -> Option<InputLayout> {
    let given = [args.sensors, args.harmonics, args.last, args.filtered];
    given.iter().any(Option::is_some).then(|| InputLayout {
        sensors: args.sensors.unwrap_or(0),
        harmonics: args.harmonics.unwrap_or(0),
        last_actuation: args.last.unwrap_or(0),
        filtered: args.filtered.unwrap_or(0),
    })
}

fn describe_layout(l: &InputLayout) -> String {
    let names: Vec<String> = InputKind::ALL
        .into_iter()
        .filter(|&k| l.count(k) > 0)
        .map(|k| match l.count(k) {
            1 => format!("{}0", k.letter()),
            n => format!("{}0..{}{}", k.letter(), k.letter(), n - 1),
        })
        .collect();
    if names.is_empty() {
        "no inputs".to_string()
    } else {
        names.join(" ")
    }
}

/// `mlc eval --json`.
#[derive(Serialize)]
struct EvalJson {
    lisp: String,
    infix: String,
    jit: Vec<Output>,
    interp: Vec<Output>,
    agree: bool,
}

/// An output: a number, or "NaN", "inf", "-inf" (JSON has no such numbers).
#[derive(Serialize)]
#[serde(untagged)]
enum Output {
    Finite(f64),
    NonFinite(String),
}

impl Output {
    fn of(x: f64) -> Output {
        if x.is_finite() {
            Output::Finite(x)
        } else {
            Output::NonFinite(format_constant(x))
        }
    }
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

pub fn run(args: EvalArgs) -> Result<()> {
    let explicit = layout_of(&args);
    let parsed = match &explicit {
        Some(l) => Expr::parse_with_layout(&args.law, l),
        None => Expr::parse(&args.law),
    };
    let expr = parsed.map_err(|e| anyhow::anyhow!("{}", describe_parse_error(&args.law, &e)))?;
    let layout = explicit.unwrap_or_else(|| expr.required_layout());
    if args.inputs.len() != layout.len() {
        bail!(
            "the law expects {} input(s) ({}), got {} from --inputs",
            layout.len(),
            describe_layout(&layout),
            args.inputs.len()
        );
    }
    let interp = Interpreter::new(&expr, &layout).context("preparing the interpreter")?;
    let jit = Compiler::new()
        .context("setting up the JIT")?
        .compile(&expr, &layout)
        .context("compiling the law")?;
    let mut jit_out = vec![0.0; expr.n_outputs()];
    let mut interp_out = vec![0.0; expr.n_outputs()];
    jit.eval(&args.inputs, &mut jit_out);
    interp.eval(&args.inputs, &mut interp_out);
    let agree = jit_out.iter().zip(&interp_out).all(|(&a, &b)| same(a, b));

    if args.json {
        let doc = EvalJson {
            lisp: expr.to_lisp(),
            infix: expr.to_infix(),
            jit: jit_out.iter().map(|&x| Output::of(x)).collect(),
            interp: interp_out.iter().map(|&x| Output::of(x)).collect(),
            agree,
        };
        println!("{}", super::to_json(&doc)?);
    } else {
        println!("lisp    {}", expr.to_lisp());
        println!("infix   {}", expr.to_infix());
        println!("inputs  {}", describe_layout(&layout));
        println!("{:<7} {:<26} interp", "output", "jit");
        for (k, (a, b)) in jit_out.iter().zip(&interp_out).enumerate() {
            println!(
                "b{k:<6} {:<26} {}{}",
                format_constant(*a),
                format_constant(*b),
                if same(*a, *b) { "" } else { "  DIFFERENT" }
            );
        }
    }
    if !agree {
        bail!("the JIT and the interpreter disagree on this law: please report it");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn caret_sits_under_the_column() {
        let text = "(+ S0 (foo S1))";
        let err = Expr::parse(text).unwrap_err();
        let msg = describe_parse_error(text, &err);
        let lines: Vec<&str> = msg.lines().collect();
        assert_eq!(lines[1], "  (+ S0 (foo S1))");
        assert_eq!(lines[2], "         ^");
        assert_eq!(err.column, 8);
    }

    #[test]
    fn caret_on_the_right_line_of_multiline_text() {
        let text = "(+ S0\n   (bar S1))";
        let err = Expr::parse(text).unwrap_err();
        let msg = describe_parse_error(text, &err);
        assert!(msg.contains("(line 2)"), "{msg}");
        let lines: Vec<&str> = msg.lines().collect();
        assert_eq!(lines[1], "     (bar S1))");
        assert_eq!(lines[2], "      ^");
    }
}
