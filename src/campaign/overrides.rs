//! A campaign config given as a preset plus overrides, the form the server's create request and
//! `mlc run --set` share: `{"preset": "maxw-ls-200", "set": {"gp.generations": 3,
//! "gp.population.first": 50}}`. Each override is a dotted path into the preset's JSON, merged
//! field by field; the result is deserialised with the path of any type error or unknown field
//! and validated as a whole. A full config object is accepted as well. Errors name the field
//! path at fault; nothing here runs or stores a campaign.

use serde_json::{Map, Value};
use thiserror::Error;

use super::config::{CampaignConfig, Violations};
use super::presets;

/// Why a config request was rejected; every variant names the field at fault where one is.
#[derive(Debug, Error)]
pub enum ConfigRequestError {
    #[error("unknown preset {name:?}; known: {known}")]
    UnknownPreset { name: String, known: String },
    /// A path (an override's, or a key of the config) that the config does not have.
    #[error("{path}: no such field")]
    UnknownField { path: String },
    /// A value of the wrong type (or a request of the wrong shape) at `path`.
    #[error("{path}: {message}")]
    Type { path: String, message: String },
    /// Well-formed, but out of range or inconsistent (every violation, with its path).
    #[error(transparent)]
    Invalid(Violations),
}

impl ConfigRequestError {
    /// The field path at fault (the first violation's for `Invalid`), if the error has one.
    pub fn field(&self) -> Option<&str> {
        match self {
            ConfigRequestError::UnknownPreset { .. } => Some("preset"),
            ConfigRequestError::UnknownField { path } | ConfigRequestError::Type { path, .. } => {
                (!path.is_empty()).then_some(path.as_str())
            }
            ConfigRequestError::Invalid(v) => v.0.first().map(|v| v.field.as_str()),
        }
    }
}

fn type_error(path: impl Into<String>, message: impl Into<String>) -> ConfigRequestError {
    ConfigRequestError::Type {
        path: path.into(),
        message: message.into(),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "a list",
        Value::Object(_) => "an object",
    }
}

impl CampaignConfig {
    /// A config from a request: either a full config object (missing fields take the
    /// defaults), or `{"preset": NAME, "set": {PATH: VALUE, ...}}` (both keys optional: no
    /// preset means the default config, the paper's standard experiment).
    pub fn from_preset_request(json: &Value) -> Result<CampaignConfig, ConfigRequestError> {
        let Value::Object(obj) = json else {
            return Err(type_error(
                "",
                format!(
                    "expected a config object or {{\"preset\": ..., \"set\": {{...}}}}, got {}",
                    kind(json)
                ),
            ));
        };
        if !obj.contains_key("preset") && !obj.contains_key("set") {
            return config_from_value(json.clone());
        }
        if let Some(k) = obj.keys().find(|k| *k != "preset" && *k != "set") {
            return Err(type_error(
                k.as_str(),
                "a preset request takes only \"preset\" and \"set\"",
            ));
        }
        let base = match obj.get("preset") {
            None | Some(Value::Null) => CampaignConfig::default(),
            Some(Value::String(name)) => preset(name)?,
            Some(v) => {
                return Err(type_error(
                    "preset",
                    format!("expected a preset name, got {}", kind(v)),
                ));
            }
        };
        let set: Vec<(String, Value)> = match obj.get("set") {
            None | Some(Value::Null) => Vec::new(),
            Some(Value::Object(m)) => m.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
            Some(v) => {
                return Err(type_error(
                    "set",
                    format!("expected an object of \"path\": value, got {}", kind(v)),
                ));
            }
        };
        base.with_overrides(&set)
    }

    /// This config with `set` applied (dotted paths, in order), then validated as a whole.
    pub fn with_overrides(
        &self,
        set: &[(String, Value)],
    ) -> Result<CampaignConfig, ConfigRequestError> {
        let mut v = serde_json::to_value(self).map_err(|e| type_error("", e.to_string()))?;
        for (path, value) in set {
            apply(&mut v, path, value.clone())?;
        }
        config_from_value(v)
    }
}

fn preset(name: &str) -> Result<CampaignConfig, ConfigRequestError> {
    presets::get(name).ok_or_else(|| ConfigRequestError::UnknownPreset {
        name: name.to_string(),
        known: presets::names().join(", "),
    })
}

/// Deserialise (naming the path of a type error or unknown field), then validate.
fn config_from_value(v: Value) -> Result<CampaignConfig, ConfigRequestError> {
    let cfg: CampaignConfig = serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let path = if path == "." { String::new() } else { path };
        let message = e.inner().to_string();
        if message.starts_with("unknown field") {
            ConfigRequestError::UnknownField { path }
        } else {
            ConfigRequestError::Type { path, message }
        }
    })?;
    cfg.validate().map_err(ConfigRequestError::Invalid)?;
    Ok(cfg)
}

/// Set `path` (dotted; a segment may index a list) in `root` to `value`. A missing object key
/// is created (the schema's check is the deserialisation that follows). Where both the old and the new value are objects and the new one's keys all exist in
/// the old, they merge key by key (an edit of part of it); otherwise the new value replaces the
/// old one (for instance another variant of an enum).
fn apply(root: &mut Value, path: &str, value: Value) -> Result<(), ConfigRequestError> {
    if path.is_empty() || path.split('.').any(str::is_empty) {
        return Err(type_error(
            path,
            "an override path is dotted field names like gp.generations",
        ));
    }
    let mut at = root;
    let mut walked = String::new();
    for seg in path.split('.') {
        let here = if walked.is_empty() {
            seg.to_string()
        } else {
            format!("{walked}.{seg}")
        };
        at = match at {
            // A key the JSON lacks may be a section or field the config omits while it has its
            // default (`command`, `evaluator`, `retry`, ...): create it; deserialising names it
            // if the schema has no such field.
            Value::Object(m) => m
                .entry(seg.to_string())
                .or_insert_with(|| Value::Object(Map::new())),
            Value::Array(a) => {
                let len = a.len();
                seg.parse::<usize>()
                    .ok()
                    .and_then(|i| a.get_mut(i))
                    .ok_or_else(|| {
                        type_error(
                            here.clone(),
                            format!(
                                "{walked} is a list of {len}: index it with 0..{len}, or set \
                                 {walked} as a whole"
                            ),
                        )
                    })?
            }
            other => {
                return Err(type_error(
                    walked.clone(),
                    format!(
                        "is {} here, not an object: set {walked} as a whole",
                        kind(other)
                    ),
                ));
            }
        };
        walked = here;
    }
    merge(at, value);
    Ok(())
}

fn merge(old: &mut Value, new: Value) {
    match (old, new) {
        (Value::Object(o), Value::Object(n)) if n.keys().all(|k| o.contains_key(k)) => {
            for (k, v) in n {
                if let Some(slot) = o.get_mut(&k) {
                    merge(slot, v);
                }
            }
        }
        (old, new) => *old = new,
    }
}

/// One `--set PATH=VALUE` argument: VALUE is JSON if it parses as JSON, else a string (so
/// `--set name=trial` and `--set gp.generations=3` both work).
pub fn parse_set_argument(arg: &str) -> Result<(String, Value), ConfigRequestError> {
    let (path, value) = arg
        .split_once('=')
        .ok_or_else(|| type_error(arg, "expected PATH=VALUE, like gp.generations=3"))?;
    let path = path.trim();
    let value = serde_json::from_str(value).unwrap_or_else(|_| Value::String(value.to_string()));
    Ok((path.to_string(), value))
}

/// `{"preset": name, "set": {...}}` as a request value (what a script would post).
pub fn preset_request(name: &str, set: &[(String, Value)]) -> Value {
    let set: Map<String, Value> = set.iter().cloned().collect();
    serde_json::json!({ "preset": name, "set": set })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn req(v: Value) -> Result<CampaignConfig, ConfigRequestError> {
        CampaignConfig::from_preset_request(&v)
    }

    #[test]
    fn overrides_merge_into_the_preset_field_by_field() {
        let c = req(json!({"preset": "maxw-ls-200",
                           "set": {"gp.generations": 3, "gp.population.first": 50}}))
        .unwrap();
        let mut want = presets::get("maxw-ls-200").unwrap();
        want.gp.generations = 3;
        let crate::gp::config::PopulationSizes::FirstRest(fr) = &mut want.gp.population else {
            panic!("the preset's population is first/rest");
        };
        fr.first = 50;
        assert_eq!(c, want);
        // A partial object edits part of a struct, keeping the preset's other fields.
        let c = req(json!({"preset": "maxw-ls-200", "set": {"gp": {"generations": 4}}})).unwrap();
        assert_eq!(c.gp.generations, 4);
        assert_eq!(
            c.gp.population,
            presets::get("maxw-ls-200").unwrap().gp.population
        );
        // A list element by index; a whole value replaces an enum's other variant.
        let c = req(json!({"preset": "gmfm", "set": {"gp.population": [20, 10],
                                                       "gp.population.1": 12}}))
        .unwrap();
        assert_eq!(
            c.gp.population,
            crate::gp::config::PopulationSizes::List(vec![20, 12])
        );
        // No preset: the default config; no set: the preset as it is.
        assert_eq!(req(json!({"set": {}})).unwrap(), CampaignConfig::default());
        assert_eq!(
            req(json!({"preset": "gmfm"})).unwrap(),
            presets::get("gmfm").unwrap()
        );
        // A full config object is accepted as such.
        let full = serde_json::to_value(presets::get("gmfm").unwrap()).unwrap();
        assert_eq!(req(full).unwrap(), presets::get("gmfm").unwrap());
        assert_eq!(req(json!({})).unwrap(), CampaignConfig::default());
    }

    #[test]
    fn unknown_paths_and_presets_are_named() {
        let e = req(json!({"preset": "gmfm", "set": {"gp.generatoins": 3}})).unwrap_err();
        assert!(
            matches!(&e, ConfigRequestError::UnknownField { path } if path == "gp.generatoins")
        );
        assert_eq!(e.field(), Some("gp.generatoins"));
        let e = req(json!({"preset": "gmfm", "set": {"nope.x": 3}})).unwrap_err();
        assert!(matches!(&e, ConfigRequestError::UnknownField { path } if path == "nope"));
        // Walking into a number, or past the end of a list.
        let e = req(json!({"preset": "gmfm", "set": {"gp.generations.x": 3}})).unwrap_err();
        assert_eq!(e.field(), Some("gp.generations"), "{e}");
        let e = req(json!({"preset": "gmfm", "set": {"gp.population": [1], "gp.population.3": 2}}))
            .unwrap_err();
        assert_eq!(e.field(), Some("gp.population.3"), "{e}");
        let e = req(json!({"preset": "no-such"})).unwrap_err();
        assert!(
            matches!(&e, ConfigRequestError::UnknownPreset { name, known }
            if name == "no-such" && known.contains("gmfm"))
        );
        // An unknown key in a full config names its full path.
        let e = req(json!({"gp": {"tournament": 3}})).unwrap_err();
        assert!(
            matches!(&e, ConfigRequestError::UnknownField { path } if path == "gp.tournament"),
            "{e:?}"
        );
        // A merged object with a key the target lacks replaces it, and then fails by name.
        let e = req(json!({"preset": "gmfm", "set": {"gp": {"tournament": 3}}})).unwrap_err();
        assert_eq!(e.field(), Some("gp.tournament"), "{e:?}");
        // The request's own shape.
        assert_eq!(req(json!([1])).unwrap_err().field(), None);
        assert_eq!(
            req(json!({"preset": "gmfm", "other": 1}))
                .unwrap_err()
                .field(),
            Some("other")
        );
        assert_eq!(
            req(json!({"preset": 3})).unwrap_err().field(),
            Some("preset")
        );
        assert_eq!(
            req(json!({"preset": "gmfm", "set": [1]}))
                .unwrap_err()
                .field(),
            Some("set")
        );
    }

    #[test]
    fn a_set_may_create_a_section_the_preset_omits() {
        // The presets serialise without their default optional sections.
        let base = serde_json::to_value(presets::get("gmfm").unwrap()).unwrap();
        let omitted = ["command", "evaluator", "retry"];
        for k in omitted {
            assert!(base.get(k).is_none(), "{k} is serialised: pick another");
        }
        let c = req(json!({"preset": "gmfm", "set": {
            "plant": "command", "goal": "plant_cost", "t": 6.0,
            "references.open_loop": "none",
            "command.program": "/bin/true", "command.sensors": 4,
            "retry.max_attempts": 3, "evaluator.kind": "in_process"}}))
        .unwrap();
        assert_eq!(c.command.program, "/bin/true");
        assert_eq!(c.command.sensors, 4);
        assert_eq!(c.retry.max_attempts, 3);
        // A truly unknown field is still named, in a created section or a new one.
        let e = req(json!({"preset": "gmfm", "set": {"command.programm": "x"}})).unwrap_err();
        assert!(
            matches!(&e, ConfigRequestError::UnknownField { path } if path == "command.programm"),
            "{e:?}"
        );
        let e = req(json!({"preset": "gmfm", "set": {"commandx.program": "x"}})).unwrap_err();
        assert_eq!(e.field(), Some("commandx"), "{e:?}");
        let e = req(json!({"preset": "gmfm", "set": {"retry.max_attempts": 0}})).unwrap_err();
        assert_eq!(e.field(), Some("retry.max_attempts"), "{e:?}");
    }

    #[test]
    fn wrong_types_name_their_path() {
        let e = req(json!({"preset": "gmfm", "set": {"gp.generations": "many"}})).unwrap_err();
        let ConfigRequestError::Type { path, message } = &e else {
            panic!("not a type error: {e:?}");
        };
        assert_eq!(path, "gp.generations");
        assert!(message.contains("invalid type"), "{message}");
        let e = req(json!({"preset": "gmfm", "set": {"gp.generations": 2.5}})).unwrap_err();
        assert_eq!(e.field(), Some("gp.generations"));
        let e = req(json!({"gp": {"tournament_size": -1}})).unwrap_err();
        assert_eq!(e.field(), Some("gp.tournament_size"), "{e:?}");
        let e = req(json!({"preset": "gmfm", "set": {"goal": "fastest"}})).unwrap_err();
        assert_eq!(e.field(), Some("goal"), "{e:?}");
    }

    #[test]
    fn out_of_range_values_fail_validation_with_their_field() {
        let e = req(json!({"preset": "gmfm", "set": {"gp.population.first": 1_000_000_000u64}}))
            .unwrap_err();
        let ConfigRequestError::Invalid(v) = &e else {
            panic!("not a validation error: {e:?}");
        };
        assert!(
            v.fields().iter().any(|f| f.starts_with("gp.population")),
            "{v}"
        );
        let e = req(json!({"preset": "maxw-ls-200", "set": {"t": 1e6}})).unwrap_err();
        assert_eq!(e.field(), Some("t"), "{e}");
        let e = req(json!({"set": {"gp.generations": 0}})).unwrap_err();
        assert_eq!(e.field(), Some("gp.generations"), "{e}");
    }

    #[test]
    fn set_arguments_are_json_or_else_strings() {
        assert_eq!(
            parse_set_argument("gp.generations=3").unwrap(),
            ("gp.generations".into(), json!(3))
        );
        assert_eq!(
            parse_set_argument("name=trial run").unwrap(),
            ("name".into(), json!("trial run"))
        );
        assert_eq!(
            parse_set_argument("gp.population=[20,10]").unwrap(),
            ("gp.population".into(), json!([20, 10]))
        );
        assert_eq!(
            parse_set_argument("name=\"3\"").unwrap(),
            ("name".into(), json!("3"))
        );
        assert!(parse_set_argument("gp.generations").is_err());
        let set = vec![parse_set_argument("gp.generations=2").unwrap()];
        assert_eq!(req(preset_request("gmfm", &set)).unwrap().gp.generations, 2);
    }
}
