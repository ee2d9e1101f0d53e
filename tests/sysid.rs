//! ERA and OKID against a model with a known answer, and the identification of the simulated
//! mixing layer (a small R, so it takes seconds) reported as it comes out.

use mlc::analysis::sysid::{self as id, EraOptions, OkidOptions, StateSpace, Taper};
use mlc::campaign::sysid::{SysidRequest, run_sysid};
use nalgebra::{Complex, DMatrix};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A stable random model of order 6 with 2 inputs and 3 outputs and known poles: three complex
/// pairs `r e^{+-i w}` in a real block-diagonal form, hidden by a random similarity transform.
fn known_model(seed: u64) -> (StateSpace, Vec<Complex<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut u = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
    let mut block = DMatrix::<f64>::zeros(6, 6);
    let mut poles = Vec::new();
    for k in 0..3 {
        let (r, w) = (u(0.6, 0.92), u(0.2, 2.5));
        let (c, s) = (r * w.cos(), r * w.sin());
        block[(2 * k, 2 * k)] = c;
        block[(2 * k, 2 * k + 1)] = -s;
        block[(2 * k + 1, 2 * k)] = s;
        block[(2 * k + 1, 2 * k + 1)] = c;
        poles.push(Complex::new(c, s));
        poles.push(Complex::new(c, -s));
    }
    let t = DMatrix::<f64>::from_fn(6, 6, |i, j| if i == j { 1.0 } else { 0.0 } + u(-0.3, 0.3));
    let t_inv = t.clone().try_inverse().expect("T is near the identity");
    let model = StateSpace {
        a: &t * block * &t_inv,
        b: DMatrix::from_fn(6, 2, |_, _| u(-1.0, 1.0)),
        c: DMatrix::from_fn(3, 6, |_, _| u(-1.0, 1.0)),
        d: DMatrix::from_fn(3, 2, |_, _| u(-0.5, 0.5)),
        dt: 1e-3,
    };
    (model, poles)
}

fn max_abs(m: &id::Markov) -> f64 {
    m.blocks
        .iter()
        .flat_map(|b| b.iter().copied())
        .fold(0.0, |a, v| a.max(v.abs()))
}

/// `|a - b| / |b|` over every Markov parameter of the two sequences.
fn rel_error(a: &id::Markov, b: &id::Markov) -> f64 {
    let (mut e, mut s) = (0.0, 0.0);
    for (x, y) in a.blocks.iter().zip(&b.blocks) {
        e += (x - y).norm_squared();
        s += y.norm_squared();
    }
    (e / s).sqrt()
}

/// Every pole of `got` is within `tol` of a distinct pole of `want`.
fn poles_match(got: &[Complex<f64>], want: &[Complex<f64>], tol: f64) -> f64 {
    assert_eq!(got.len(), want.len());
    let mut left: Vec<Complex<f64>> = want.to_vec();
    let mut worst = 0.0f64;
    for z in got {
        let (k, d) = left
            .iter()
            .enumerate()
            .map(|(k, w)| (k, (z - w).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("as many poles as wanted");
        worst = worst.max(d);
        left.remove(k);
    }
    assert!(worst < tol, "worst pole distance {worst:e}");
    worst
}

#[test]
fn era_recovers_a_known_order_6_model_exactly() {
    let (model, poles) = known_model(21);
    assert!(model.spectral_radius() < 0.93);
    let markov = model.markov(80);
    let era = id::era(
        &markov,
        model.dt,
        &EraOptions {
            order: 6,
            rows: None,
            cols: None,
        },
    )
    .expect("ERA");
    let sv = &era.hankel_singular_values;
    assert!(sv.windows(2).all(|w| w[0] >= w[1]), "descending");
    // Six states: the seventh singular value is rounding (relative to the first).
    assert!(sv[5] / sv[0] > 1e-6 && sv[6] / sv[0] < 1e-12, "{sv:?}");
    let got = era.model.markov(80);
    let scale = max_abs(&markov);
    for (k, (a, b)) in got.blocks.iter().zip(&markov.blocks).enumerate() {
        let e = (a - b).amax() / scale;
        assert!(e < 1e-6, "Markov parameter {k}: error {e:e}");
    }
    let worst = poles_match(&era.model.eigenvalues(), &poles, 1e-6);
    eprintln!("ERA on the order-6 model: worst pole error {worst:.1e}");
}

#[test]
fn okid_recovers_the_impulse_response_through_measurement_noise() {
    let (model, poles) = known_model(21);
    let n = 6000;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Random binary input on both channels, as on the rig.
    let u: Vec<f64> = (0..n * 2)
        .map(|_| if rng.random::<bool>() { 1.0 } else { -1.0 })
        .collect();
    let clean = model.simulate(&u).expect("shape");
    let rms = (clean.iter().map(|v| v * v).sum::<f64>() / clean.len() as f64).sqrt();
    // White measurement noise of 2 % of the output rms (uniform, variance matched).
    let sigma = 0.02 * rms;
    let y: Vec<f64> = clean
        .iter()
        .map(|v| v + sigma * 3f64.sqrt() * (2.0 * rng.random::<f64>() - 1.0))
        .collect();
    let okid = id::okid(
        &u,
        &y,
        2,
        3,
        &OkidOptions {
            observer_order: 10,
            markov: 60,
            rcond: 1e-10,
        },
    )
    .expect("OKID");
    assert_eq!(okid.unknowns, 2 + 10 * 5);
    assert_eq!(okid.rank, okid.unknowns);
    let truth = model.markov(60);
    let e_okid = rel_error(&okid.markov, &truth);
    // The one-step residual is the measurement noise (the observer is deadbeat).
    for r in &okid.residual_rms {
        assert!(*r < 2.0 * sigma, "{r} vs noise {sigma}");
    }
    let tapered = Taper::default().apply(&okid.markov);
    let era = id::era(
        &tapered,
        model.dt,
        &EraOptions {
            order: 6,
            rows: None,
            cols: None,
        },
    )
    .expect("ERA");
    let e_model = rel_error(&era.model.markov(60), &truth);
    let worst = poles_match(&era.model.eigenvalues(), &poles, 0.02);
    eprintln!(
        "OKID with 2 % noise: Markov error {e_okid:.2e}, ERA(6) model {e_model:.2e}, worst pole {worst:.1e}"
    );
    // The stated error: within 1 % of the impulse response's norm.
    assert!(e_okid < 0.01, "{e_okid}");
    assert!(e_model < 0.01, "{e_model}");
}

#[test]
fn the_mixing_layer_is_identified_and_its_prediction_reported() {
    let req = SysidRequest {
        repeats: 20,
        map_seeds: 1,
        ..SysidRequest::default()
    };
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let report = run_sysid(&req, &|done, total| {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        assert!(done <= total && total == 20 + 20 + 1);
    })
    .expect("identification");
    assert_eq!(calls.into_inner(), 41);
    assert_eq!(report.order, 15);
    assert_eq!(report.poles.len(), 15);
    assert_eq!(report.model.a.len(), 15);
    let sv = &report.hankel_singular_values;
    assert!(sv.windows(2).all(|w| w[0] >= w[1]) && sv[0] > 0.0);
    assert_eq!(report.prediction_error.len(), 21);
    assert_eq!(report.bode.magnitude.len(), 21);
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    assert!(finite(sv) && finite(&report.prediction_error) && finite(&report.fit_error));
    assert!(finite(&report.noise_floor) && finite(&report.impulse_error));
    assert!(report.bode.magnitude.iter().all(|m| finite(m)));
    assert!(report.k_u > 0.0 && report.j_model.iter().all(|p| p.j_model >= 1.0));
    assert!(report.j_model.iter().all(|p| p.j_k_map.is_finite()));
    assert!(
        (report.mean_hold_s - 0.102).abs() < 0.01,
        "{}",
        report.mean_hold_s
    );
    eprintln!(
        "mixing layer, R = 20: held-out error {:.3} over all probes, per probe {:?}, noise floor {:?}, sigma_16/sigma_1 {:.2e}",
        report.prediction_error_total,
        report
            .prediction_error
            .iter()
            .map(|v| (v * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        report
            .noise_floor
            .iter()
            .map(|v| (v * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>(),
        sv[15] / sv[0]
    );
    // The sweep's entry at the chosen order is the reported model.
    let at15 = report
        .order_sweep
        .iter()
        .find(|o| o.order == 15)
        .expect("order 15 in the sweep");
    assert_eq!(at15.prediction_error_total, report.prediction_error_total);
    assert!(report.fir_prediction_error_total.is_finite());
    eprintln!(
        "  FIR (OKID Markov) held-out error {:.3}; sweep {:?}",
        report.fir_prediction_error_total,
        report
            .order_sweep
            .iter()
            .map(|o| (
                o.order,
                (o.prediction_error_total * 1000.0).round() / 1000.0
            ))
            .collect::<Vec<_>>()
    );
    // The model predicts the held-out phase average better than predicting zero.
    assert!(report.prediction_error_total < 1.0);
    // Reproducible: the same request gives the same numbers.
    let again = run_sysid(&req, &|_, _| {}).expect("identification");
    assert_eq!(again.prediction_error, report.prediction_error);
    assert_eq!(again.hankel_singular_values, report.hankel_singular_values);
}

#[test]
fn a_set_stop_flag_ends_the_identification() {
    let stop = std::sync::atomic::AtomicBool::new(true);
    let err = mlc::campaign::sysid::run_sysid_until(&SysidRequest::default(), &|_, _| {}, &stop)
        .expect_err("stopped before the first repeat");
    assert!(matches!(err, mlc::campaign::sysid::SysidRunError::Stopped));
}
