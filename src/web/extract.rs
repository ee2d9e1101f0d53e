//! Extractors that answer with the API's error shape instead of axum's plain-text rejections:
//! a JSON body (415 without a JSON content type, 413 over the body limit, 400 for a syntax error
//! or a truncated body, 422 naming the field path of a wrong type or an unknown field), and query
//! strings (422). They never echo a body back.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Query, Request};
use axum::http::header;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::error::ApiError;

/// Largest request body accepted (the contract's 1 MiB).
pub const BODY_LIMIT: usize = 1 << 20;

/// A JSON request body parsed with the field path of the first error.
pub struct ApiJson<T>(pub T);

/// True for `application/json` and `application/*+json`, with any parameters.
fn is_json(ct: &str) -> bool {
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

/// Parse JSON bytes: syntax errors (including serde_json's nesting limit) are 400, data errors
/// 422 with the path of the field at fault.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        match inner.classify() {
            serde_json::error::Category::Data => ApiError::InvalidField {
                field: (path != ".").then_some(path),
                message: inner.to_string(),
            },
            _ => ApiError::MalformedJson(inner.to_string()),
        }
    })?;
    de.end()
        .map_err(|e| ApiError::MalformedJson(e.to_string()))?;
    Ok(value)
}

/// The raw body of a JSON request: content type checked, size limited.
pub async fn json_bytes(req: Request) -> Result<Bytes, ApiError> {
    let ct = req
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !is_json(ct) {
        return Err(ApiError::UnsupportedMediaType(if ct.is_empty() {
            "the body must be JSON: send `Content-Type: application/json`".into()
        } else {
            "the body must be JSON (`Content-Type: application/json`)".into()
        }));
    }
    Bytes::from_request(req, &()).await.map_err(|r| {
        if r.status() == axum::http::StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge(BODY_LIMIT)
        } else {
            ApiError::MalformedJson(format!("reading the body failed: {}", r.body_text()))
        }
    })
}

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, _state: &S) -> Result<Self, Self::Rejection> {
        let bytes = json_bytes(req).await?;
        parse_json(&bytes).map(ApiJson)
    }
}

/// A query string; a value of the wrong type is 422 naming the parameter.
pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Query::<T>::try_from_uri(&parts.uri)
            .map(|q| ApiQuery(q.0))
            .map_err(|r| ApiError::InvalidField {
                field: None,
                message: format!("query string: {}", r.body_text()),
            })
    }
}

/// A path parameter, e.g. a campaign id; one that does not parse is 404 (no such resource).
pub struct ApiPath<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for ApiPath<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, Self::Rejection> {
        axum::extract::Path::<T>::from_request_parts(parts, state)
            .await
            .map(|p| ApiPath(p.0))
            .map_err(|r| ApiError::NotFound(format!("no such resource: {}", r.body_text())))
    }
}

/// A 64-bit hash as the API writes it (16 hex digits).
pub fn parse_hash(text: &str) -> Result<u64, ApiError> {
    if text.is_empty() || text.len() > 16 {
        return Err(ApiError::not_found(format!(
            "no individual {text:?}: a hash is 16 hex digits"
        )));
    }
    u64::from_str_radix(text, 16).map_err(|_| {
        ApiError::not_found(format!("no individual {text:?}: a hash is 16 hex digits"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        size: u32,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        gp: Inner,
    }

    #[test]
    fn content_types() {
        assert!(is_json("application/json"));
        assert!(is_json("Application/JSON; charset=utf-8"));
        assert!(is_json("application/merge-patch+json"));
        assert!(!is_json("text/plain"));
        assert!(!is_json(""));
        assert!(!is_json("application/jsonx"));
    }

    #[test]
    fn errors_name_their_field_path() {
        let e = parse_json::<Outer>(br#"{"gp": {"size": "big"}}"#).unwrap_err();
        assert_eq!(
            e.status(),
            axum::http::StatusCode::UNPROCESSABLE_ENTITY,
            "{e:?}"
        );
        match e {
            ApiError::InvalidField { field, .. } => assert_eq!(field.as_deref(), Some("gp.size")),
            other => panic!("{other:?}"),
        }
        let e = parse_json::<Outer>(br#"{"gp": {"size": 1, "oops": 2}}"#).unwrap_err();
        assert!(
            matches!(e, ApiError::InvalidField { field: Some(ref f), .. } if f == "gp.oops"),
            "{e:?}"
        );
        for bad in [
            &b"{\"gp\": {\"size\": 1"[..],
            b"{gp}",
            b"",
            b"{\"gp\": {\"size\": 1}} {}",
            b"{\"gp\": [1,",
        ] {
            let e = parse_json::<Outer>(bad).unwrap_err();
            assert!(matches!(e, ApiError::MalformedJson(_)), "{e:?}");
        }
        let deep = "[".repeat(10_000);
        assert!(matches!(
            parse_json::<serde_json::Value>(deep.as_bytes()),
            Err(ApiError::MalformedJson(_))
        ));
    }

    #[test]
    fn hashes() {
        assert_eq!(parse_hash("00000000000000ff").unwrap(), 255);
        assert!(parse_hash("xyz").is_err());
        assert!(parse_hash("00000000000000000").is_err());
    }
}
