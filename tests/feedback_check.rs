//! `mlc feedback-check` on the simulated mixing layer: the diagnostics measure what they say
//! (the forcing they apply, the relay's own frequency and duty cycle reproduced by the periodic
//! comparison), and the command's JSON has every part.

use std::process::Command;

use mlc::campaign::feedback::{FeedbackCheckRequest, feedback_check};
use mlc::campaign::presets;

#[test]
fn diagnostics_apply_the_forcings_they_report() {
    let r = feedback_check(&FeedbackCheckRequest {
        config: presets::get("maxw-ls-200").unwrap(),
        seed: 3,
        forcing: (19.0, 0.5),
        burst_hz: vec![0.5, 1.0],
        blob: false,
    })
    .unwrap();
    let c = &r.coherence;
    assert_eq!(c.forcing.duty, 0.5);
    assert!(
        (c.forcing.dominant_hz - 19.0).abs() < 1e-6,
        "{:?}",
        c.forcing
    );
    assert_eq!(c.sensors.len(), 7);
    for s in &c.sensors {
        assert!((0.0..=1.0).contains(&s.coherence.msc), "{s:?}");
        assert!(
            s.phase_delay_s >= 0.0 && s.phase_delay_s < 1.0 / 19.0,
            "{s:?}"
        );
        assert!(s.coherence.segments >= 10);
    }
    // x / U_c at LS (U_c = 3 m/s), 200 mm.
    assert!(
        (c.convection_delay_s - 0.2 / 3.0).abs() < 1e-3,
        "{}",
        c.convection_delay_s
    );
    assert_eq!(r.relays.len(), 14);
    for l in r.relays.iter().filter(|l| l.oscillates) {
        let p = l.periodic.unwrap();
        // The comparison forcing is the relay's own frequency (to a bin) and duty cycle.
        assert!(
            (p.dominant_hz - l.closed_loop.dominant_hz).abs() < 0.2,
            "{l:?}"
        );
        assert!((p.duty - l.closed_loop.duty).abs() < 0.02, "{l:?}");
    }
    assert!(r.relays.iter().any(|l| l.oscillates));
    assert_eq!(r.actuator.len(), 2);
    for a in &r.actuator {
        assert_eq!(a.continuous.duty, 0.25);
        assert_eq!(a.bursts.len(), 2);
        for b in &a.bursts {
            // Half the on-time of the continuous forcing, within a carrier period per burst.
            assert!((b.bursts.duty - 0.25).abs() < 0.02, "{b:?}");
            assert!(b.plenum_on_mbar.is_finite() && b.plenum_burst_start_mbar.is_finite());
        }
    }
}

#[test]
fn the_command_prints_every_part_as_json_and_refuses_bad_forcing() {
    let out = Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args([
            "feedback-check",
            "--json",
            "--bursts",
            "1",
            "--flow",
            "hs",
            "--no-blob",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "coherence",
        "relays",
        "actuator",
        "seed",
        "station_mm",
        "flow",
    ] {
        assert!(v.get(key).is_some(), "no {key}");
    }
    assert_eq!(v["flow"], "hs");
    let out = Command::new(env!("CARGO_BIN_EXE_mlc"))
        .args(["feedback-check", "--forcing", "19,1.5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dc in (0, 1)"), "{err}");
}
