//! `/laws`: parse a LISP law (infix, tree, size, or the error with its column), evaluate it on
//! given inputs with the JIT and the interpreter side by side, and run it on a plant (the
//! campaign layer's `law_run`). Laws are evaluated as written, never rounded.

use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde_json::{Value, json};

use crate::gp::expr::{Expr, NodeKind, Tree, format_constant};
use crate::gp::interp::Interpreter;
use crate::jit::Compiler;
use crate::law::{InputKind, InputLayout, Law};

use super::dto::{EvaluateAnswer, EvaluateRequest, LispRequest, ParsedLaw};
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::ApiJson;

/// Laws longer than this are refused before parsing (the body limit bounds them anyway).
const MAX_LISP_BYTES: usize = 64 * 1024;

/// The nested JSON form of one output's tree.
pub fn tree_json(t: &Tree) -> Value {
    fn at(t: &Tree, i: usize) -> Value {
        match t.nodes()[i].kind {
            NodeKind::Const(c) => {
                if c.is_finite() {
                    json!({ "value": c })
                } else {
                    json!({ "value": format_constant(c) })
                }
            }
            NodeKind::Input(k, idx) => json!({ "input": format!("{}{}", k.letter(), idx) }),
            NodeKind::Op(op) => json!({
                "op": op.name(),
                "children": t.children(i).map(|c| at(t, c)).collect::<Vec<_>>(),
            }),
        }
    }
    if t.is_empty() {
        return Value::Null;
    }
    at(t, t.root())
}

/// The tree of a law: one output's tree, or `{"op": "root", "children": [...]}` for several.
pub fn expr_tree(e: &Expr) -> Value {
    match e.outputs() {
        [one] if !e.is_rooted() => tree_json(one),
        many => json!({ "op": "root", "children": many.iter().map(tree_json).collect::<Vec<_>>() }),
    }
}

pub fn layout_json(l: &InputLayout) -> Value {
    json!({
        "sensors": l.count(InputKind::Sensor),
        "harmonics": l.count(InputKind::Harmonic),
        "last_actuation": l.count(InputKind::LastActuation),
        "filtered": l.count(InputKind::Filtered),
    })
}

/// Parse a law, or the 422 `bad_lisp` error with its column.
pub fn parse_law(text: &str) -> Result<Expr, ApiError> {
    if text.len() > MAX_LISP_BYTES {
        return Err(ApiError::field(
            "lisp",
            format!("a law is at most {MAX_LISP_BYTES} bytes"),
        ));
    }
    Expr::parse(text).map_err(|e| ApiError::BadLisp {
        message: e.to_string(),
        column: e.column,
    })
}

#[utoipa::path(post, path = "/api/v1/laws/parse", request_body = LispRequest,
    responses((status = 200, body = ParsedLaw), (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn parse(ApiJson(req): ApiJson<LispRequest>) -> Result<Json<ParsedLaw>, ApiError> {
    let e = parse_law(&req.lisp)?;
    Ok(Json(ParsedLaw {
        lisp: e.to_lisp(),
        infix: e.to_infix(),
        tree: expr_tree(&e),
        size: e.size(),
        depth: e.depth(),
        outputs: e.n_outputs(),
        inputs: layout_json(&e.required_layout()),
    }))
}

fn input_value(v: &Value, i: usize) -> Result<f64, ApiError> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.to_ascii_lowercase().as_str() {
            "nan" => Some(f64::NAN),
            "inf" | "+inf" | "infinity" => Some(f64::INFINITY),
            "-inf" | "-infinity" => Some(f64::NEG_INFINITY),
            _ => None,
        },
        _ => None,
    }
    .ok_or_else(|| {
        ApiError::field(
            format!("inputs[{i}]"),
            "must be a number or one of \"nan\", \"inf\", \"-inf\"",
        )
    })
}

fn out_json(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        json!(format_constant(x))
    }
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[utoipa::path(post, path = "/api/v1/laws/evaluate", request_body = EvaluateRequest,
    responses((status = 200, body = EvaluateAnswer), (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn evaluate(
    State(_app): State<Arc<App>>,
    ApiJson(req): ApiJson<EvaluateRequest>,
) -> Result<Json<EvaluateAnswer>, ApiError> {
    let expr = parse_law(&req.lisp)?;
    let layout = expr.required_layout();
    if req.inputs.len() != layout.len() {
        return Err(ApiError::field(
            "inputs",
            format!(
                "the law reads {} input(s) ({}), got {}",
                layout.len(),
                layout_json(&layout),
                req.inputs.len()
            ),
        ));
    }
    let inputs = req
        .inputs
        .iter()
        .enumerate()
        .map(|(i, v)| input_value(v, i))
        .collect::<Result<Vec<f64>, _>>()?;
    // Compiling takes a fraction of a millisecond, but it is CPU work: off the runtime.
    let answer = tokio::task::spawn_blocking(move || -> Result<EvaluateAnswer, ApiError> {
        let interp =
            Interpreter::new(&expr, &layout).map_err(|e| ApiError::field("lisp", e.to_string()))?;
        let jit = Compiler::new()
            .and_then(|c| c.compile(&expr, &layout))
            .map_err(|e| ApiError::Internal(format!("JIT: {e}")))?;
        let mut a = vec![0.0; expr.n_outputs()];
        let mut b = vec![0.0; expr.n_outputs()];
        jit.eval(&inputs, &mut a);
        interp.eval(&inputs, &mut b);
        Ok(EvaluateAnswer {
            equal: a.iter().zip(&b).all(|(&x, &y)| same(x, y)),
            jit: a.into_iter().map(out_json).collect(),
            interpreter: b.into_iter().map(out_json).collect(),
        })
    })
    .await
    .map_err(crate::web::error::rethrow)??;
    Ok(Json(answer))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trees_nest() {
        let e = Expr::parse("(+ (* 0.5 S0) (sin S1))").unwrap();
        let t = expr_tree(&e);
        assert_eq!(t["op"], "+");
        assert_eq!(t["children"][0]["op"], "*");
        assert_eq!(t["children"][0]["children"][0]["value"], 0.5);
        assert_eq!(t["children"][0]["children"][1]["input"], "S0");
        assert_eq!(t["children"][1]["children"][0]["input"], "S1");
        let r = Expr::parse("(root S0 (- S1 1))").unwrap();
        let t = expr_tree(&r);
        assert_eq!(t["op"], "root");
        assert_eq!(t["children"].as_array().unwrap().len(), 2);
    }

    #[test]
    fn bad_lisp_has_its_column() {
        match parse_law("(+ S0 (foo S1))") {
            Err(ApiError::BadLisp { column, .. }) => assert_eq!(column, 8),
            other => panic!("{other:?}"),
        }
    }
}
