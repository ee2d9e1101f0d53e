//! The dashboard, embedded in the binary from `static/` (so `mlc serve` works from any
//! directory). Only embedded files are ever served — a request path is a key into the embedded
//! table, never a file-system path, so nothing can escape the directory. Unknown non-API paths
//! get `index.html` (the page routes on the client). Cache headers: `vendor/` and content-hashed
//! names are immutable, everything else (above all `index.html`) revalidates by ETag.

use axum::body::Body;
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use rust_embed::RustEmbed;

use super::error::ApiError;

#[derive(RustEmbed)]
#[folder = "static/"]
#[allow_missing = true]
struct Static;

/// MIME type by extension (the few kinds a dashboard ships).
pub fn mime_of(path: &str) -> &'static str {
    let ext = path.rsplit_once('.').map_or("", |(_, e)| e);
    match ext.to_ascii_lowercase().as_str() {
        "html" | "htm" => "text/html; charset=utf-8",
        "js" | "mjs" => "text/javascript; charset=utf-8",
        "css" => "text/css; charset=utf-8",
        "json" | "map" => "application/json",
        "svg" => "image/svg+xml",
        "png" => "image/png",
        "jpg" | "jpeg" => "image/jpeg",
        "ico" => "image/x-icon",
        "woff2" => "font/woff2",
        "woff" => "font/woff",
        "txt" | "md" => "text/plain; charset=utf-8",
        "wasm" => "application/wasm",
        _ => "application/octet-stream",
    }
}

/// `name.0123abcd.js`-style names carry their content hash: safe to cache forever.
fn content_hashed(path: &str) -> bool {
    let file = path.rsplit('/').next().unwrap_or(path);
    let parts: Vec<&str> = file.split('.').collect();
    parts.len() >= 3
        && parts[1..parts.len() - 1]
            .iter()
            .any(|p| p.len() >= 8 && p.chars().all(|c| c.is_ascii_hexdigit()))
}

fn cache_control(path: &str) -> &'static str {
    if path.starts_with("vendor/") || content_hashed(path) {
        "public, max-age=31536000, immutable"
    } else {
        "no-cache"
    }
}

fn serve(path: &str, headers: &HeaderMap) -> Option<Response> {
    let file = Static::get(path)?;
    let etag = {
        let h = file.metadata.sha256_hash();
        let hex: String = h[..12].iter().map(|b| format!("{b:02x}")).collect();
        format!("\"{hex}\"")
    };
    let not_modified = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let mut r = if not_modified {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        Response::new(Body::from(file.data.into_owned()))
    };
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(mime_of(path)),
    );
    h.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static(cache_control(path)),
    );
    if let Ok(v) = HeaderValue::from_str(&etag) {
        h.insert(header::ETAG, v);
    }
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    Some(r)
}

/// The fallback of the router: API paths that matched nothing are 404 in the error shape;
/// anything else is an embedded file or `index.html`.
pub async fn fallback(uri: Uri, headers: HeaderMap) -> Response {
    let path = uri.path();
    if path == "/api" || path.starts_with("/api/") {
        return ApiError::not_found(format!("no route {path}")).into_response();
    }
    let key = path.trim_start_matches('/');
    let key = key.strip_prefix("static/").unwrap_or(key);
    let key = if key.is_empty() { "index.html" } else { key };
    if let Some(r) = serve(key, &headers) {
        return r;
    }
    // A missing asset (it has an extension) is a 404; a page path is the client's route.
    let last = key.rsplit('/').next().unwrap_or(key);
    if last.contains('.') && key != "index.html" {
        return ApiError::not_found(format!("no file {path}")).into_response();
    }
    serve("index.html", &headers).unwrap_or_else(|| {
        (
            StatusCode::OK,
            [
                (header::CONTENT_TYPE, "text/html; charset=utf-8"),
                (header::CACHE_CONTROL, "no-cache"),
            ],
            "<!doctype html><title>mlc</title><p>The dashboard is not embedded in this build \
             (static/ was empty). The API is under <a href=\"/api/v1/openapi.json\">/api/v1</a>.",
        )
            .into_response()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mime_and_cache() {
        assert_eq!(mime_of("index.html"), "text/html; charset=utf-8");
        assert_eq!(mime_of("app/main.JS"), "text/javascript; charset=utf-8");
        assert_eq!(mime_of("vendor/uPlot.min.css"), "text/css; charset=utf-8");
        assert_eq!(
            cache_control("vendor/uPlot.esm.js"),
            "public, max-age=31536000, immutable"
        );
        assert_eq!(
            cache_control("main.3f2a9c1d.js"),
            "public, max-age=31536000, immutable"
        );
        assert_eq!(cache_control("index.html"), "no-cache");
        assert_eq!(cache_control("main.js"), "no-cache");
    }
}
