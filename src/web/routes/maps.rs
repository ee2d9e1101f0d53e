//! `/maps`: an open-loop map (J_K, J_W, C_mu over frequency x duty cycle) of a campaign config's
//! mixing layer, run in the background on its own thread (one at a time: a map uses every
//! core), with a status to poll. Jobs live in memory only; the last few are kept.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::extract::{Request, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use utoipa::ToSchema;

use crate::campaign::config::{MapGrid, OpenLoopSource, PlantKind};
use crate::campaign::open_loop_reference::map_points;
use crate::store::OpenLoopPointRow;

use super::campaigns::config_from_body;
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{ApiPath, json_bytes, parse_json};

/// Finished jobs kept for polling.
const KEEP_JOBS: usize = 32;

/// `{"config": <config or {"preset", "set"}>, "seed": N, "grid"?: {f_min, f_max, frequencies,
/// duty_cycles}}`; without `grid`, the config's own map grid (or the paper's).
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MapRequest {
    #[schema(value_type = Object)]
    pub config: Value,
    pub seed: Option<u64>,
    #[schema(value_type = Object)]
    pub grid: Option<Value>,
}

#[derive(Clone, Debug, Serialize, ToSchema)]
pub struct MapStatus {
    pub id: u64,
    /// running | finished | failed
    pub status: String,
    pub points: usize,
    #[schema(value_type = Object)]
    pub result: Value,
    pub error: Option<String>,
    pub started_ms: i64,
    pub elapsed_s: f64,
}

#[derive(Clone, Debug)]
struct Job {
    status: &'static str,
    expected: usize,
    points: Option<Vec<OpenLoopPointRow>>,
    error: Option<String>,
    started: std::time::Instant,
    started_ms: i64,
    elapsed_s: Option<f64>,
    goal: Option<crate::analysis::Goal>,
}

#[derive(Default)]
pub struct MapJobs {
    inner: Mutex<(u64, BTreeMap<u64, Job>)>,
}

impl MapJobs {
    fn status(&self, id: u64) -> Option<MapStatus> {
        let g = self.inner.lock().ok()?;
        let j = g.1.get(&id)?;
        let result = match &j.points {
            Some(points) => {
                let best = j.goal.and_then(|goal| {
                    points
                        .iter()
                        .filter(|p| p.j.is_finite())
                        .min_by(|a, b| goal.cost(a.j).total_cmp(&goal.cost(b.j)))
                });
                json!({"points": points, "best": best})
            }
            None => Value::Null,
        };
        Some(MapStatus {
            id,
            status: j.status.to_string(),
            points: j.expected,
            result,
            error: j.error.clone(),
            started_ms: j.started_ms,
            elapsed_s: j
                .elapsed_s
                .unwrap_or_else(|| j.started.elapsed().as_secs_f64()),
        })
    }
}

fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

#[utoipa::path(post, path = "/api/v1/maps", request_body = MapRequest,
    responses((status = 202, body = MapStatus, headers(("Location" = String))),
              (status = 409, body = crate::web::error::ErrorResponse),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn create(State(app): State<Arc<App>>, req: Request) -> Result<Response, ApiError> {
    let bytes = json_bytes(req).await?;
    let r: MapRequest = parse_json(&bytes)?;
    let cfg = config_from_body(&r.config).map_err(|e| match e {
        ApiError::InvalidField { field, message } => ApiError::InvalidField {
            field: Some(format!("config.{}", field.unwrap_or_default())),
            message,
        },
        ApiError::OutOfRange { field, message } => ApiError::OutOfRange {
            field: format!("config.{field}"),
            message,
        },
        other => other,
    })?;
    if cfg.plant != PlantKind::MixingLayer {
        return Err(ApiError::field(
            "config.plant",
            "an open-loop map runs on the simulated mixing layer only",
        ));
    }
    let grid: MapGrid = match r.grid {
        Some(g) => serde_json::from_value(g).map_err(|e| ApiError::field("grid", e.to_string()))?,
        None => match &cfg.references.open_loop {
            OpenLoopSource::Map(g) => g.clone(),
            _ => MapGrid::default(),
        },
    };
    // The grid's ranges are the config's own rules: validate it as the config's map.
    let mut check = cfg.clone();
    check.references.open_loop = OpenLoopSource::Map(grid.clone());
    check.validate().map_err(|v| {
        let e: ApiError = v.into();
        match e {
            ApiError::OutOfRange { field, message } => ApiError::OutOfRange {
                field: field.replace("references.open_loop.map", "grid"),
                message,
            },
            other => other,
        }
    })?;
    let seed = r.seed.unwrap_or(cfg.seed);
    let expected = grid.frequency_list().len() * grid.duty_cycles.len();
    let id = {
        let mut g = app
            .maps
            .inner
            .lock()
            .map_err(|_| ApiError::Internal("map jobs lock".into()))?;
        if g.1.values().any(|j| j.status == "running") {
            return Err(ApiError::Conflict(
                "an open-loop map is already running (one at a time: a map uses every core)".into(),
            ));
        }
        g.0 += 1;
        let id = g.0;
        g.1.insert(
            id,
            Job {
                status: "running",
                expected,
                points: None,
                error: None,
                started: std::time::Instant::now(),
                started_ms: now_ms(),
                elapsed_s: None,
                goal: cfg.goal.goal(),
            },
        );
        while g.1.len() > KEEP_JOBS {
            let Some(oldest) =
                g.1.iter()
                    .find(|(_, j)| j.status != "running")
                    .map(|(k, _)| *k)
            else {
                break;
            };
            g.1.remove(&oldest);
        }
        id
    };
    let a = app.clone();
    std::thread::Builder::new()
        .name(format!("map-{id}"))
        .spawn(move || {
            let r = map_points(&cfg, &grid, seed);
            if let Ok(mut g) = a.maps.inner.lock()
                && let Some(j) = g.1.get_mut(&id)
            {
                j.elapsed_s = Some(j.started.elapsed().as_secs_f64());
                match r {
                    Ok(p) => {
                        j.status = "finished";
                        j.points = Some(p);
                    }
                    Err(e) => {
                        j.status = "failed";
                        j.error = Some(e.to_string());
                    }
                }
            }
        })
        .map_err(|e| ApiError::Internal(format!("starting the map thread: {e}")))?;
    let status = app
        .maps
        .status(id)
        .ok_or_else(|| ApiError::Internal("a map job vanished".into()))?;
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, format!("/api/v1/maps/{id}"))],
        Json(status),
    )
        .into_response())
}

#[utoipa::path(get, path = "/api/v1/maps/{id}", params(("id" = u64, Path)),
    responses((status = 200, body = MapStatus), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn get(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<u64>,
) -> Result<Json<MapStatus>, ApiError> {
    app.maps
        .status(id)
        .map(Json)
        .ok_or_else(|| ApiError::not_found(format!("no map job {id}")))
}
