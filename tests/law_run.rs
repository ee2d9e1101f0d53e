//! `campaign::law_run`: one law on a campaign's plant, and the figures of stored evaluations and
//! references re-simulated from (law, config, seed). The re-runs must measure what the
//! campaign stored, bit for bit, and the figures must be the ones a researcher expects.

use mlc::analysis::FigureWindow;
use mlc::campaign::law_run::{
    LawRunRequest, ReferenceKind, evaluation_figures, reference_figures, run_law,
};
use mlc::campaign::{self, CampaignConfig, CampaignError, RunEnd, RunOptions, presets};
use mlc::gp::config::{FirstRest, PopulationSizes};
use mlc::store::Store;

/// A mixing-layer campaign of two tiny generations with a two-point open-loop map.
fn tiny_mixing_layer() -> CampaignConfig {
    let mut c = presets::get("maxw-ls-200-small").unwrap();
    c.t = Some(1.0);
    c.settle = Some(2.0);
    c.gp.generations = 2;
    c.gp.population = PopulationSizes::FirstRest(FirstRest { first: 12, rest: 8 });
    c.gp.reevaluation.best = 1;
    c.gp.reevaluation.times = 1;
    if let campaign::config::OpenLoopSource::Map(g) = &mut c.references.open_loop {
        g.frequencies = 2;
        g.f_min = 10.0;
        g.f_max = 40.0;
    }
    c
}

fn run_tiny() -> (Store, i64, CampaignConfig) {
    let cfg = tiny_mixing_layer();
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    let end = campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    assert!(matches!(end, RunEnd::Finished(_)), "{end:?}");
    (store, id, cfg)
}

#[test]
fn stored_evaluations_and_references_re_simulate_bit_for_bit() {
    let (store, id, cfg) = run_tiny();
    let evals = store.evaluations(id).unwrap();
    assert!(evals.len() >= 20, "{}", evals.len());
    // Every evaluation of the last generation, re-evaluations included.
    let g = 2;
    let mut checked = 0;
    for e in evals.iter().filter(|e| e.generation == g) {
        let f = evaluation_figures(
            &store,
            id,
            e.generation,
            e.slot,
            e.repetition,
            FigureWindow::default(),
        )
        .unwrap();
        assert!(
            f.identical,
            "generation {g} slot {} rep {}: stored {:?}, re-run {:?}",
            e.slot, e.repetition, f.stored, f.recomputed
        );
        assert_eq!(f.figures.profile.len(), 21);
        assert_eq!(f.figures.pseudo.n_probes, 21);
        // T = 1 s: the default window (the last second) is the whole scoring window.
        assert_eq!(f.figures.pseudo.n_samples, 1000);
        assert_eq!(f.figures.pseudo.u.len(), 21 * 1000);
        assert_eq!(f.figures.pseudo.actuation.len(), 1000);
        let plenum = f
            .figures
            .plenum
            .as_ref()
            .expect("the mixing layer has a plenum");
        assert_eq!((plenum.values.len(), plenum.unit.as_str()), (1000, "mbar"));
        // The duty cycle is the stored one (the same run).
        assert_eq!(f.figures.duty.to_bits(), e.duty.to_bits());
        checked += 1;
    }
    assert!(checked >= 8, "{checked}");

    for which in [ReferenceKind::Unforced, ReferenceKind::OpenLoop] {
        for g in 1..=2 {
            let r = reference_figures(&store, id, g, which, FigureWindow::default()).unwrap();
            assert!(r.identical, "{which:?} of generation {g}: {} {}", r.k, r.w);
            let u = &r.figures.pseudo.u;
            let (lo, hi) = u
                .iter()
                .fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)));
            assert!(
                hi - lo > 0.05,
                "{which:?}: a flat pseudo-visualisation {lo}..{hi}"
            );
        }
    }
    // The open-loop reference forces at its map point; the unforced flow does not.
    let ol = reference_figures(
        &store,
        id,
        1,
        ReferenceKind::OpenLoop,
        FigureWindow::default(),
    )
    .unwrap();
    let (f, dc) = ol.forcing.unwrap();
    assert!(
        (ol.figures.duty - dc).abs() < 0.02,
        "{} vs {dc}",
        ol.figures.duty
    );
    let d = ol.figures.spectrum.dominant_hz.unwrap();
    assert!((d - f).abs() < 1.5, "dominant {d} Hz, forcing {f} Hz");
    let un = reference_figures(
        &store,
        id,
        1,
        ReferenceKind::Unforced,
        FigureWindow::default(),
    )
    .unwrap();
    assert_eq!(un.figures.duty, 0.0);
    assert!(
        un.figures.c_mu.is_none_or(|c| c == 0.0),
        "{:?}",
        un.figures.c_mu
    );

    // A law run by hand on the campaign's config with an evaluation's seed measures its K and W
    // (J differs: `run_law` normalises by an unforced run of the same seed).
    let e = evals.iter().find(|e| e.generation == 2 && !e.bad).unwrap();
    let lisp = store.individual(id, e.individual).unwrap().unwrap().lisp;
    let report = run_law(&LawRunRequest {
        config: cfg.clone(),
        lisp: lisp.clone(),
        seed: e.seed,
        interpreter: false,
        figures: None,
    })
    .unwrap();
    let c = &report.conditions[0];
    assert_eq!(
        (c.k.to_bits(), c.w.to_bits()),
        (e.k.to_bits(), e.w.to_bits())
    );
    // The interpreter measures the same.
    let interp = run_law(&LawRunRequest {
        config: cfg,
        lisp,
        seed: e.seed,
        interpreter: true,
        figures: None,
    })
    .unwrap();
    assert_eq!(interp.conditions[0].k.to_bits(), c.k.to_bits());

    // Unknown rows are named.
    match evaluation_figures(&store, id, 9, 0, 0, FigureWindow::default()) {
        Err(CampaignError::NotFound(m)) => assert!(m.contains("generation 9"), "{m}"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        evaluation_figures(&store, id + 1, 1, 0, 0, FigureWindow::default()),
        Err(CampaignError::NoCampaign(_))
    ));
}

/// A harmonic input drives a 20 Hz square wave: the figures name its frequency and duty
/// cycle, and a law that does not parse is a parse error with its column.
#[test]
fn a_law_run_reports_its_figures_and_parse_errors() {
    let mut cfg = CampaignConfig {
        t: Some(2.0),
        settle: Some(2.0),
        ..CampaignConfig::default()
    };
    cfg.inputs.harmonics_hz = vec![20.0];
    let report = run_law(&LawRunRequest {
        config: cfg.clone(),
        lisp: "(+ H0 (* 0.0 S0))".into(),
        seed: 3,
        interpreter: false,
        figures: Some(FigureWindow::default()),
    })
    .unwrap();
    let f = report.figures.as_ref().unwrap();
    let d = f.spectrum.dominant_hz.unwrap();
    assert!((d - 20.0).abs() < 0.5, "{d}");
    assert!((f.duty - 0.5).abs() < 0.01, "{}", f.duty);
    assert!(f.c_mu.is_some_and(|c| c > 0.0));
    assert!(report.j.is_finite() && !report.bad);
    assert_eq!(report.conditions.len(), 1);
    assert!(report.infix.contains("H0"), "{}", report.infix);
    let json = serde_json::to_value(&report).unwrap();
    assert!(json["figures"]["pseudo"]["u"].is_array());

    let err = run_law(&LawRunRequest {
        config: cfg,
        lisp: "(+ S0 (sin))".into(),
        seed: 1,
        interpreter: false,
        figures: None,
    })
    .unwrap_err();
    match err {
        CampaignError::Parse(p) => assert!(p.column > 0, "{p:?}"),
        other => panic!("{other:?}"),
    }
}

/// `analysis::plot` writes every figure as CSV and as a PNG a person can open.
#[test]
fn figures_are_written_as_csv_and_png() {
    let cfg = CampaignConfig {
        t: Some(1.0),
        settle: Some(2.0),
        ..CampaignConfig::default()
    };
    let report = run_law(&LawRunRequest {
        config: cfg,
        lisp: "(- S3 0.1)".into(),
        seed: 1,
        interpreter: false,
        figures: Some(FigureWindow::default()),
    })
    .unwrap();
    let dir = std::env::temp_dir().join(format!("mlc-figures-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let files =
        mlc::analysis::plot::write_figures(report.figures.as_ref().unwrap(), &dir, "test").unwrap();
    assert_eq!(files.len(), 8, "{files:?}");
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        if f.extension().is_some_and(|e| e == "png") {
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", f.display());
            assert!(
                bytes.len() > 5_000,
                "{}: {} bytes",
                f.display(),
                bytes.len()
            );
        }
    }
    let pseudo = std::fs::read_to_string(dir.join("pseudo.csv")).unwrap();
    // A header and one row per sample of the last second.
    assert_eq!(pseudo.lines().count(), 1 + 1000);
    assert_eq!(pseudo.lines().next().unwrap().split(',').count(), 2 + 21);
    let profile = std::fs::read_to_string(dir.join("profile.csv")).unwrap();
    assert_eq!(profile.lines().count(), 1 + 21);
    std::fs::remove_dir_all(&dir).unwrap();
}
