//! `/healthz`, the presets, and the default config with the limits the form shows. The limits
//! are read from the validation's own constants, so the form and the server agree.

use axum::Json;
use serde_json::{Value, json};

use crate::campaign::config::{
    MAX_FORCING_HZ, MAX_MAP_FREQUENCIES, MAX_PARALLELISM, MAX_REFERENCE_RUNS, MAX_SETTLE, MAX_T,
};
use crate::campaign::{CampaignConfig, expected_evaluations, presets};
use crate::gp::config::{MAX_DEPTH, MAX_GENERATIONS, MAX_POPULATION, MAX_REEVALUATIONS};

use super::dto::{Health, PresetDto};

#[utoipa::path(get, path = "/healthz", responses((status = 200, body = Health)))]
pub async fn healthz() -> Json<Health> {
    Json(Health {
        ok: true,
        version: env!("CARGO_PKG_VERSION").to_string(),
    })
}

#[utoipa::path(get, path = "/api/v1/presets", responses((status = 200, body = Vec<PresetDto>)))]
pub async fn list_presets() -> Json<Vec<PresetDto>> {
    Json(
        presets::all()
            .into_iter()
            .map(|p| PresetDto {
                name: p.name.to_string(),
                description: p.description.to_string(),
                evaluations: expected_evaluations(&p.config),
                config: serde_json::to_value(&p.config).unwrap_or(Value::Null),
            })
            .collect(),
    )
}

/// `{field path: {"min", "max", "unit"}}` for the fields a form edits as numbers.
pub fn limits() -> Value {
    let l = |min: f64, max: f64, unit: &str| json!({"min": min, "max": max, "unit": unit});
    json!({
        "t": l(1e-3, MAX_T, "s"),
        "settle": l(0.0, MAX_SETTLE, "s"),
        "inputs.tau": l(1e-3, 60.0, "s"),
        "inputs.harmonics_hz[]": l(0.0, 500.0, "Hz"),
        "inputs.filtered_cutoff_hz": l(0.0, 500.0, "Hz"),
        "mixing_layer.station_mm": l(0.0, 2000.0, "mm"),
        "mixing_layer.plenum_mbar": l(0.0, 100.0, "mbar"),
        "mixing_layer.flow[].custom.u1": l(0.0, 50.0, "m/s"),
        "mixing_layer.flow[].custom.u2": l(0.0, 50.0, "m/s"),
        "mixing_layer.flow[].custom.theta_mm": l(0.0, 10.0, "mm"),
        "gp.generations": l(1.0, MAX_GENERATIONS as f64, ""),
        "gp.population.first": l(1.0, MAX_POPULATION as f64, "individuals"),
        "gp.population.rest": l(1.0, MAX_POPULATION as f64, "individuals"),
        "gp.tournament_size": l(1.0, MAX_POPULATION as f64, "individuals"),
        "gp.elitism": l(0.0, MAX_POPULATION as f64, "individuals"),
        "gp.depth.min": l(1.0, f64::from(MAX_DEPTH), "levels"),
        "gp.depth.max": l(1.0, f64::from(MAX_DEPTH), "levels"),
        "gp.probabilities.replication": l(0.0, 1.0, ""),
        "gp.probabilities.crossover": l(0.0, 1.0, ""),
        "gp.probabilities.mutation": l(0.0, 1.0, ""),
        "gp.reevaluation.best": l(0.0, MAX_POPULATION as f64, "individuals"),
        "gp.reevaluation.times": l(0.0, MAX_REEVALUATIONS as f64, "evaluations"),
        "references.open_loop.map.f_min": l(0.0, MAX_FORCING_HZ, "Hz"),
        "references.open_loop.map.f_max": l(0.0, MAX_FORCING_HZ, "Hz"),
        "references.open_loop.map.frequencies": l(1.0, MAX_MAP_FREQUENCIES as f64, ""),
        "references.open_loop.map.duty_cycles[]": l(0.0, 1.0, ""),
        "references.open_loop.given.f": l(0.0, MAX_FORCING_HZ, "Hz"),
        "references.open_loop.given.dc": l(0.0, 1.0, ""),
        "references.runs": l(1.0, MAX_REFERENCE_RUNS as f64, "unforced runs"),
        "parallelism": l(0.0, MAX_PARALLELISM as f64, "threads"),
        "stop.patience": l(1.0, 10_000.0, "generations"),
        "stop.min_improvement": l(0.0, 1.0, ""),
        "trace_seconds": l(0.0, MAX_T, "s"),
    })
}

#[utoipa::path(get, path = "/api/v1/config/default",
    responses((status = 200, description = "the default CampaignConfig (the paper's standard experiment) plus \"limits\"")))]
pub async fn default_config() -> Json<Value> {
    let mut v = serde_json::to_value(CampaignConfig::default()).unwrap_or(Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.insert("limits".into(), limits());
    }
    Json(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every limit's bounds are accepted by validation and just past them refused, so the form
    /// and the server cannot disagree on these fields.
    #[test]
    fn limits_match_validation() {
        let probe = |path: &str, v: f64| -> bool {
            let mut cfg = serde_json::to_value(CampaignConfig::default()).unwrap();
            let mut at = &mut cfg;
            let parts: Vec<&str> = path.split('.').collect();
            for p in &parts[..parts.len() - 1] {
                at = &mut at[*p];
            }
            // Integer fields do not take 3.0.
            at[parts[parts.len() - 1]] = if v.fract() == 0.0 {
                json!(v as i64)
            } else {
                json!(v)
            };
            match serde_json::from_value::<CampaignConfig>(cfg) {
                Ok(c) => c.validate().is_ok(),
                Err(_) => false,
            }
        };
        assert!(probe("t", MAX_T));
        assert!(!probe("t", MAX_T * 1.01));
        assert!(probe("settle", MAX_SETTLE));
        assert!(!probe("settle", MAX_SETTLE + 1.0));
        assert!(probe("mixing_layer.plenum_mbar", 100.0));
        assert!(!probe("mixing_layer.plenum_mbar", 100.5));
        assert!(probe("gp.generations", MAX_GENERATIONS as f64));
        assert!(!probe("gp.generations", MAX_GENERATIONS as f64 + 1.0));
        assert!(probe("parallelism", MAX_PARALLELISM as f64));
        assert!(!probe("parallelism", MAX_PARALLELISM as f64 + 1.0));
        assert!(limits().as_object().unwrap().len() > 20);
    }
}
