//! Golden outputs of the simulated mixing layer: every sensor value, aux value, the rake's
//! momentum thickness, fine-scale energy and band amplitudes, bit for bit, for several configurations and
//! commands (on/off square waves, NaN, fractions, open-loop sub-step fractions). Guards
//! performance work on the per-tick path: any change of a single bit fails.
//!
//! The model and rig constants are spelled out here (a snapshot of a past calibration), so
//! recalibrating the shipped constants does not move these hashes; only a change of the model's
//! code does. A deliberate model change must re-record the table (the failure message prints it).

use mlc::plant::Plant;
use mlc::sim::mixing_layer::{
    Flow, MixingLayer, MlConfig, MlConstants, PiSetting, RigConstants, SUBSTEPS,
};
use mlc::sim::openloop::Forcing;

#[allow(clippy::excessive_precision)]
fn constants() -> MlConstants {
    MlConstants {
        breathe: 1.1,
        c_eps: 0.2188732130648922,
        c_in: 0.15,
        c_nut: 0.01,
        c_spread: 0.03,
        c_u: 0.05,
        chi: 0.02120039349083334,
        core: 0.041398239930764476,
        env_sigma: 0.35,
        env_tau: 1.0,
        eps0: 0.16726863613122617,
        eta: 0.26004711633289873,
        kappa_b: 0.1614473721099032,
        kappa_g: 0.0942025921891994,
        kappa_nu: 0.017301919704382857,
        kappa_p: 1.2321422167617688,
        kappa_q: 0.2804018542853802,
        kappa_sup: 3.177386333003171,
        kappa_th: 5.29710137831971,
        kt_eq: 0.02738538946901869,
        kt_lam: 0.0001,
        kt_turb: 0.001,
        mu: 0.8977341029277978,
        n_nw: 0.4,
        a_nw: 0.5,
        pairing_phase: 2.421800492405902,
        q_band: 2.639902174370682,
        s_neutral: 2.5,
        s_r: 0.05496418585070952,
        sigma_meas: 0.02,
        wire_drift: 0.015,
        turb_flat: 0.0,
    }
}

fn rig() -> RigConstants {
    RigConstants {
        rho: 1.2,
        n_jets: 96.0,
        d_jet: 1.5e-3,
        span: 0.3,
        uj_nom: 3.0,
        tau_open: 1.2e-3,
        tau_close: 0.7e-3,
        capacity: 1.0e-7,
        mdot_max: 2.0e-3,
        tau_tube: 0.3,
        kp: 2.5e-5,
        ki: 2.5e-5,
    }
}

fn ls() -> Flow {
    Flow {
        u1: 4.7,
        u2: 1.3,
        theta_bl: 0.73e-3,
        turbulent_bl: false,
        f_kh: Some(90.0),
    }
}

fn hs() -> Flow {
    Flow {
        u1: 9.0,
        u2: 1.7,
        theta_bl: 0.81e-3,
        turbulent_bl: true,
        f_kh: None,
    }
}

fn configs() -> [(&'static str, MlConfig); 5] {
    let cfg = |flow, x, pi, p_set| MlConfig { flow, x, pi, p_set };
    [
        ("ls200", cfg(ls(), 0.2, PiSetting::Nominal, 1500.0)),
        ("ls500", cfg(ls(), 0.5, PiSetting::Nominal, 1500.0)),
        ("hs200", cfg(hs(), 0.2, PiSetting::Nominal, 1500.0)),
        ("hs500", cfg(hs(), 0.5, PiSetting::Nominal, 1500.0)),
        (
            "ls200_high_gain",
            cfg(ls(), 0.2, PiSetting::HighGain, 2500.0),
        ),
    ]
}

/// Commands of one run, per control period `t`.
#[derive(Clone, Copy)]
enum Command {
    /// On for `half` periods, off for `half`.
    Square(usize),
    /// On / NaN alternating every 5 periods, with a NaN period inside the on phase.
    NanMix,
    /// Fractions and out-of-range values (clamped by the plant).
    Fractional,
    /// Open-loop square wave through `step_fractions` (exact sub-step fractions).
    Periodic(f64, f64),
}

const COMMANDS: [(&str, Command); 7] = [
    ("square23", Command::Square(23)),
    ("square11", Command::Square(11)),
    ("square3", Command::Square(3)),
    ("nan", Command::NanMix),
    ("fractional", Command::Fractional),
    ("periodic_37_0.3", Command::Periodic(37.5, 0.3)),
    ("periodic_180_0.5", Command::Periodic(180.0, 0.5)),
];

const STEPS: usize = 3000;

struct Fnv(u64);
impl Fnv {
    fn add(&mut self, x: f64) {
        for b in x.to_bits().to_le_bytes() {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

fn run(cfg: MlConfig, cmd: Command, seed: u64) -> u64 {
    let mut ml = MixingLayer::with_constants(cfg, constants(), rig()).expect("valid config");
    let mut s = [0.0; 21];
    let mut aux = [0.0; 4];
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    ml.reset(seed, &mut s).expect("reset");
    s.iter().for_each(|&v| h.add(v));
    let mut fr = [0.0; SUBSTEPS];
    for t in 0..STEPS {
        match cmd {
            Command::Square(half) => {
                let c = if (t / half).is_multiple_of(2) {
                    1.0
                } else {
                    0.0
                };
                ml.step(&[c], &mut s).expect("step");
            }
            Command::NanMix => {
                let c = if (t / 5).is_multiple_of(2) && t % 7 != 3 {
                    1.0
                } else {
                    f64::NAN
                };
                ml.step(&[c], &mut s).expect("step");
            }
            Command::Fractional => {
                let c = [0.3, 0.7, 1.5, -0.2, 0.05, 1.0, 0.0][(t / 4) % 7];
                ml.step(&[c], &mut s).expect("step");
            }
            Command::Periodic(f, dc) => {
                Forcing::Periodic { f, dc }.fractions(t, 1e-3, &mut fr);
                ml.step_fractions(&fr, &mut s);
            }
        }
        s.iter().for_each(|&v| h.add(v));
        ml.read_aux(&mut aux);
        aux.iter().for_each(|&v| h.add(v));
        h.add(ml.theta_at_rake());
        h.add(ml.kt_at_rake());
        ml.band_amplitudes().iter().for_each(|&v| h.add(v));
    }
    h.0
}

/// Hashes in `configs()` x `COMMANDS` order: recorded on commit f1ce01f (before the per-tick
/// path was optimised), re-recorded once for the deliberate model change of the band shapes,
/// the breathing mean profile and the rectifying hot wires, again for the near wake's natural
/// disturbances, and again for the fine scales' eddy-viscosity spreading and the hot wires'
/// calibration drift (December 2026, docs/plant.md sections 2.3-2.6 and 3.2).
const GOLDEN: [[u64; COMMANDS.len()]; 5] = [
    [
        0xeddb5fb061f6cc3a,
        0x6683d02e7c5fe61a,
        0xf7208f9ebbfced49,
        0xc98d0f8ed7b3160d,
        0x541b87277043ac24,
        0xf849ec8f5f43d36c,
        0x51b13c7843f7598a,
    ],
    [
        0x2123b908a98e6122,
        0xe3626f0f95b324c0,
        0x9703a395d8b314c0,
        0x98c715c4bbb47c07,
        0xb532ebdd3ce5c9e0,
        0x37ce3a340f723a2f,
        0xcbef6e634d12028d,
    ],
    [
        0x16063d5ec33c02a2,
        0x6ab604b332dff38d,
        0x034c91234a96395e,
        0x459e81df3fe87fcb,
        0x1c0e0ad2d05c1d4f,
        0x5e9e95ece31eaaad,
        0x99c53ddf6b8cbb2b,
    ],
    [
        0xee4161f83e27d2e2,
        0x993251c831095bf9,
        0x65cb203433ffa0a1,
        0x21cb32f10ec3def5,
        0xede7ae584afb06d5,
        0x1ae0dbdcf0a63fa9,
        0xd2da2dc4f9393205,
    ],
    [
        0x2434f722b5c64fc1,
        0xe498f83326560f1f,
        0xd3ce6362d01d68ae,
        0xe258113b97593695,
        0x93c9d9e1302d8c2e,
        0x92dd9bb844f30753,
        0x1bec427370b4a0b8,
    ],
];

#[test]
fn mixing_layer_outputs_are_bit_identical_to_the_recorded_ones() {
    let mut got = [[0u64; COMMANDS.len()]; 5];
    for (i, (_, cfg)) in configs().iter().enumerate() {
        for (j, (_, cmd)) in COMMANDS.iter().enumerate() {
            got[i][j] = run(*cfg, *cmd, 7 + (i * COMMANDS.len() + j) as u64);
        }
    }
    let mut table = String::new();
    for row in &got {
        table.push_str("    [");
        for v in row {
            table.push_str(&format!("0x{v:016x}, "));
        }
        table.push_str("],\n");
    }
    for (i, (name, _)) in configs().iter().enumerate() {
        for (j, (cmd, _)) in COMMANDS.iter().enumerate() {
            assert_eq!(
                got[i][j], GOLDEN[i][j],
                "{name} under {cmd}: outputs changed; the table of this code:\n{table}"
            );
        }
    }
}
