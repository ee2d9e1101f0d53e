//! `/robust`: robustness of a law, a periodic forcing, or a stored campaign's best law and
//! open-loop reference across flow conditions (`campaign::robust`), as a background job. The
//! body is checked here before a thread starts: exactly one subject, a law that parses (its
//! column), conditions that exist, and the config's own ranges under the body's field names.

use std::sync::Arc;

use axum::extract::{Request, State};
use axum::response::Response;
use serde::Deserialize;
use serde_json::{Value, json};
use utoipa::ToSchema;

use crate::campaign::config::{FlowCondition, OpenLoopSource, PlantKind};
use crate::campaign::robust::{
    MAX_EVALUATIONS, Observer, RobustRequest, Subject, campaign_robustness_observed,
    robustness_observed, runs_of,
};
use crate::campaign::{CampaignConfig, Objective};
use crate::gp::Expr;

use super::jobs::{self, JobStatus};
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{json_bytes, parse_json};

/// The job kind (and the route's name).
pub const KIND: &str = "robust";

/// Periodic on/off forcing.
#[derive(Clone, Copy, Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ForcingDto {
    /// Hz.
    pub f: f64,
    /// Duty cycle in (0, 1).
    pub dc: f64,
}

/// One of `law`, `forcing` or `campaign`; the conditions and sizes.
#[derive(Clone, Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RobustJobRequest {
    /// A law in LISP over S0..S20 (the mixing layer's probes).
    pub law: Option<String>,
    pub forcing: Option<ForcingDto>,
    /// A stored campaign: its best law and its open-loop reference, trained in the campaign's
    /// own conditions at its station, goal and T (`train`, `x`, `goal`, `t` are then refused).
    pub campaign: Option<i64>,
    /// Training condition(s): `"ls"`, `"hs"`, `{"custom": {"u1", "u2", "theta_mm"}}` or a list
    /// (default `"ls"`).
    #[schema(value_type = Object)]
    pub train: Option<Value>,
    /// Test condition(s), as `train` (default `"hs"`).
    #[schema(value_type = Object)]
    pub test: Option<Value>,
    /// Rake station (mm), default 200.
    pub x: Option<f64>,
    /// `max_w` (default), `max_k`, `min_w` or `min_k`.
    #[schema(value_type = String)]
    pub goal: Option<Objective>,
    /// Evaluation time T (s), default the mixing layer's 10 s.
    pub t: Option<f64>,
    /// Evaluations per condition (and unforced runs pooled for its reference), 1 ..= 1000,
    /// default 10.
    pub evaluations: Option<usize>,
    pub seed: Option<u64>,
}

/// A condition or a list of them, named by `field` in errors.
fn conditions(
    field: &str,
    v: Option<&Value>,
    default: FlowCondition,
) -> Result<Vec<FlowCondition>, ApiError> {
    let one = |v: &Value, at: String| -> Result<FlowCondition, ApiError> {
        serde_json::from_value(v.clone()).map_err(|e| {
            ApiError::field(
                at,
                format!("a flow condition is \"ls\", \"hs\" or {{\"custom\": {{\"u1\", \"u2\", \"theta_mm\"}}}}: {e}"),
            )
        })
    };
    match v {
        None => Ok(vec![default]),
        Some(Value::Array(a)) if a.is_empty() => {
            Err(ApiError::field(field, "list at least one flow condition"))
        }
        Some(Value::Array(a)) => a
            .iter()
            .enumerate()
            .map(|(i, x)| one(x, format!("{field}[{i}]")))
            .collect(),
        Some(x) => Ok(vec![one(x, field.to_string())?]),
    }
}

/// The config's violation paths under the body's names.
fn rename(e: ApiError, n_train: usize, campaign: bool) -> ApiError {
    let ApiError::OutOfRange { field, message } = e else {
        return e;
    };
    let field = if field == "mixing_layer.station_mm" {
        "x".into()
    } else if let Some(forcing) = field.strip_prefix("references.open_loop.given.") {
        format!("forcing.{forcing}")
    } else if let Some(rest) = field.strip_prefix("mixing_layer.flow[") {
        match rest.split_once(']') {
            Some((i, tail)) => match i.parse::<usize>() {
                Ok(i) if i < n_train && !campaign => format!("train[{i}]{tail}"),
                Ok(i) => format!("test[{}]{tail}", i.saturating_sub(n_train)),
                Err(_) => field,
            },
            None => field,
        }
    } else if field == "mixing_layer.flow" {
        if campaign {
            "test".into()
        } else {
            "train".into()
        }
    } else {
        field
    };
    ApiError::OutOfRange { field, message }
}

/// What a job runs.
enum Plan {
    Subject(Box<RobustRequest>),
    Campaign {
        id: i64,
        test: Vec<FlowCondition>,
        evaluations: usize,
        seed: u64,
    },
}

fn refuse_with_campaign(r: &RobustJobRequest) -> Result<(), ApiError> {
    for (name, given) in [
        ("train", r.train.is_some()),
        ("x", r.x.is_some()),
        ("goal", r.goal.is_some()),
        ("t", r.t.is_some()),
    ] {
        if given {
            return Err(ApiError::field(
                name,
                format!(
                    "a campaign's robustness runs in its own training conditions, station, goal \
                     and T: leave out {name}"
                ),
            ));
        }
    }
    Ok(())
}

fn evaluations(r: &RobustJobRequest) -> Result<usize, ApiError> {
    let n = r.evaluations.unwrap_or(10);
    if !(1..=MAX_EVALUATIONS).contains(&n) {
        return Err(ApiError::OutOfRange {
            field: "evaluations".into(),
            message: format!("must be in [1, {MAX_EVALUATIONS}], got {n}"),
        });
    }
    Ok(n)
}

/// A law or forcing study: its request, checked.
fn subject_plan(r: &RobustJobRequest) -> Result<(Plan, Value, usize), ApiError> {
    let subject = match (&r.law, &r.forcing) {
        (Some(lisp), None) => Subject::Law {
            lisp: lisp.trim().to_string(),
        },
        (None, Some(f)) => Subject::Forcing { f: f.f, dc: f.dc },
        _ => {
            return Err(ApiError::field(
                "law",
                "give exactly one of law (LISP), forcing ({\"f\", \"dc\"}) or campaign (an id)",
            ));
        }
    };
    let train = conditions("train", r.train.as_ref(), FlowCondition::Ls)?;
    let test = conditions("test", r.test.as_ref(), FlowCondition::Hs)?;
    for (i, c) in test.iter().enumerate() {
        if train.contains(c) || test[..i].contains(c) {
            return Err(ApiError::field(
                format!("test[{i}]"),
                "this condition is already listed: every condition is run once",
            ));
        }
    }
    let goal = r.goal.unwrap_or(Objective::MaxW);
    if goal.goal().is_none() {
        return Err(ApiError::field(
            "goal",
            "robustness reports J of K or W: max_w, max_k, min_w or min_k",
        ));
    }
    let mut config = CampaignConfig {
        goal,
        t: r.t,
        ..CampaignConfig::default()
    };
    config.mixing_layer.flow = train.iter().chain(&test).copied().collect();
    config.mixing_layer.station_mm = r.x.unwrap_or(200.0);
    // The forcing's ranges are the config's given open-loop reference's.
    let mut check = config.clone();
    if let Subject::Forcing { f, dc } = subject {
        check.references.open_loop = OpenLoopSource::Given { f, dc };
    }
    check
        .validate()
        .map_err(|v| rename(v.into(), train.len(), false))?;
    if let Subject::Law { lisp } = &subject {
        Expr::parse_with_layout(lisp, &config.gp_config().inputs).map_err(|e| {
            ApiError::BadLisp {
                message: format!("law: {e}"),
                column: e.column,
            }
        })?;
    }
    let req = RobustRequest {
        config,
        subject,
        evaluations: evaluations(r)?,
        seed: r.seed.unwrap_or(1),
    };
    let total = runs_of(&req);
    let echo = json!({
        "subject": req.subject,
        "train": train,
        "test": test,
        "x": req.config.mixing_layer.station_mm,
        "goal": goal,
        "t": req.config.t_eval(),
        "evaluations": req.evaluations,
        "seed": req.seed,
    });
    Ok((Plan::Subject(Box::new(req)), echo, total))
}

#[utoipa::path(post, path = "/api/v1/robust", request_body = RobustJobRequest,
    responses((status = 202, body = JobStatus, headers(("Location" = String))),
              (status = 404, body = crate::web::error::ErrorResponse),
              (status = 409, body = crate::web::error::ErrorResponse),
              (status = 422, body = crate::web::error::ErrorResponse)))]
pub async fn create(State(app): State<Arc<App>>, req: Request) -> Result<Response, ApiError> {
    let bytes = json_bytes(req).await?;
    let r: RobustJobRequest = parse_json(&bytes)?;
    let (plan, echo, total) = match r.campaign {
        None => subject_plan(&r)?,
        Some(id) => {
            if r.law.is_some() || r.forcing.is_some() {
                return Err(ApiError::field(
                    "campaign",
                    "give exactly one of law, forcing or campaign",
                ));
            }
            refuse_with_campaign(&r)?;
            let evaluations = evaluations(&r)?;
            let seed = r.seed.unwrap_or(1);
            let test = conditions("test", r.test.as_ref(), FlowCondition::Hs)?;
            // The campaign, its plant and its best law are checked now, not in the job.
            let t = test.clone();
            let (echo, total) = app
                .store(move |s| {
                    let row = s.campaign(id)?.ok_or_else(|| ApiError::no_campaign(id))?;
                    let mut cfg: CampaignConfig = serde_json::from_str(&row.config_json)
                        .map_err(|e| ApiError::Internal(format!("campaign {id}'s config: {e}")))?;
                    if cfg.plant != PlantKind::MixingLayer || cfg.goal.goal().is_none() {
                        return Err(ApiError::field(
                            "campaign",
                            "robustness runs the simulated mixing layer with a K or W goal",
                        ));
                    }
                    let summary = crate::campaign::summary(s, id, std::time::Duration::ZERO)?;
                    let train = cfg.mixing_layer.flow.clone();
                    for f in &t {
                        if !cfg.mixing_layer.flow.contains(f) {
                            cfg.mixing_layer.flow.push(*f);
                        }
                    }
                    cfg.validate()
                        .map_err(|v| rename(v.into(), train.len(), true))?;
                    let studies = if summary.open_loop.is_some() { 2 } else { 1 };
                    let total = studies * 2 * evaluations * cfg.mixing_layer.flow.len();
                    let echo = json!({
                        "campaign": id,
                        "train": train,
                        "test": t,
                        "x": cfg.mixing_layer.station_mm,
                        "goal": cfg.goal,
                        "t": cfg.t_eval(),
                        "evaluations": evaluations,
                        "seed": seed,
                    });
                    Ok((echo, total))
                })
                .await?;
            (
                Plan::Campaign {
                    id,
                    test,
                    evaluations,
                    seed,
                },
                echo,
                total,
            )
        }
    };
    let a = app.clone();
    let job = app.robust.start(KIND, echo, total, move |job| {
        let obs = Observer {
            progress: &|d, t| job.progress(d, t),
            stop: job.stop_flag(),
            offset: 0,
            total: None,
        };
        match plan {
            Plan::Subject(req) => robustness_observed(&req, &obs)
                .map_err(|e| e.to_string())
                .and_then(|r| serde_json::to_value(&r).map_err(|e| e.to_string())),
            Plan::Campaign {
                id,
                test,
                evaluations,
                seed,
            } => {
                let store = a.open_store().map_err(|e| format!("{e:?}"))?;
                campaign_robustness_observed(&store, id, &test, evaluations, seed, &obs)
                    .map_err(|e| e.to_string())
                    .and_then(|r| serde_json::to_value(&r).map_err(|e| e.to_string()))
            }
        }
    })?;
    Ok(jobs::accepted(&job))
}

jobs::job_handlers!(
    robust,
    KIND,
    "/api/v1/robust/{id}",
    "/api/v1/robust/{id}/events",
    "result: a RobustReport (law, forcing) or {campaign_id, best_law, open_loop} once finished"
);
