//! The one error type of the HTTP layer and its one mapping onto the JSON error shape
//! `{"error": {"code", "message", "field"?, "column"?}}` with its status code. Every failure a
//! client can see goes through [`ApiError::into_response`]: extractor rejections, library errors,
//! unknown routes and panics alike. It must never put a secret (the token) into a message.

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::campaign::CampaignError;
use crate::store::StoreError;

/// Every way a request can fail.
#[derive(Debug, Clone, PartialEq)]
pub enum ApiError {
    /// The body is not JSON (syntax error, truncated, nested too deep).
    MalformedJson(String),
    /// A field has the wrong type, is unknown, or is missing.
    InvalidField {
        field: Option<String>,
        message: String,
    },
    /// A value is outside its allowed range (the message says the range).
    OutOfRange {
        field: String,
        message: String,
    },
    /// A LISP law that does not parse, with the 1-based column of the fault.
    BadLisp {
        message: String,
        column: usize,
    },
    NotFound(String),
    Conflict(String),
    PayloadTooLarge(usize),
    UnsupportedMediaType(String),
    Unauthorized,
    ForbiddenOrigin,
    MethodNotAllowed,
    /// A bug or an I/O failure on our side; the detail is logged and answered.
    Internal(String),
}

/// The inner object of the error shape.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    /// One of `malformed_json`, `invalid_field`, `out_of_range`, `bad_lisp`, `not_found`,
    /// `conflict`, `payload_too_large`, `unsupported_media_type`, `unauthorized`,
    /// `forbidden_origin`, `method_not_allowed`, `internal`.
    pub code: &'static str,
    pub message: String,
    /// The field path at fault (e.g. `gp.tournament_size`), when one field is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The 1-based column of a LISP parse error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub column: Option<usize>,
}

/// `{"error": {...}}`: the body of every failed request.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorResponse {
    pub error: ErrorBody,
}

impl ApiError {
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::MalformedJson(_) => StatusCode::BAD_REQUEST,
            ApiError::InvalidField { .. }
            | ApiError::OutOfRange { .. }
            | ApiError::BadLisp { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::NotFound(_) => StatusCode::NOT_FOUND,
            ApiError::Conflict(_) => StatusCode::CONFLICT,
            ApiError::PayloadTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Unauthorized => StatusCode::UNAUTHORIZED,
            ApiError::ForbiddenOrigin => StatusCode::FORBIDDEN,
            ApiError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    pub fn code(&self) -> &'static str {
        match self {
            ApiError::MalformedJson(_) => "malformed_json",
            ApiError::InvalidField { .. } => "invalid_field",
            ApiError::OutOfRange { .. } => "out_of_range",
            ApiError::BadLisp { .. } => "bad_lisp",
            ApiError::NotFound(_) => "not_found",
            ApiError::Conflict(_) => "conflict",
            ApiError::PayloadTooLarge(_) => "payload_too_large",
            ApiError::UnsupportedMediaType(_) => "unsupported_media_type",
            ApiError::Unauthorized => "unauthorized",
            ApiError::ForbiddenOrigin => "forbidden_origin",
            ApiError::MethodNotAllowed => "method_not_allowed",
            ApiError::Internal(_) => "internal",
        }
    }

    pub fn body(&self) -> ErrorResponse {
        let (message, field, column) = match self {
            ApiError::MalformedJson(m) => (format!("malformed JSON: {m}"), None, None),
            ApiError::InvalidField { field, message } => (message.clone(), field.clone(), None),
            ApiError::OutOfRange { field, message } => {
                (format!("{field}: {message}"), Some(field.clone()), None)
            }
            ApiError::BadLisp { message, column } => (message.clone(), None, Some(*column)),
            ApiError::NotFound(m) | ApiError::Conflict(m) => (m.clone(), None, None),
            ApiError::PayloadTooLarge(limit) => (
                format!("the request body is larger than {limit} bytes"),
                None,
                None,
            ),
            ApiError::UnsupportedMediaType(m) => (m.clone(), None, None),
            ApiError::Unauthorized => (
                "this server needs a token: send `Authorization: Bearer <token>` (or `?token=` on \
                 GET and event streams)"
                    .to_string(),
                None,
                None,
            ),
            ApiError::ForbiddenOrigin => (
                "a state-changing request from another origin (cross-site request) is refused"
                    .to_string(),
                None,
                None,
            ),
            ApiError::MethodNotAllowed => (
                "this method is not allowed on this route".to_string(),
                None,
                None,
            ),
            ApiError::Internal(m) => (format!("internal error: {m}"), None, None),
        };
        ErrorResponse {
            error: ErrorBody {
                code: self.code(),
                message,
                field,
                column,
            },
        }
    }

    pub fn not_found(what: impl Into<String>) -> ApiError {
        ApiError::NotFound(what.into())
    }

    pub fn no_campaign(id: i64) -> ApiError {
        ApiError::NotFound(format!("no campaign with id {id}"))
    }

    pub fn field(field: impl Into<String>, message: impl Into<String>) -> ApiError {
        ApiError::InvalidField {
            field: Some(field.into()),
            message: message.into(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            tracing::error!(error = ?self, "request failed");
        }
        let mut r = (status, Json(self.body())).into_response();
        if status == StatusCode::UNAUTHORIZED {
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        r
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> ApiError {
        match e {
            StoreError::NoCampaign(id) => ApiError::no_campaign(id),
            other => ApiError::Internal(other.to_string()),
        }
    }
}

impl From<crate::campaign::Violations> for ApiError {
    fn from(v: crate::campaign::Violations) -> ApiError {
        match v.0.first() {
            Some(first) => ApiError::OutOfRange {
                field: first.field.clone(),
                message: if v.0.len() > 1 {
                    format!("{} (and {} more: {v})", first.message, v.0.len() - 1)
                } else {
                    first.message.clone()
                },
            },
            None => ApiError::Internal("an empty list of violations".into()),
        }
    }
}

impl From<CampaignError> for ApiError {
    fn from(e: CampaignError) -> ApiError {
        match e {
            CampaignError::Config(v) => v.into(),
            CampaignError::NoCampaign(id) => ApiError::no_campaign(id),
            CampaignError::Conflict(m) => ApiError::Conflict(m),
            CampaignError::NotFound(m) => ApiError::NotFound(m),
            CampaignError::Parse(e) => ApiError::BadLisp {
                message: e.to_string(),
                column: e.column,
            },
            CampaignError::NotSimulated(m) => ApiError::field("plant", m),
            CampaignError::Store(s) => s.into(),
            CampaignError::NothingYet(id) => {
                ApiError::NotFound(format!("campaign {id} has no complete generation yet"))
            }
            other => ApiError::Internal(other.to_string()),
        }
    }
}

/// A join error of a blocking task: a panic is re-raised so the catch-panic layer answers it
/// (and logs it) like any other panic; a cancelled task is an internal error.
pub fn rethrow(e: tokio::task::JoinError) -> ApiError {
    match e.try_into_panic() {
        Ok(p) => std::panic::resume_unwind(p),
        Err(e) => ApiError::Internal(format!("a background task was cancelled: {e}")),
    }
}

/// The catch-panic layer's answer: 500 with the error shape; the server keeps serving.
pub fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let what = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a handler panicked".to_string());
    ApiError::Internal(format!("a handler panicked: {what}")).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_its_status_and_code() {
        let cases = [
            (ApiError::MalformedJson("x".into()), 400, "malformed_json"),
            (ApiError::field("gp.x", "bad"), 422, "invalid_field"),
            (
                ApiError::OutOfRange {
                    field: "t".into(),
                    message: "m".into(),
                },
                422,
                "out_of_range",
            ),
            (
                ApiError::BadLisp {
                    message: "m".into(),
                    column: 3,
                },
                422,
                "bad_lisp",
            ),
            (ApiError::no_campaign(3), 404, "not_found"),
            (ApiError::Conflict("c".into()), 409, "conflict"),
            (ApiError::PayloadTooLarge(10), 413, "payload_too_large"),
            (
                ApiError::UnsupportedMediaType("u".into()),
                415,
                "unsupported_media_type",
            ),
            (ApiError::Unauthorized, 401, "unauthorized"),
            (ApiError::ForbiddenOrigin, 403, "forbidden_origin"),
            (ApiError::Internal("i".into()), 500, "internal"),
        ];
        for (e, status, code) in cases {
            assert_eq!(e.status().as_u16(), status, "{e:?}");
            let body = serde_json::to_value(e.body()).unwrap();
            assert_eq!(body["error"]["code"], code);
            assert!(
                body["error"]["message"]
                    .as_str()
                    .is_some_and(|m| !m.is_empty())
            );
        }
        let b = serde_json::to_value(ApiError::field("gp.x", "bad").body()).unwrap();
        assert_eq!(b["error"]["field"], "gp.x");
        let b = serde_json::to_value(ApiError::no_campaign(3).body()).unwrap();
        assert!(b["error"].get("field").is_none());
        let b = serde_json::to_value(
            ApiError::BadLisp {
                message: "m".into(),
                column: 7,
            }
            .body(),
        )
        .unwrap();
        assert_eq!(b["error"]["column"], 7);
    }
}
