//! The paper's experiments as named campaign configs (Parezanovic et al., J. Fluid Mech., §4-5),
//! plus small configs for tests and demos. Each preset is a [`CampaignConfig`] built from the one
//! `Default` (the standard experiment) with only the differences written here; it must never
//! duplicate a default.

use crate::gp::config::{FirstRest, PopulationSizes, Probabilities};

use super::config::{
    CampaignConfig, FlowCondition, MapGrid, Objective, OpenLoopSource, PiGain, PlantKind,
};

/// A named config with a one-line description.
#[derive(Clone, Debug)]
pub struct Preset {
    pub name: &'static str,
    pub description: &'static str,
    pub config: CampaignConfig,
}

fn mixing(name: &str, goal: Objective, flow: FlowCondition, station_mm: f64) -> CampaignConfig {
    let mut c = CampaignConfig {
        name: name.into(),
        goal,
        ..CampaignConfig::default()
    };
    c.mixing_layer.flow = vec![flow];
    c.mixing_layer.station_mm = station_mm;
    c
}

fn throughout(n: usize) -> PopulationSizes {
    PopulationSizes::List(vec![n])
}

/// Every preset, in the order `mlc presets` lists them.
pub fn all() -> Vec<Preset> {
    use FlowCondition::{Hs, Ls};
    use Objective::{MaxK, MaxW, MinK};
    let mut v = vec![
        Preset {
            name: "maxw-ls-200",
            description: "MaxW, low speed, x = 200 mm: the standard experiment (1000 + 24 x 100)",
            config: mixing("maxw-ls-200", MaxW, Ls, 200.0),
        },
        Preset {
            name: "maxk-ls-200",
            description: "MaxK, low speed, x = 200 mm",
            config: mixing("maxk-ls-200", MaxK, Ls, 200.0),
        },
        Preset {
            name: "maxw-ls-500",
            description: "MaxW, low speed, x = 500 mm",
            config: mixing("maxw-ls-500", MaxW, Ls, 500.0),
        },
        Preset {
            name: "maxk-ls-500",
            description: "MaxK, low speed, x = 500 mm",
            config: mixing("maxk-ls-500", MaxK, Ls, 500.0),
        },
        Preset {
            name: "mink-ls-200",
            description: "MinK, low speed, x = 200 mm",
            config: mixing("mink-ls-200", MinK, Ls, 200.0),
        },
        Preset {
            name: "maxw-hs-200",
            description: "MaxW, high speed, x = 200 mm",
            config: mixing("maxw-hs-200", MaxW, Hs, 200.0),
        },
    ];

    let mut hg = mixing("maxk-ls-200-highgain-25mbar", MaxK, Ls, 200.0);
    hg.mixing_layer.plenum_mbar = 25.0;
    hg.mixing_layer.pi = PiGain::HighGain;
    hg.gp.generations = 50;
    hg.gp.population = throughout(500);
    v.push(Preset {
        name: "maxk-ls-200-highgain-25mbar",
        description: "MaxK, low speed, x = 200 mm, high-gain PI at 25 mbar, 50 generations of 500",
        config: hg,
    });

    // GP-parameter study: the standard MaxK experiment with one GP setting changed.
    let mut p100 = mixing("gp-study-pop100", MaxK, Ls, 200.0);
    p100.gp.population = throughout(100);
    v.push(Preset {
        name: "gp-study-pop100",
        description: "GP study: MaxK LS 200 mm, 100 individuals in every generation",
        config: p100,
    });
    let mut p500 = mixing("gp-study-pop500", MaxK, Ls, 200.0);
    p500.gp.population = throughout(500);
    v.push(Preset {
        name: "gp-study-pop500",
        description: "GP study: MaxK LS 200 mm, 500 individuals in every generation",
        config: p500,
    });
    let mut p50 = mixing("gp-study-pop50-mutation", MaxK, Ls, 200.0);
    p50.gp.population = throughout(50);
    p50.gp.probabilities = Probabilities {
        replication: 0.0,
        crossover: 0.35,
        mutation: 0.65,
    };
    p50.gp.elitism = 5;
    v.push(Preset {
        name: "gp-study-pop50-mutation",
        description: "GP study: MaxK LS 200 mm, 50 per generation, mutation 0.65, crossover 0.35, \
                      replication 0, elitism 5",
        config: p50,
    });

    v.push(Preset {
        name: "gmfm",
        description: "Mean-field model (verification): 10 generations of 200 then 50, feedback \
                      of a1..a4 only",
        config: gmfm_small(),
    });
    let mut harmonic = gmfm_small();
    harmonic.name = "gmfm-harmonic".into();
    // The fast oscillator turns at 10 rad/s: sin(2 pi f t) with f = 10 / (2 pi) lets GP build
    // the periodic forcing that starves the slow mode (docs/plant.md §4.1: b = 0.2 cos 10t gives 0.0041).
    harmonic.inputs.harmonics_hz = vec![10.0 / (2.0 * std::f64::consts::PI)];
    v.push(Preset {
        name: "gmfm-harmonic",
        description: "Mean-field model with a harmonic input at the fast frequency besides a1..a4",
        config: harmonic,
    });
    v.push(Preset {
        name: "maxw-ls-200-small",
        description: "MaxW, low speed, x = 200 mm, a 3-generation demo (60 + 2 x 30), T = 2 s, \
                      a coarse open-loop map",
        config: mixing_small(),
    });
    v
}

/// Look a preset up by name.
pub fn get(name: &str) -> Option<CampaignConfig> {
    all().into_iter().find(|p| p.name == name).map(|p| p.config)
}

/// Names of every preset.
pub fn names() -> Vec<&'static str> {
    all().into_iter().map(|p| p.name).collect()
}

/// A small mean-field campaign: cheap (an evaluation is 5000 RK4 steps). With feedback of the
/// states only, GP must find a nonlinear law that excites the fast mode (b = K a4 cannot: a3 = a4
/// = 0 is invariant), which is the point of this verification problem.
fn gmfm_small() -> CampaignConfig {
    let mut c = CampaignConfig {
        name: "gmfm".into(),
        plant: PlantKind::Gmfm,
        goal: Objective::PlantCost,
        ..CampaignConfig::default()
    };
    // The model's states a1..a4 as they are (xMLC's GMFM), not fluctuations about a mean.
    c.inputs.raw_sensors = true;
    c.references.open_loop = OpenLoopSource::None;
    c.gp.generations = 10;
    c.gp.population = PopulationSizes::FirstRest(FirstRest {
        first: 200,
        rest: 50,
    });
    c.gp.depth.max = 6;
    c
}

/// A mixing-layer campaign small enough for a demo or a test.
fn mixing_small() -> CampaignConfig {
    let mut c = mixing(
        "maxw-ls-200-small",
        Objective::MaxW,
        FlowCondition::Ls,
        200.0,
    );
    c.t = Some(2.0);
    c.settle = Some(2.0);
    c.gp.generations = 3;
    c.gp.population = PopulationSizes::FirstRest(FirstRest {
        first: 60,
        rest: 30,
    });
    c.gp.reevaluation.best = 2;
    c.gp.reevaluation.times = 2;
    c.references.open_loop = OpenLoopSource::Map(MapGrid {
        frequencies: 8,
        duty_cycles: vec![0.5],
        ..MapGrid::default()
    });
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_valid_and_named_after_itself() {
        let all = all();
        for p in &all {
            if let Err(e) = p.config.validate() {
                panic!("preset {} is invalid: {e}", p.name);
            }
            assert_eq!(p.config.name, p.name);
            assert_eq!(get(p.name).as_ref(), Some(&p.config));
        }
        let mut names = names();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "duplicate preset names");
        assert!(get("no-such-preset").is_none());
    }

    #[test]
    fn presets_encode_the_paper() {
        let std = get("maxw-ls-200").unwrap();
        assert_eq!(std.gp.generations, 25);
        assert_eq!(std.gp.population_size(1), 1000);
        assert_eq!(std.gp.population_size(2), 100);
        assert_eq!(std.t_eval(), 10.0);
        let hg = get("maxk-ls-200-highgain-25mbar").unwrap();
        assert_eq!(hg.gp.generations, 50);
        assert_eq!(hg.gp.population_size(1), 500);
        assert_eq!(hg.gp.population_size(50), 500);
        assert_eq!(hg.mixing_layer.plenum_mbar, 25.0);
        assert_eq!(hg.mixing_layer.pi, PiGain::HighGain);
        let s = get("gp-study-pop50-mutation").unwrap();
        assert_eq!(s.gp.population_size(1), 50);
        assert_eq!(s.gp.elitism, 5);
        assert_eq!(s.gp.probabilities.mutation, 0.65);
        assert_eq!(
            get("maxw-hs-200").unwrap().mixing_layer.flow,
            vec![FlowCondition::Hs]
        );
        assert_eq!(get("maxk-ls-500").unwrap().mixing_layer.station_mm, 500.0);
    }

    #[test]
    fn presets_round_trip_through_json() {
        for p in all() {
            let text = serde_json::to_string(&p.config).unwrap();
            let back = CampaignConfig::from_json(&text).unwrap();
            assert_eq!(back, p.config, "{}", p.name);
        }
    }
}
