//! GP config validation: each bad config names the expected field path, and every violation is
//! reported at once.

use mlc::gp::config::GpConfig;
use mlc::gp::{Engine, Violations};
use serde_json::json;

fn with(patch: serde_json::Value) -> GpConfig {
    let mut base = serde_json::to_value(GpConfig::default()).unwrap();
    for (k, v) in patch.as_object().unwrap() {
        base[k] = v.clone();
    }
    serde_json::from_value(base).unwrap()
}

fn errors(c: &GpConfig) -> Violations {
    c.validate().expect_err("config should be invalid")
}

#[test]
fn each_bad_config_names_its_field() {
    let table: Vec<(serde_json::Value, &str)> = vec![
        (json!({"generations": 0}), "gp.generations"),
        (json!({"generations": 10001}), "gp.generations"),
        (json!({"population": []}), "gp.population"),
        (json!({"population": [1000, 0]}), "gp.population[1]"),
        (
            json!({"population": [1_000_000_000usize]}),
            "gp.population[0]",
        ),
        (
            json!({"population": {"first": 100001, "rest": 100}}),
            "gp.population.first",
        ),
        (
            json!({"population": {"first": 1000, "rest": 0}}),
            "gp.population.rest",
        ),
        (json!({"tournament_size": 0}), "gp.tournament_size"),
        (json!({"tournament_size": 101}), "gp.tournament_size"),
        (json!({"elitism": 100}), "gp.elitism"),
        (
            json!({"probabilities": {"replication": 0.2, "crossover": 0.65, "mutation": 0.25}}),
            "gp.probabilities",
        ),
        (
            json!({"probabilities": {"replication": -0.1, "crossover": 0.85, "mutation": 0.25}}),
            "gp.probabilities.replication",
        ),
        (
            json!({"probabilities": {"replication": 0.1, "crossover": 1.5, "mutation": 0.25}}),
            "gp.probabilities.crossover",
        ),
        (json!({"depth": {"min": 6, "max": 4}}), "gp.depth"),
        (json!({"depth": {"min": 0, "max": 4}}), "gp.depth.min"),
        (json!({"depth": {"min": 3, "max": 21}}), "gp.depth.max"),
        (json!({"max_size": 2}), "gp.max_size"),
        (json!({"max_size": 10001}), "gp.max_size"),
        (json!({"operators": "fancy"}), "gp.operators"),
        (
            json!({"constants": {"min": 1.0, "max": -1.0, "precision": 0.01}}),
            "gp.constants",
        ),
        (
            json!({"constants": {"min": -1.0, "max": 1.0, "precision": 0.0}}),
            "gp.constants.precision",
        ),
        (
            json!({"constants": {"min": 0.001, "max": 0.002, "precision": 0.01}}),
            "gp.constants",
        ),
        (
            json!({"constants": {"min": -1e7, "max": 1.0, "precision": 0.01}}),
            "gp.constants.min",
        ),
        (
            json!({"constants": {"min": -1e6, "max": 1e6, "precision": 1e-12}}),
            "gp.constants.precision",
        ),
        (json!({"input_probability": 1.5}), "gp.input_probability"),
        (
            json!({"terminal_pick_probability": 2.0}),
            "gp.terminal_pick_probability",
        ),
        (json!({"mutation_depth": 0}), "gp.mutation_depth"),
        (json!({"leaf_probability": -0.5}), "gp.leaf_probability"),
        (
            json!({"mutation_weights": {"subtree": 0, "constant": 0, "hoist": 0, "shrink": 0}}),
            "gp.mutation_weights",
        ),
        (
            json!({"mutation_weights": {"subtree": -1, "constant": 1, "hoist": 1, "shrink": 1}}),
            "gp.mutation_weights.subtree",
        ),
        (json!({"retries": 0}), "gp.retries"),
        (
            json!({"reevaluation": {"best": 101, "times": 5}}),
            "gp.reevaluation.best",
        ),
        (
            json!({"reevaluation": {"best": 5, "times": 101}}),
            "gp.reevaluation.times",
        ),
        (json!({"outputs": 0}), "gp.outputs"),
        (json!({"outputs": 65}), "gp.outputs"),
        (json!({"inputs": {"sensors": 0}}), "gp.inputs"),
        (json!({"inputs": {"sensors": 1001}}), "gp.inputs"),
    ];
    for (patch, field) in table {
        let c = with(patch.clone());
        let e = errors(&c);
        assert_eq!(e.fields(), vec![field], "{patch}: {e}");
        // The message says what is allowed.
        let msg = &e.0[0].message;
        assert!(
            msg.contains("must") || msg.contains("expected") || msg.contains("unknown"),
            "{patch}: {msg}"
        );
        assert!(Engine::new(c).is_err());
    }
}

#[test]
fn every_violation_is_reported_at_once() {
    let c = with(json!({
        "generations": 0,
        "tournament_size": 0,
        "probabilities": {"replication": 0.5, "crossover": 0.5, "mutation": 0.5},
        "depth": {"min": 9, "max": 4},
        "operators": "nope",
    }));
    let e = errors(&c);
    assert_eq!(
        e.fields(),
        vec![
            "gp.generations",
            "gp.tournament_size",
            "gp.probabilities",
            "gp.depth",
            "gp.operators"
        ]
    );
    let text = e.to_string();
    assert!(
        text.contains("gp.depth: min (9) must not exceed max (4)"),
        "{text}"
    );
    assert!(text.contains("must sum to 1"), "{text}");
}

#[test]
fn bounds_follow_the_smallest_population() {
    // The tournament must fit the smallest generation, wherever it is in the list.
    let c = with(json!({"population": [1000, 100, 5], "tournament_size": 7}));
    let e = errors(&c);
    assert_eq!(e.fields(), vec!["gp.tournament_size"]);
    assert!(e.0[0].message.contains("(5)"), "{}", e.0[0].message);
    // Entries after the last generation do not count.
    let c = with(json!({"generations": 2, "population": [1000, 100, 5]}));
    c.validate().unwrap();
}

#[test]
fn unknown_fields_are_rejected() {
    let mut v = serde_json::to_value(GpConfig::default()).unwrap();
    v["tournament"] = json!(7);
    let e = serde_json::from_value::<GpConfig>(v).unwrap_err();
    assert!(e.to_string().contains("tournament"), "{e}");
    let mut v = serde_json::to_value(GpConfig::default()).unwrap();
    v["depth"]["maximum"] = json!(7);
    assert!(serde_json::from_value::<GpConfig>(v).is_err());
}

#[test]
fn partial_configs_take_the_paper_defaults() {
    let c: GpConfig = serde_json::from_value(json!({"seed": 3, "depth": {"max": 8}})).unwrap();
    assert_eq!(c.seed, 3);
    assert_eq!((c.depth.min, c.depth.max), (3, 8));
    assert_eq!(c.tournament_size, 7);
    c.validate().unwrap();
}
