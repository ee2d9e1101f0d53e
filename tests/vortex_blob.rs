//! The 2-D vortex-blob mixing layer (the physics check of docs/plant.md, section 3.5): its
//! Biot-Savart closure gives the free streams, it is deterministic per seed, and the fast
//! model's optimum frequency moves with the station and the speed as the blob layer's does.

use mlc::sim::Flow;
use mlc::sim::openloop::Forcing;
use mlc::sim::vortex_blob::{
    BlobDrive, ScalingRatios, VortexBlobLayer, blob_driven, blob_run, blob_spec, scaling_check,
};

/// The blobs and the two closing sheets induce +-dU/2 about Uc: the rake's outer probes read
/// the free streams once the domain has filled, the inner ones a layer that has rolled up.
#[test]
fn the_outer_probes_read_the_free_streams() {
    for (flow, x) in [(Flow::ls(), 0.2), (Flow::hs(), 0.5)] {
        let mut layer = VortexBlobLayer::new(flow, x).unwrap();
        layer.reset(1);
        let mut s = [0.0; 21];
        let (mut lo, mut hi, mut centre_var, mut centre_mean) = (0.0, 0.0, 0.0, 0.0);
        let n = 1000;
        for t in 0..3000 {
            layer.step(0.0, 0.0, &mut s);
            if t >= 3000 - n {
                lo += s[0] / n as f64;
                hi += s[20] / n as f64;
                centre_mean += s[10] / n as f64;
                centre_var += s[10] * s[10] / n as f64;
            }
        }
        let rms = (centre_var - centre_mean * centre_mean).sqrt();
        eprintln!(
            "{flow:?} x {x}: probes 0 / 20 {lo:.3} / {hi:.3} m/s, centre {centre_mean:.2} +- {rms:.2}, {} blobs",
            layer.n_blobs()
        );
        assert!(
            (lo - flow.u2).abs() < 0.1 * flow.du(),
            "{lo} vs U2 {}",
            flow.u2
        );
        assert!(
            (hi - flow.u1).abs() < 0.1 * flow.du(),
            "{hi} vs U1 {}",
            flow.u1
        );
        // The centre probe is inside the layer (it deflects towards the low-speed side as it
        // grows, so the centre reads above Uc downstream).
        assert!(
            centre_mean > flow.u2 + 0.2 * flow.du() && centre_mean < flow.u1 - 0.2 * flow.du(),
            "{centre_mean}"
        );
        // The layer has rolled up: the centre fluctuates by a sizeable part of dU.
        assert!(rms > 0.05 * flow.du() && rms < 0.5 * flow.du(), "{rms}");
    }
}

#[test]
fn same_seed_same_result_other_seed_differs() {
    let run = |seed| {
        blob_run(
            Flow::ls(),
            0.2,
            Forcing::Periodic { f: 20.0, dc: 0.5 },
            seed,
            blob_spec(),
        )
        .unwrap()
    };
    let (a, b, c) = (run(4), run(4), run(5));
    assert_eq!(a, b);
    assert_ne!(a.k, c.k);
    let steady = blob_run(Flow::ls(), 0.2, Forcing::Steady, 1, blob_spec());
    assert!(steady.unwrap_err().to_string().contains("steady"));
    let coarse = mlc::analysis::CostSpec {
        dt: 2e-3,
        ..blob_spec()
    };
    let unforced = blob_run(Flow::ls(), 0.2, Forcing::Unforced, 1, coarse);
    assert!(unforced.unwrap_err().to_string().contains("dt"));
    assert!(VortexBlobLayer::new(Flow::ls(), 0.0).is_err());
    assert!(VortexBlobLayer::new(Flow::ls(), f64::NAN).is_err());
}

/// The closed-loop drive (the feedback check's): no command is the unforced run bit for bit, a
/// relay on a rake probe closes on itself (it switches at a frequency of the layer's own
/// structures), and a bad probe is refused by name.
#[test]
fn a_relay_closes_on_the_blob_layer() {
    let spec = mlc::analysis::CostSpec {
        t_eval: 2.0,
        ..blob_spec()
    };
    let (flow, x) = (Flow::ls(), 0.2);
    let none = blob_driven(flow, x, BlobDrive::Schedule(&[]), 2, spec).unwrap();
    assert_eq!(
        none.run,
        blob_run(flow, x, Forcing::Unforced, 2, spec).unwrap()
    );
    assert_eq!(none.duty, 0.0);
    let relay = blob_driven(
        flow,
        x,
        BlobDrive::Relay {
            probe: 10,
            sign: 1.0,
            noise: 0.0,
        },
        2,
        spec,
    )
    .unwrap();
    eprintln!("{relay:?}");
    assert!((0.2..0.8).contains(&relay.duty), "{relay:?}");
    assert!((3.0..60.0).contains(&relay.dominant_hz), "{relay:?}");
    assert!(relay.run.w > none.run.w, "{relay:?} vs {none:?}");
    // The noiseless probe's relay switches about once a period; white noise on what it reads
    // makes it chatter (several switch-ons a period), and the noise is drawn from its own
    // stream, so the same seed gives the same run.
    assert!(relay.switch_hz < 1.5 * relay.dominant_hz, "{relay:?}");
    let noisy = |noise| {
        blob_driven(
            flow,
            x,
            BlobDrive::Relay {
                probe: 10,
                sign: 1.0,
                noise,
            },
            2,
            spec,
        )
        .unwrap()
    };
    let chatter = noisy(0.5);
    eprintln!("{chatter:?}");
    assert!(chatter.switch_hz > 3.0 * relay.switch_hz, "{chatter:?}");
    assert_eq!(chatter, noisy(0.5));
    let e = blob_driven(
        flow,
        x,
        BlobDrive::Relay {
            probe: 10,
            sign: 1.0,
            noise: -0.1,
        },
        2,
        spec,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("noise"), "{e}");
    let e = blob_driven(
        flow,
        x,
        BlobDrive::Relay {
            probe: 21,
            sign: 1.0,
            noise: 0.0,
        },
        2,
        spec,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("probe"), "{e}");
}

/// docs/plant.md, section 2.7: moving the station downstream moves the map's optimum frequencies
/// down roughly in proportion to 1/theta(x); raising the speed moves them up with Uc/theta. The
/// blob layer has no growth law, saturation or calibrated constant: the optimum of each model
/// must move in the right direction by roughly the theta scaling, and the two models must
/// roughly agree.
#[test]
fn the_fast_model_scales_like_the_blob_layer() {
    let rows = scaling_check(1).unwrap();
    let r = ScalingRatios::of(&rows);
    eprintln!("{r:?}");
    let within = |v: f64, e: f64| v > e / 1.6 && v < e * 1.6;
    for (name, x, u) in [("blob", r.blob_x, r.blob_u), ("fast", r.fast_x, r.fast_u)] {
        assert!(
            x < 1.0 && within(x, r.theta_x),
            "{name} downstream {x} ({r:?})"
        );
        assert!(u > 1.0 && within(u, r.theta_u), "{name} speed {u} ({r:?})");
    }
    for row in &rows {
        assert!(
            within(row.fast_hz, row.blob_hz),
            "{} {} m: fast {} Hz vs blob {} Hz",
            row.flow,
            row.x,
            row.fast_hz,
            row.blob_hz
        );
    }
}
