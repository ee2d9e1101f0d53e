//! The read-only views of a stored campaign: generations (incremental), the cost series for
//! charts (downsampled on the server), the individuals of a generation (sorted, paged), one
//! individual with its genealogy, the best law, and the stored open-loop map. Everything is
//! computed from the store, so a running, a resumed and a finished campaign read alike.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;

use axum::Json;
use axum::extract::State;
use serde_json::{Value, json};

use crate::campaign::CampaignConfig;
use crate::gp::Expr;
use crate::store::{EvaluationRow, GenerationRow, IndividualRow as StoredIndividual, Store};

use super::dto::*;
use super::laws::expr_tree;
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{ApiPath, ApiQuery, parse_hash};

pub fn hex(x: u64) -> String {
    format!("{x:016x}")
}

/// NaN (undefined) as JSON null.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Answers of the heavier read routes, kept while the campaign has not changed: evaluations
/// are only ever appended and a generation only ever completes, so (evaluations, complete
/// generations) identifies the content. A dashboard polling a finished campaign, or 50 of them
/// watching a running one, then costs one cheap query per request instead of a full read.
#[derive(Default)]
pub struct ViewCache {
    inner: std::sync::Mutex<HashMap<String, (Version, axum::body::Bytes)>>,
}

/// (evaluations, complete generations) of a campaign.
type Version = (u64, usize);

const VIEW_CACHE: usize = 256;

impl ViewCache {
    /// Forget everything (a deleted campaign's id may be used again).
    pub fn clear(&self) {
        if let Ok(mut g) = self.inner.lock() {
            g.clear();
        }
    }
    fn get(&self, key: &str, version: Version) -> Option<axum::body::Bytes> {
        let g = self.inner.lock().ok()?;
        g.get(key)
            .filter(|(v, _)| *v == version)
            .map(|(_, b)| b.clone())
    }
    fn put(&self, key: String, version: Version, body: axum::body::Bytes) {
        if let Ok(mut g) = self.inner.lock() {
            if g.len() >= VIEW_CACHE && !g.contains_key(&key) {
                g.clear();
            }
            g.insert(key, (version, body));
        }
    }
}

fn version(store: &Store, id: i64) -> Result<Version, ApiError> {
    Ok((
        store.evaluation_count(id)?,
        store.generations(id)?.iter().filter(|g| g.complete).count(),
    ))
}

/// Serve `key` from the cache or compute it (inside a blocking store task).
fn cached<T: serde::Serialize>(
    app: &App,
    store: &Store,
    id: i64,
    key: String,
    compute: impl FnOnce() -> Result<T, ApiError>,
) -> Result<axum::response::Response, ApiError> {
    use axum::response::IntoResponse;
    let v = version(store, id)?;
    let body = match app.views.get(&key, v) {
        Some(b) => b,
        None => {
            let b = axum::body::Bytes::from(
                serde_json::to_vec(&compute()?)
                    .map_err(|e| ApiError::Internal(format!("encoding: {e}")))?,
            );
            app.views.put(key, v, b.clone());
            b
        }
    };
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        body,
    )
        .into_response())
}

/// Most ancestors listed for one individual (a genealogy is a DAG that can fan out).
const MAX_ANCESTRY: usize = 2000;
/// Default and largest scatter size of `series`.
const DEFAULT_POINTS: usize = 5000;
const MAX_POINTS: usize = 200_000;

pub fn require_campaign(store: &Store, id: i64) -> Result<crate::store::CampaignRow, ApiError> {
    store.campaign(id)?.ok_or_else(|| ApiError::no_campaign(id))
}

pub fn stored_config(row: &crate::store::CampaignRow) -> Result<CampaignConfig, ApiError> {
    serde_json::from_str(&row.config_json).map_err(|e| {
        ApiError::Internal(format!(
            "the stored config of campaign {} does not parse: {e}",
            row.id
        ))
    })
}

fn statistics(g: &GenerationRow) -> Value {
    g.statistics_json
        .as_deref()
        .and_then(|s| serde_json::from_str(s).ok())
        .unwrap_or(Value::Null)
}

fn stat(stats: &Value, key: &str) -> Option<f64> {
    stats["j"][key].as_f64()
}

pub fn generation_dto(store: &Store, id: i64, g: &GenerationRow) -> Result<Generation, ApiError> {
    let best_lisp = match g.best {
        Some(h) => store.individual(id, h)?.map(|i| i.lisp),
        None => None,
    };
    Ok(Generation {
        generation: g.generation,
        unforced: serde_json::to_value(g.unforced).unwrap_or(Value::Null),
        open_loop: serde_json::to_value(g.open_loop).unwrap_or(Value::Null),
        best: g.best.map(hex),
        best_lisp,
        best_j: finite(g.best_j),
        statistics: statistics(g),
        complete: g.complete,
    })
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/generations", params(("id" = i64, Path), AfterQuery),
    responses((status = 200, body = Vec<Generation>), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn generations(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<AfterQuery>,
) -> Result<Json<Vec<Generation>>, ApiError> {
    let after = q.after.unwrap_or(0);
    app.store(move |s| {
        require_campaign(s, id)?;
        s.generations(id)?
            .iter()
            .filter(|g| g.generation > after)
            .map(|g| generation_dto(s, id, g))
            .collect::<Result<Vec<_>, _>>()
            .map(Json)
    })
    .await
}

/// Keep at most `budget` of the points `idx` (indices into `js`): sorted by J, cut into
/// buckets, each bucket's minimum and maximum kept, so the extremes (the outliers a chart must
/// show) always survive and the distribution keeps its shape.
pub fn min_max_buckets(idx: &mut [usize], js: &[f64], budget: usize) -> Vec<usize> {
    if idx.len() <= budget {
        return idx.to_vec();
    }
    idx.sort_by(|&a, &b| js[a].total_cmp(&js[b]));
    let budget = budget.max(2);
    let buckets = budget / 2;
    let n = idx.len();
    let mut out = Vec::with_capacity(budget);
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).max(lo + 1);
        out.push(idx[lo]);
        if hi - 1 > lo {
            out.push(idx[hi - 1]);
        }
    }
    out.sort_unstable();
    out
}

/// The cost history and the scatter of every evaluation.
pub fn series_of(store: &Store, id: i64, max_points: usize) -> Result<Series, ApiError> {
    require_campaign(store, id)?;
    let gens = store.generations(id)?;
    let evals = store.evaluations(id)?;
    let ops: HashMap<u64, String> = store
        .individuals(id)?
        .into_iter()
        .map(|i| (i.hash, i.operation))
        .collect();
    let mut s = Series::default();
    // rms of each generation's best over its good evaluations up to that generation.
    let mut by_ind: HashMap<u64, Vec<(u32, f64)>> = HashMap::new();
    for e in &evals {
        if !e.bad && e.j.is_finite() {
            by_ind
                .entry(e.individual)
                .or_default()
                .push((e.generation, e.j));
        }
    }
    for g in &gens {
        let st = statistics(g);
        s.generation.push(g.generation);
        s.best.push(finite(g.best_j));
        s.median.push(stat(&st, "median"));
        s.q1.push(stat(&st, "q1"));
        s.q3.push(stat(&st, "q3"));
        s.open_loop
            .push(g.open_loop.and_then(|o| finite(o.measured.j)));
        s.unforced.push(finite(g.unforced.j));
        let rms = g.best.and_then(|h| by_ind.get(&h)).and_then(|v| {
            let xs: Vec<f64> = v
                .iter()
                .filter(|(gg, _)| *gg <= g.generation)
                .map(|(_, j)| *j)
                .collect();
            (xs.len() > 1).then(|| crate::campaign::summary::mean_rms(xs).1)
        });
        s.best_rms.push(rms);
    }
    // The scatter: every generation gets a share of the budget proportional to its size.
    let total = evals.len();
    s.total_points = total;
    let budget = max_points.clamp(2, MAX_POINTS);
    let js: Vec<f64> = evals.iter().map(|e| e.j).collect();
    let keep: Vec<usize> = if total <= budget {
        (0..total).collect()
    } else {
        s.downsampled = true;
        let mut groups: Vec<(u32, Vec<usize>)> = Vec::new();
        for (i, e) in evals.iter().enumerate() {
            match groups.last_mut() {
                Some((g, v)) if *g == e.generation => v.push(i),
                _ => groups.push((e.generation, vec![i])),
            }
        }
        let mut keep = Vec::with_capacity(budget);
        for (_, mut v) in groups {
            let share = (budget * v.len()).div_ceil(total).max(2);
            keep.extend(min_max_buckets(&mut v, &js, share));
        }
        keep
    };
    for i in keep {
        let e = &evals[i];
        s.points.generation.push(e.generation);
        s.points.j.push(finite(e.j));
        s.points
            .operation
            .push(ops.get(&e.individual).cloned().unwrap_or_default());
        s.points.individual.push(hex(e.individual));
        s.points.bad.push(e.bad);
    }
    Ok(s)
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/series", params(("id" = i64, Path), SeriesQuery),
    responses((status = 200, body = Series), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn series(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<SeriesQuery>,
) -> Result<axum::response::Response, ApiError> {
    let max = q.max_points.unwrap_or(DEFAULT_POINTS);
    let a = app.clone();
    app.store(move |s| {
        require_campaign(s, id)?;
        cached(&a, s, id, format!("{id}/series/{max}"), || {
            series_of(s, id, max)
        })
    })
    .await
}

fn infix(lisp: &str) -> String {
    Expr::parse(lisp)
        .map(|e| e.to_infix())
        .unwrap_or_else(|_| lisp.to_string())
}

fn mean_good(evals: &[&EvaluationRow], f: impl Fn(&EvaluationRow) -> f64) -> Option<f64> {
    let v: Vec<f64> = evals
        .iter()
        .filter(|e| !e.bad)
        .map(|e| f(e))
        .filter(|x| x.is_finite())
        .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

pub fn individuals_of(
    store: &Store,
    id: i64,
    g: u32,
    q: &IndividualsQuery,
) -> Result<IndividualPage, ApiError> {
    let row = require_campaign(store, id)?;
    let cfg = stored_config(&row)?;
    let sort = q.sort.as_deref().unwrap_or("j");
    if !matches!(sort, "j" | "size" | "first_generation") {
        return Err(ApiError::field(
            "sort",
            format!("must be j, size or first_generation, got {sort:?}"),
        ));
    }
    let default_desc = sort == "j" && cfg.goal.is_max();
    let desc = match q.order.as_deref() {
        None => default_desc,
        Some("asc") => false,
        Some("desc") => true,
        Some(o) => {
            return Err(ApiError::field(
                "order",
                format!("must be asc or desc, got {o:?}"),
            ));
        }
    };
    let limit = q.limit.unwrap_or(100);
    if limit > 10_000 {
        return Err(ApiError::OutOfRange {
            field: "limit".into(),
            message: format!("must be between 0 and 10000, got {limit}"),
        });
    }
    let offset = q.offset.unwrap_or(0);
    let here = store.evaluations_in_generation(id, g)?;
    if here.is_empty() && store.generation(id, g)?.is_none() {
        return Err(ApiError::not_found(format!(
            "campaign {id} has no generation {g}"
        )));
    }
    // Each distinct individual of the generation, in slot order of its first appearance.
    let mut order: Vec<u64> = Vec::new();
    let mut seen = HashSet::new();
    for e in &here {
        if seen.insert(e.individual) {
            order.push(e.individual);
        }
    }
    // One pass over the campaign's evaluations and individuals beats a query per individual.
    let mut inds: HashMap<u64, StoredIndividual> = store
        .individuals(id)?
        .into_iter()
        .filter(|i| seen.contains(&i.hash))
        .map(|i| (i.hash, i))
        .collect();
    let all = store.evaluations(id)?;
    let mut upto_of: HashMap<u64, Vec<&EvaluationRow>> = HashMap::new();
    for e in all
        .iter()
        .filter(|e| e.generation <= g && seen.contains(&e.individual))
    {
        upto_of.entry(e.individual).or_default().push(e);
    }
    let mut rows = Vec::with_capacity(order.len());
    for h in order {
        let Some(ind) = inds.remove(&h) else {
            continue;
        };
        let upto = upto_of.remove(&h).unwrap_or_default();
        let in_g: Vec<&EvaluationRow> = here.iter().filter(|e| e.individual == h).collect();
        rows.push(IndividualRow {
            individual: hex(h),
            infix: infix(&ind.lisp),
            lisp: ind.lisp,
            size: ind.size,
            depth: ind.depth,
            operation: ind.operation,
            first_generation: ind.first_generation,
            j: mean_good(&upto, |e| e.j),
            cost: mean_good(&upto, |e| e.cost),
            evaluations: upto.len(),
            bad: in_g.iter().all(|e| e.bad),
        });
    }
    // Undefined J (bad values) last in either order.
    let key = |r: &IndividualRow| -> f64 {
        match sort {
            "size" => f64::from(r.size),
            "first_generation" => f64::from(r.first_generation),
            _ => r.j.unwrap_or(f64::NAN),
        }
    };
    rows.sort_by(|a, b| {
        let (x, y) = (key(a), key(b));
        match (x.is_nan(), y.is_nan()) {
            (true, true) => std::cmp::Ordering::Equal,
            (true, false) => std::cmp::Ordering::Greater,
            (false, true) => std::cmp::Ordering::Less,
            _ if desc => y.total_cmp(&x),
            _ => x.total_cmp(&y),
        }
    });
    let total = rows.len();
    let rows = rows.into_iter().skip(offset).take(limit).collect();
    Ok(IndividualPage { total, rows })
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/generations/{g}/individuals",
    params(("id" = i64, Path), ("g" = u32, Path), IndividualsQuery),
    responses((status = 200, body = IndividualPage), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn individuals(
    State(app): State<Arc<App>>,
    ApiPath((id, g)): ApiPath<(i64, u32)>,
    ApiQuery(q): ApiQuery<IndividualsQuery>,
) -> Result<axum::response::Response, ApiError> {
    let a = app.clone();
    app.store(move |s| {
        require_campaign(s, id)?;
        let key = format!(
            "{id}/ind/{g}/{:?}/{:?}/{:?}/{:?}",
            q.sort, q.order, q.limit, q.offset
        );
        cached(&a, s, id, key, || individuals_of(s, id, g, &q))
    })
    .await
}

fn evaluation_dto(id: i64, e: &EvaluationRow) -> EvaluationDto {
    EvaluationDto {
        generation: e.generation,
        slot: e.slot,
        repetition: e.repetition,
        seed: hex(e.seed),
        j: finite(e.j),
        cost: finite(e.cost),
        k: finite(e.k),
        w: finite(e.w),
        c_mu: finite(e.c_mu),
        duty: finite(e.duty),
        dominant_hz: finite(e.dominant_hz),
        bad: e.bad,
        figures: format!(
            "/api/v1/campaigns/{id}/evaluations/{}/{}/{}/figures",
            e.generation, e.slot, e.repetition
        ),
    }
}

fn parents(i: &StoredIndividual) -> Vec<u64> {
    i.parent_a.into_iter().chain(i.parent_b).collect()
}

pub fn individual_of(store: &Store, id: i64, hash: u64) -> Result<IndividualDetail, ApiError> {
    require_campaign(store, id)?;
    let ind = store.individual(id, hash)?.ok_or_else(|| {
        ApiError::not_found(format!("campaign {id} has no individual {}", hex(hash)))
    })?;
    let expr = Expr::parse(&ind.lisp)
        .map_err(|e| ApiError::Internal(format!("a stored law does not parse: {e}")))?;
    let evals = store.evaluations_of(id, hash)?;
    // Genealogy: breadth first over the parents, each ancestor once; one read of the
    // campaign's individuals and evaluations instead of a query per ancestor.
    let all_inds: HashMap<u64, StoredIndividual> = store
        .individuals(id)?
        .into_iter()
        .map(|i| (i.hash, i))
        .collect();
    let all_evals = store.evaluations(id)?;
    let mut evals_of: HashMap<u64, Vec<&EvaluationRow>> = HashMap::new();
    for e in &all_evals {
        evals_of.entry(e.individual).or_default().push(e);
    }
    let mut ancestry = Vec::new();
    let mut seen = HashSet::from([hash]);
    let mut queue = VecDeque::from([ind.clone()]);
    let mut truncated = false;
    while let Some(a) = queue.pop_front() {
        if ancestry.len() >= MAX_ANCESTRY {
            truncated = true;
            break;
        }
        let ev = evals_of.get(&a.hash).cloned().unwrap_or_default();
        for p in parents(&a) {
            if seen.insert(p)
                && let Some(pi) = all_inds.get(&p)
            {
                queue.push_back(pi.clone());
            }
        }
        ancestry.push(Ancestor {
            individual: hex(a.hash),
            parents: parents(&a).into_iter().map(hex).collect(),
            operation: a.operation.clone(),
            first_generation: a.first_generation,
            j: mean_good(&ev, |e| e.j),
        });
    }
    Ok(IndividualDetail {
        individual: hex(hash),
        lisp: ind.lisp.clone(),
        infix: expr.to_infix(),
        tree: expr_tree(&expr),
        size: ind.size,
        depth: ind.depth,
        operation: ind.operation.clone(),
        first_generation: ind.first_generation,
        parents: parents(&ind).into_iter().map(hex).collect(),
        evaluations: evals.iter().map(|e| evaluation_dto(id, e)).collect(),
        ancestry,
        ancestry_truncated: truncated,
    })
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/individuals/{hash}",
    params(("id" = i64, Path), ("hash" = String, Path, description = "16 hex digits")),
    responses((status = 200, body = IndividualDetail), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn individual(
    State(app): State<Arc<App>>,
    ApiPath((id, hash)): ApiPath<(i64, String)>,
) -> Result<Json<IndividualDetail>, ApiError> {
    let hash = parse_hash(&hash)?;
    app.store(move |s| individual_of(s, id, hash).map(Json))
        .await
}

pub fn best_of(store: &Store, id: i64) -> Result<Best, ApiError> {
    require_campaign(store, id)?;
    let gens = store.generations(id)?;
    let last = gens
        .iter()
        .rev()
        .find(|g| g.complete && g.best.is_some())
        .ok_or_else(|| {
            ApiError::not_found(format!("campaign {id} has no complete generation yet"))
        })?;
    let s = crate::campaign::summary(store, id, std::time::Duration::ZERO)?;
    Ok(Best {
        individual: last.best.map(hex).unwrap_or_default(),
        lisp: s.best.lisp,
        infix: s.best.infix,
        j: finite(s.best.j),
        j_mean: finite(s.best.j_mean),
        j_rms: finite(s.best.j_rms),
        j_se: finite(s.best.j_se),
        evaluations: s.best.evaluations,
        generation: last.generation,
    })
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/best", params(("id" = i64, Path)),
    responses((status = 200, body = Best), (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn best(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Best>, ApiError> {
    app.store(move |s| best_of(s, id).map(Json)).await
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/map", params(("id" = i64, Path)),
    responses((status = 200, description = "the stored open-loop map: {points: [{f, dc, seed, j, j_k, j_w, k, w, c_mu}], best}"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn campaign_map(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
) -> Result<Json<Value>, ApiError> {
    app.store(move |s| {
        let row = require_campaign(s, id)?;
        let cfg = stored_config(&row)?;
        let points = s.open_loop_map(id)?;
        let best = cfg.goal.goal().and_then(|goal| {
            points
                .iter()
                .filter(|p| p.j.is_finite())
                .min_by(|a, b| goal.cost(a.j).total_cmp(&goal.cost(b.j)))
                .copied()
        });
        Ok(Json(json!({ "points": points, "best": best })))
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_keep_the_extremes() {
        let js: Vec<f64> = (0..1000).map(|i| ((i * 7919) % 1000) as f64).collect();
        let mut idx: Vec<usize> = (0..1000).collect();
        let keep = min_max_buckets(&mut idx, &js, 50);
        assert!(keep.len() <= 50 && keep.len() >= 48, "{}", keep.len());
        let kept: Vec<f64> = keep.iter().map(|&i| js[i]).collect();
        assert!(kept.contains(&0.0) && kept.contains(&999.0));
        let mut idx: Vec<usize> = (0..10).collect();
        assert_eq!(min_max_buckets(&mut idx, &js, 50).len(), 10);
    }
}
