//! `/campaigns`: the list with live fields (status queued/running from the manager, evaluations
//! done/expected, rate, ETA), one campaign, and the calls that steer: create (a config, or a
//! preset with overrides; 201 + Location), stop, resume, delete (409 while queued or running).

use std::sync::Arc;

use axum::Json;
use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::{Value, json};

use crate::campaign::RunState;
use crate::campaign::{CampaignConfig, expected_evaluations};
use crate::store::{CampaignStatus, Store};

use super::dto::{CampaignDetail, CampaignRow, Created, StatusAnswer};
use super::read::{finite, generation_dto, require_campaign, stored_config};
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{ApiPath, json_bytes, parse_json};

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// The list row of a stored campaign, with what the manager knows live.
pub fn campaign_row(
    app: &App,
    store: &Store,
    row: &crate::store::CampaignRow,
) -> Result<CampaignRow, ApiError> {
    let id = row.id;
    let cfg: Option<CampaignConfig> = serde_json::from_str(&row.config_json).ok();
    let gens = store.generations(id)?;
    let last = gens.iter().rev().find(|g| g.complete);
    let evaluations = store.evaluation_count(id)?;
    let state = app.manager.state(id);
    let mut status = row.status.as_str().to_string();
    let mut queue_position = None;
    match state {
        RunState::Queued { position } => {
            status = "queued".into();
            queue_position = Some(position);
        }
        RunState::Running => status = "running".into(),
        RunState::Idle => {
            // Stored `running` with no thread behind it: the server died under it, or it is
            // about to be resumed; say what is true now.
            if row.status == CampaignStatus::Running {
                status = "stopped".into();
            }
        }
    }
    let progress = app.manager.progress(id);
    let running = matches!(state, RunState::Running);
    let end_ms = if running || matches!(state, RunState::Queued { .. }) {
        now_ms()
    } else {
        row.updated_ms
    };
    Ok(CampaignRow {
        id,
        name: row.name.clone(),
        status,
        goal: cfg
            .as_ref()
            .map(|c| c.goal.name().to_string())
            .unwrap_or_default(),
        plant: cfg
            .as_ref()
            .map(|c| c.plant.name().to_string())
            .unwrap_or_default(),
        generation: last.map_or(0, |g| g.generation),
        generations: cfg.as_ref().map_or(0, |c| c.gp.generations),
        evaluations: progress
            .as_ref()
            .map_or(evaluations, |p| p.evaluations.max(evaluations)),
        expected: cfg.as_ref().map_or(0, expected_evaluations),
        best_j: last.and_then(|g| finite(g.best_j)),
        started_ms: row.created_ms,
        updated_ms: row.updated_ms,
        elapsed_s: (end_ms - row.created_ms).max(0) as f64 / 1e3,
        eta_s: progress
            .as_ref()
            .and_then(|p| p.eta_s)
            .filter(|x| x.is_finite()),
        rate: progress
            .as_ref()
            .and_then(|p| p.rate)
            .filter(|x| x.is_finite()),
        queue_position,
        message: row.message.clone(),
        in_flight: progress.and_then(|p| p.in_flight),
    })
}

#[utoipa::path(get, path = "/api/v1/campaigns",
    responses((status = 200, body = Vec<CampaignRow>)))]
pub async fn list(State(app): State<Arc<App>>) -> Result<Json<Vec<CampaignRow>>, ApiError> {
    let a = app.clone();
    app.store(move |s| {
        s.campaigns()?
            .iter()
            .map(|r| campaign_row(&a, s, r))
            .collect::<Result<Vec<_>, _>>()
            .map(Json)
    })
    .await
}

pub fn detail(app: &App, store: &Store, id: i64) -> Result<CampaignDetail, ApiError> {
    let row = require_campaign(store, id)?;
    let cfg = stored_config(&row)?;
    let gens = store.generations(id)?;
    let references = match gens.last() {
        Some(g) => {
            let d = generation_dto(store, id, g)?;
            json!({"generation": d.generation, "unforced": d.unforced, "open_loop": d.open_loop})
        }
        None => Value::Null,
    };
    let summary = match crate::campaign::summary(store, id, std::time::Duration::ZERO) {
        Ok(s) => serde_json::to_value(s).unwrap_or(Value::Null),
        Err(_) => Value::Null,
    };
    Ok(CampaignDetail {
        row: campaign_row(app, store, &row)?,
        config: serde_json::to_value(&cfg).unwrap_or(Value::Null),
        seed: format!("{:016x}", row.seed),
        mlc_version: row.mlc_version.clone(),
        code_version: row.code_version.clone(),
        references,
        summary,
    })
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}", params(("id" = i64, Path)),
    responses((status = 200, body = CampaignDetail), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn get(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<CampaignDetail>, ApiError> {
    let a = app.clone();
    app.store(move |s| detail(&a, s, id).map(Json)).await
}

/// Most rows `GET .../in-flight` answers.
const IN_FLIGHT_ROWS: usize = 10_000;

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/in-flight", params(("id" = i64, Path)),
    responses((status = 200, body = Vec<crate::campaign::in_flight::FlightRow>,
               description = "the running campaign's evaluations in flight on its evaluator (queued, running on which node, lost), in (generation, slot, repetition) order; empty when it is not running or evaluates in process"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn in_flight(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Vec<crate::campaign::in_flight::FlightRow>>, ApiError> {
    let a = app.clone();
    app.store(move |s| {
        require_campaign(s, id)?;
        Ok(Json(
            a.manager.in_flight(id, IN_FLIGHT_ROWS).unwrap_or_default(),
        ))
    })
    .await
}

/// A config from a request body: a full config object, or `{"preset", "set"}`.
pub fn config_from_body(value: &Value) -> Result<CampaignConfig, ApiError> {
    use crate::campaign::ConfigRequestError as E;
    CampaignConfig::from_preset_request(value).map_err(|e| match e {
        E::UnknownPreset { name, known } => {
            ApiError::field("preset", format!("no preset {name:?}; one of {known}"))
        }
        E::UnknownField { path } => ApiError::field(path.clone(), format!("unknown field {path}")),
        E::Type { path, message } => ApiError::InvalidField {
            field: (!path.is_empty()).then_some(path),
            message,
        },
        E::Invalid(v) => v.into(),
    })
}

#[utoipa::path(post, path = "/api/v1/campaigns",
    request_body(content = Object, description = "a campaign config, or {\"preset\": name, \"set\": {\"gp.generations\": 3}}"),
    responses((status = 201, body = Created, headers(("Location" = String))),
              (status = 400, body = crate::web::error::ErrorResponse),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn create(State(app): State<Arc<App>>, req: Request) -> Result<Response, ApiError> {
    let bytes = json_bytes(req).await?;
    let value: Value = parse_json(&bytes)?;
    if !value.is_object() {
        return Err(ApiError::InvalidField {
            field: None,
            message: "the body must be a JSON object: a config, or {\"preset\", \"set\"}".into(),
        });
    }
    let cfg = config_from_body(&value)?;
    let is_max = cfg.goal.is_max();
    let a = app.clone();
    let id = tokio::task::spawn_blocking(move || a.manager.submit(cfg))
        .await
        .map_err(crate::web::error::rethrow)??;
    app.hub.set_direction(id, is_max);
    let location = format!("/api/v1/campaigns/{id}");
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(Created { id }),
    )
        .into_response())
}

fn status_now(app: &App, store: &Store, id: i64) -> Result<String, ApiError> {
    let row = require_campaign(store, id)?;
    Ok(campaign_row(app, store, &row)?.status)
}

#[utoipa::path(post, path = "/api/v1/campaigns/{id}/stop", params(("id" = i64, Path)),
    responses((status = 202, body = StatusAnswer), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn stop(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<(StatusCode, Json<StatusAnswer>), ApiError> {
    let a = app.clone();
    app.store(move |s| {
        require_campaign(s, id)?;
        let stopping = a.manager.stop(id)?;
        let status = if stopping {
            "stopping".to_string()
        } else {
            status_now(&a, s, id)?
        };
        Ok((StatusCode::ACCEPTED, Json(StatusAnswer { id, status })))
    })
    .await
}

#[utoipa::path(post, path = "/api/v1/campaigns/{id}/resume", params(("id" = i64, Path)),
    responses((status = 202, body = StatusAnswer), (status = 404, body = crate::web::error::ErrorResponse),
              (status = 409, body = crate::web::error::ErrorResponse)))]
pub async fn resume(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<(StatusCode, Json<StatusAnswer>), ApiError> {
    let a = app.clone();
    app.store(move |s| {
        let row = require_campaign(s, id)?;
        if let Ok(cfg) = stored_config(&row) {
            a.hub.set_direction(id, cfg.goal.is_max());
        }
        a.manager.resume(id)?;
        let status = status_now(&a, s, id)?;
        Ok((StatusCode::ACCEPTED, Json(StatusAnswer { id, status })))
    })
    .await
}

#[utoipa::path(delete, path = "/api/v1/campaigns/{id}", params(("id" = i64, Path)),
    responses((status = 204), (status = 404, body = crate::web::error::ErrorResponse),
              (status = 409, body = crate::web::error::ErrorResponse)))]
pub async fn delete(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<StatusCode, ApiError> {
    let a = app.clone();
    app.store(move |s| {
        require_campaign(s, id)?;
        a.manager.delete(id)?;
        a.hub.forget(id);
        a.figures.forget(id);
        a.views.clear();
        Ok(StatusCode::NO_CONTENT)
    })
    .await
}
