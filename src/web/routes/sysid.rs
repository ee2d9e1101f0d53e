//! `/sysid`: ERA/OKID system identification of the simulated mixing layer
//! (`campaign::sysid::run_sysid_until`) as a background job. The request names the flow, the
//! station and the few sizes a researcher changes; everything else is the library's default.
//! Every size is checked here, before a thread starts, with the field and its allowed range.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::response::Response;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::ToSchema;

use crate::analysis::sysid::OkidOptions;
use crate::campaign::CampaignConfig;
use crate::campaign::config::FlowCondition;
use crate::campaign::sysid::{SysidRequest, SysidRunError, run_sysid_until};

use super::jobs::{self, JobStatus};
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{json_bytes, parse_json};

/// The job kind (and the route's name).
pub const KIND: &str = "sysid";

/// `{"flow", "x", "order", "repeats", ...}`; every field optional (the paper's identification:
/// LS, x = 200 mm, order 15, R = 300, observer order 40, 100 Markov parameters, 30 s runs,
/// three map seeds).
#[derive(Clone, Debug, Default, Deserialize, Serialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SysidJobRequest {
    /// `"ls"`, `"hs"` or `{"custom": {"u1", "u2", "theta_mm"}}`.
    #[schema(value_type = Object)]
    pub flow: Option<FlowCondition>,
    /// Rake station downstream of the trailing edge (mm), 0 < x <= 2000.
    pub x: Option<f64>,
    /// ERA model order r, 1 <= r <= 200 and at most the Hankel matrix's columns,
    /// `(markov - 1) - (markov - 1) / 2`.
    pub order: Option<usize>,
    /// Repeats R of the identification sequence that are phase-averaged, 2 ..= 100000.
    pub repeats: Option<usize>,
    /// Repeats of the held-out sequence (default: `repeats`).
    pub holdout_repeats: Option<usize>,
    /// OKID observer order l (samples of 4 ms), 1 ..= 200 with `t_run / 4 ms >= 2 + 45 l`.
    pub observer_order: Option<usize>,
    /// Markov parameters OKID recovers, 3 ..= 2000.
    pub markov: Option<usize>,
    /// Length of one recorded run (s), 1 ..= 600.
    pub t_run: Option<f64>,
    pub seed: Option<u64>,
    /// Noise seeds of the open-loop map set beside J_model, 0 (no map) ..= 100.
    pub map_seeds: Option<u64>,
}

fn range(field: &str, message: String) -> ApiError {
    ApiError::OutOfRange {
        field: field.into(),
        message,
    }
}

/// The library's request for a body, or the field at fault.
pub fn request_of(r: &SysidJobRequest) -> Result<SysidRequest, ApiError> {
    let flow = r.flow.unwrap_or(FlowCondition::Ls);
    let x = r.x.unwrap_or(200.0);
    let mut cfg = CampaignConfig::default();
    cfg.mixing_layer.flow = vec![flow];
    cfg.mixing_layer.station_mm = x;
    cfg.validate().map_err(|v| {
        let e: ApiError = v.into();
        match e {
            ApiError::OutOfRange { field, message } => {
                let field = if field == "mixing_layer.station_mm" {
                    "x".to_string()
                } else if let Some(rest) = field.strip_prefix("mixing_layer.flow[0]") {
                    format!("flow{rest}")
                } else {
                    field
                };
                ApiError::OutOfRange { field, message }
            }
            other => other,
        }
    })?;
    let base =
        SysidRequest::from_campaign(&cfg).map_err(|e| ApiError::field("flow", e.to_string()))?;
    let okid = OkidOptions {
        observer_order: r.observer_order.unwrap_or(base.okid.observer_order),
        markov: r.markov.unwrap_or(base.okid.markov),
        ..base.okid
    };
    let req = SysidRequest {
        order: r.order.unwrap_or(base.order),
        repeats: r.repeats.unwrap_or(base.repeats),
        holdout_repeats: r.holdout_repeats,
        t_run: r.t_run.unwrap_or(base.t_run),
        seed: r.seed.unwrap_or(base.seed),
        map_seeds: r.map_seeds.unwrap_or(base.map_seeds),
        okid,
        ..base
    };
    // The library's ranges (they name their field), before any thread starts.
    req.validate().map_err(|e| match e {
        SysidRunError::OutOfRange {
            field,
            value,
            allowed,
        } => range(field, format!("must be {allowed}, got {value}")),
        other => ApiError::field("flow", other.to_string()),
    })?;
    Ok(req)
}

#[utoipa::path(post, path = "/api/v1/sysid", request_body = SysidJobRequest,
    responses((status = 202, body = JobStatus, headers(("Location" = String))),
              (status = 409, body = crate::web::error::ErrorResponse),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn create(State(app): State<Arc<App>>, req: Request) -> Result<Response, ApiError> {
    let bytes = json_bytes(req).await?;
    let body: SysidJobRequest = parse_json(&bytes)?;
    let req = request_of(&body)?;
    let total = req.repeats + req.holdout_repeats.unwrap_or(req.repeats) + req.map_seeds as usize;
    let echo = serde_json::to_value(&req).unwrap_or(Value::Null);
    let job = app.sysid.start(KIND, echo, total, move |job| {
        let report = run_sysid_until(&req, &|d, t| job.progress(d, t), job.stop_flag())
            .map_err(|e| e.to_string())?;
        serde_json::to_value(&report).map_err(|e| format!("encoding the report: {e}"))
    })?;
    Ok(jobs::accepted(&job))
}

jobs::job_handlers!(
    sysid,
    KIND,
    "/api/v1/sysid/{id}",
    "/api/v1/sysid/{id}/events",
    "result: the SysidReport once finished"
);
