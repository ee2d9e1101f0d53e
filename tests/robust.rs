//! `campaign::robust`: a law or a forcing in a training and a test condition, each with the same
//! number of evaluations, normalised by a pooled unforced reference per condition.

use mlc::campaign::robust::{RobustRequest, Subject, campaign_robustness, robustness};
use mlc::campaign::{self, CampaignConfig, RunOptions, config::FlowCondition, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::Store;

fn two_flows() -> CampaignConfig {
    let mut c = CampaignConfig {
        t: Some(2.0),
        ..CampaignConfig::default()
    };
    c.mixing_layer.flow = vec![FlowCondition::Ls, FlowCondition::Hs];
    c
}

fn mean_rms(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n).sqrt(),
    )
}

#[test]
fn statistics_are_those_of_the_listed_evaluations_and_reproducible() {
    let req = RobustRequest {
        config: two_flows(),
        subject: Subject::Forcing { f: 19.0, dc: 0.5 },
        evaluations: 4,
        seed: 5,
    };
    let r = robustness(&req).unwrap();
    assert_eq!(r.conditions.len(), 2);
    for c in &r.conditions {
        assert_eq!((c.evaluations, c.j.len(), c.bad), (4, 4, 0));
        let (m, s) = mean_rms(&c.j);
        assert!((c.j_mean - m).abs() < 1e-12 && (c.j_rms - s).abs() < 1e-12);
        assert_eq!(c.reference.runs, 4);
        assert!(c.reference_rel_se > 0.0 && c.reference_rel_se < 0.1);
        // Forcing at the low-speed optimum widens the layer in both conditions.
        assert!(c.j_mean > 1.1, "{:?}: {}", c.flow, c.j_mean);
    }
    let avg = (r.conditions[0].j_mean + r.conditions[1].j_mean) / 2.0;
    assert_eq!(r.mean_j, avg);
    // The same request gives the same report, to the bit.
    assert_eq!(robustness(&req).unwrap(), r);
}

/// b = 0 is the unforced flow: its J scatters about 1 by the noise of single runs and of the
/// pooled reference.
#[test]
fn the_zero_law_is_unforced() {
    let r = robustness(&RobustRequest {
        config: two_flows(),
        subject: Subject::Law {
            lisp: "(* 0.0 S0)".into(),
        },
        evaluations: 6,
        seed: 2,
    })
    .unwrap();
    for c in &r.conditions {
        assert!((c.j_mean - 1.0).abs() < 0.06, "{:?}: {}", c.flow, c.j_mean);
    }
    // Bad input is named.
    let e = robustness(&RobustRequest {
        config: two_flows(),
        subject: Subject::Law {
            lisp: "(+ S0".into(),
        },
        evaluations: 2,
        seed: 2,
    })
    .unwrap_err();
    assert!(e.to_string().contains("column"), "{e}");
    let e = robustness(&RobustRequest {
        config: two_flows(),
        subject: Subject::Forcing { f: 19.0, dc: 0.5 },
        evaluations: 0,
        seed: 2,
    })
    .unwrap_err();
    assert!(e.to_string().contains("evaluations"), "{e}");
}

#[test]
fn a_campaign_is_tested_in_another_flow() {
    let mut cfg = presets::get("maxw-ls-200-small").unwrap();
    cfg.t = Some(1.0);
    cfg.gp.generations = 2;
    cfg.gp.population = PopulationSizes::FirstRest(FirstRest { first: 10, rest: 8 });
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    let r = campaign_robustness(&store, id, &[FlowCondition::Hs], 3, 1).unwrap();
    let flows: Vec<_> = r.best_law.conditions.iter().map(|c| c.flow).collect();
    assert_eq!(flows, vec![FlowCondition::Ls, FlowCondition::Hs]);
    let ol = r.open_loop.unwrap();
    assert_eq!(ol.conditions.len(), 2);
    assert!(matches!(ol.subject, Subject::Forcing { .. }));
    let s = campaign::summary(&store, id, std::time::Duration::ZERO).unwrap();
    assert_eq!(
        r.best_law.subject,
        Subject::Law {
            lisp: s.best.lisp.clone()
        }
    );
}
