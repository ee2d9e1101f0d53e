//! Figures re-simulated on demand (the simulation is deterministic, so nothing large is stored):
//! one stored evaluation's, a generation's reference's, and `POST /laws/run` (one law on a
//! plant: its costs and, when asked, its figures). Simulations run on blocking threads, at most
//! [`SIMULATIONS`] at once so a burst of figure requests cannot starve a running campaign; an
//! evaluation's figures are cached (they never change) and served with immutable cache headers.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use axum::body::Bytes;
use axum::extract::{Request, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

use crate::analysis::FigureWindow;
use crate::campaign::CampaignConfig;
use crate::campaign::law_run::{self, LawRunRequest, ReferenceKind};

use super::campaigns::config_from_body;
use super::read::{require_campaign, stored_config};
use crate::web::App;
use crate::web::error::{ApiError, rethrow};
use crate::web::extract::{ApiPath, ApiQuery, json_bytes, parse_json};

/// Simulations run for the API at once.
pub const SIMULATIONS: usize = 2;
/// Figure documents kept in memory.
const CACHE: usize = 64;

/// A small FIFO cache of serialised figure documents.
#[derive(Default)]
pub struct FigureCache {
    inner: Mutex<(HashMap<String, Bytes>, VecDeque<String>)>,
}

impl FigureCache {
    fn get(&self, key: &str) -> Option<Bytes> {
        self.inner.lock().ok()?.0.get(key).cloned()
    }
    fn put(&self, key: String, value: Bytes) {
        if let Ok(mut g) = self.inner.lock() {
            if g.0.insert(key.clone(), value).is_none() {
                g.1.push_back(key);
            }
            while g.1.len() > CACHE {
                if let Some(old) = g.1.pop_front() {
                    g.0.remove(&old);
                }
            }
        }
    }
    /// Forget a deleted campaign's figures (its id may be used again).
    pub fn forget(&self, campaign: i64) {
        if let Ok(mut g) = self.inner.lock() {
            let prefix = format!("{campaign}/");
            g.0.retain(|k, _| !k.starts_with(&prefix));
            g.1.retain(|k| !k.starts_with(&prefix));
        }
    }
}

fn json_response(body: Bytes, immutable: bool) -> Response {
    let cache = if immutable {
        "private, max-age=31536000, immutable"
    } else {
        "no-cache"
    };
    (
        [
            (header::CONTENT_TYPE, "application/json"),
            (header::CACHE_CONTROL, cache),
        ],
        body,
    )
        .into_response()
}

async fn simulate<T, F>(app: &Arc<App>, f: F) -> Result<T, ApiError>
where
    T: Send + 'static,
    F: FnOnce() -> Result<T, ApiError> + Send + 'static,
{
    let _permit = app
        .simulations
        .acquire()
        .await
        .map_err(|_| ApiError::Internal("the server is shutting down".into()))?;
    tokio::task::spawn_blocking(f).await.map_err(rethrow)?
}

fn encode(v: &impl serde::Serialize) -> Result<Bytes, ApiError> {
    serde_json::to_vec(v)
        .map(Bytes::from)
        .map_err(|e| ApiError::Internal(format!("encoding figures: {e}")))
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/evaluations/{g}/{slot}/{rep}/figures",
    params(("id" = i64, Path), ("g" = u32, Path), ("slot" = u32, Path), ("rep" = u32, Path)),
    responses((status = 200, description = "the evaluation re-simulated: {stored, recomputed, identical, figures}"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn evaluation(
    State(app): State<Arc<App>>,
    ApiPath((id, g, slot, rep)): ApiPath<(i64, u32, u32, u32)>,
) -> Result<Response, ApiError> {
    let key = format!("{id}/e/{g}/{slot}/{rep}");
    if let Some(b) = app.figures.get(&key) {
        return Ok(json_response(b, true));
    }
    let store = app.open_store()?;
    let body = simulate(&app, move || {
        require_campaign(&store, id)?;
        let f = law_run::evaluation_figures(&store, id, g, slot, rep, FigureWindow::default())?;
        encode(&f)
    })
    .await?;
    app.figures.put(key, body.clone());
    Ok(json_response(body, true))
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct WhichQuery {
    /// unforced | open_loop (default unforced)
    pub which: Option<String>,
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/references/{g}/figures",
    params(("id" = i64, Path), ("g" = u32, Path), WhichQuery),
    responses((status = 200, description = "the generation's reference re-simulated, with its figures"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn reference(
    State(app): State<Arc<App>>,
    ApiPath((id, g)): ApiPath<(i64, u32)>,
    ApiQuery(q): ApiQuery<WhichQuery>,
) -> Result<Response, ApiError> {
    let which = match q.which.as_deref().unwrap_or("unforced") {
        "unforced" => ReferenceKind::Unforced,
        "open_loop" => ReferenceKind::OpenLoop,
        other => {
            return Err(ApiError::field(
                "which",
                format!("must be unforced or open_loop, got {other:?}"),
            ));
        }
    };
    let key = format!("{id}/r/{g}/{which:?}");
    if let Some(b) = app.figures.get(&key) {
        return Ok(json_response(b, true));
    }
    let store = app.open_store()?;
    let body = simulate(&app, move || {
        require_campaign(&store, id)?;
        let f = law_run::reference_figures(&store, id, g, which, FigureWindow::default())?;
        encode(&f)
    })
    .await?;
    app.figures.put(key, body.clone());
    Ok(json_response(body, true))
}

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct ForcingQuery {
    /// Forcing frequency, Hz.
    pub f: f64,
    /// Duty cycle in (0, 1).
    pub dc: f64,
}

/// The figures of one open-loop forcing on a campaign's plant, with the campaign's map seed
/// (the point of its map a user clicked): `{"f", "dc", "seed", "k", "w", "figures"}`.
#[derive(Clone, Debug, serde::Serialize)]
struct ForcingFigures {
    campaign_id: i64,
    f: f64,
    dc: f64,
    #[serde(with = "crate::store::hex_u64")]
    seed: u64,
    k: f64,
    w: f64,
    figures: crate::analysis::Figures,
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/map/figures",
    params(("id" = i64, Path), ForcingQuery),
    responses((status = 200, description = "one forcing of the campaign's map re-simulated: {f, dc, seed, k, w, figures}"),
              (status = 404, body = crate::web::error::ErrorResponse),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn forcing(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<ForcingQuery>,
) -> Result<Response, ApiError> {
    if !(q.f.is_finite() && q.f > 0.0 && q.f <= crate::campaign::config::MAX_FORCING_HZ) {
        return Err(ApiError::field(
            "f",
            format!(
                "must be in (0, {}] Hz, got {}",
                crate::campaign::config::MAX_FORCING_HZ,
                q.f
            ),
        ));
    }
    if !(q.dc.is_finite() && q.dc > 0.0 && q.dc < 1.0) {
        return Err(ApiError::field(
            "dc",
            format!("must be in (0, 1), got {}", q.dc),
        ));
    }
    let key = format!("{id}/m/{}/{}", q.f.to_bits(), q.dc.to_bits());
    if let Some(b) = app.figures.get(&key) {
        return Ok(json_response(b, true));
    }
    let store = app.open_store()?;
    let body = simulate(&app, move || {
        let cfg = stored_config(&require_campaign(&store, id)?)?;
        let seed = crate::campaign::open_loop_reference::map_seed(&cfg);
        let (k, w, figures) =
            law_run::open_loop_figures(&cfg, q.f, q.dc, seed, FigureWindow::default())?;
        encode(&ForcingFigures {
            campaign_id: id,
            f: q.f,
            dc: q.dc,
            seed,
            k,
            w,
            figures,
        })
    })
    .await?;
    app.figures.put(key, body.clone());
    Ok(json_response(body, true))
}

/// `{"lisp", "campaign"?: id, "config"?: config or {"preset", "set"}, "seed"?: N,
/// "figures"?: bool, "interpreter"?: bool}`: the plant of a stored campaign or of a config.
#[derive(Clone, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LawRun {
    pub lisp: String,
    pub campaign: Option<i64>,
    #[schema(value_type = Object)]
    pub config: Option<Value>,
    pub seed: Option<u64>,
    #[serde(default)]
    pub figures: bool,
    #[serde(default)]
    pub interpreter: bool,
}

#[utoipa::path(post, path = "/api/v1/laws/run", request_body = LawRun,
    responses((status = 200, description = "LawReport: J, cost, per-condition K/W/C_mu/duty/dominant frequency, figures"),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn run(State(app): State<Arc<App>>, req: Request) -> Result<Response, ApiError> {
    let bytes = json_bytes(req).await?;
    let r: LawRun = parse_json(&bytes)?;
    super::laws::parse_law(&r.lisp)?;
    let cfg: CampaignConfig = match (r.campaign, &r.config) {
        (Some(_), Some(_)) => {
            return Err(ApiError::field(
                "config",
                "give either a campaign or a config, not both",
            ));
        }
        (Some(id), None) => {
            app.store(move |s| stored_config(&require_campaign(s, id)?))
                .await?
        }
        (None, Some(c)) => config_from_body(c)?,
        (None, None) => CampaignConfig::default(),
    };
    let request = LawRunRequest {
        seed: r.seed.unwrap_or(cfg.seed),
        config: cfg,
        lisp: r.lisp,
        interpreter: r.interpreter,
        figures: r.figures.then(FigureWindow::default),
    };
    let body = simulate(&app, move || encode(&law_run::run_law(&request)?)).await?;
    Ok(json_response(body, false))
}
