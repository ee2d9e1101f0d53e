//! The routes of `/api/v1` and `/healthz`, and how they are layered: the token and cross-site
//! guard on every `/api` route, the body limit, compression, request tracing (method and path
//! only: a query may carry the token), and the catch-panic layer that answers a panicking handler
//! with the error shape.

pub mod campaigns;
pub mod dto;
pub mod events;
pub mod export;
pub mod figures;
pub mod jobs;
pub mod laws;
pub mod maps;
pub mod meta;
pub mod read;
pub mod robust;
pub mod sysid;

use std::sync::Arc;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::Request;
use axum::response::IntoResponse;
use axum::routing::{get, post};
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::trace::TraceLayer;

use super::App;
use super::error::{ApiError, panic_response};
use super::extract::BODY_LIMIT;

async fn method_not_allowed() -> axum::response::Response {
    ApiError::MethodNotAllowed.into_response()
}

/// The whole application: API, health check, dashboard.
pub fn router(app: Arc<App>) -> Router {
    let api = Router::new()
        .route("/presets", get(meta::list_presets))
        .route("/config/default", get(meta::default_config))
        .route("/campaigns", get(campaigns::list).post(campaigns::create))
        .route(
            "/campaigns/{id}",
            get(campaigns::get).delete(campaigns::delete),
        )
        .route("/campaigns/{id}/stop", post(campaigns::stop))
        .route("/campaigns/{id}/resume", post(campaigns::resume))
        .route("/campaigns/{id}/in-flight", get(campaigns::in_flight))
        .route("/campaigns/{id}/generations", get(read::generations))
        .route("/campaigns/{id}/series", get(read::series))
        .route(
            "/campaigns/{id}/generations/{g}/individuals",
            get(read::individuals),
        )
        .route("/campaigns/{id}/individuals/{hash}", get(read::individual))
        .route("/campaigns/{id}/best", get(read::best))
        .route("/campaigns/{id}/map", get(read::campaign_map))
        .route("/campaigns/{id}/export", get(export::export))
        .route("/campaigns/{id}/events", get(events::campaign_events))
        .route("/events", get(events::all_events))
        .route("/maps", post(maps::create))
        .route("/maps/{id}", get(maps::get))
        .route("/sysid", post(sysid::create))
        .route("/sysid/{id}", get(sysid::get).delete(sysid::delete))
        .route("/sysid/{id}/events", get(sysid::events))
        .route("/robust", post(robust::create))
        .route("/robust/{id}", get(robust::get).delete(robust::delete))
        .route("/robust/{id}/events", get(robust::events))
        .route("/laws/parse", post(laws::parse))
        .route("/laws/evaluate", post(laws::evaluate))
        .route("/laws/run", post(figures::run))
        .route("/campaigns/{id}/map/figures", get(figures::forcing))
        .route(
            "/campaigns/{id}/evaluations/{g}/{slot}/{rep}/figures",
            get(figures::evaluation),
        )
        .route(
            "/campaigns/{id}/references/{g}/figures",
            get(figures::reference),
        )
        .route("/openapi.json", get(super::openapi::document));
    layered(api, app)
}

/// The API routes with the guard, the health check, the dashboard, and the layers.
pub(super) fn layered(api: Router<Arc<App>>, app: Arc<App>) -> Router {
    let api = api
        .method_not_allowed_fallback(method_not_allowed)
        .route_layer(axum::middleware::from_fn_with_state(
            app.clone(),
            super::auth::guard,
        ));
    Router::new()
        .route("/healthz", get(meta::healthz))
        .nest("/api/v1", api)
        .fallback(super::assets::fallback)
        .layer(DefaultBodyLimit::max(BODY_LIMIT))
        .layer(CompressionLayer::new())
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &Request<_>| {
                // Never the query string: `?token=` must not reach a log.
                tracing::info_span!("http", method = %req.method(), path = %req.uri().path())
            }),
        )
        .layer(CatchPanicLayer::custom(panic_response))
        .with_state(app)
}
