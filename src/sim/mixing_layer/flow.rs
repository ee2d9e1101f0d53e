//! Flow conditions (free-stream velocities, trailing-edge boundary layer) and the configuration
//! of a mixing-layer plant (station, PI setting, plenum set point). Pure data and validation;
//! never any dynamics.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Strouhal number of the locally most amplified frequency, `f theta / Uc` (Ho & Huerre 1984).
pub const ST_MAX: f64 = 0.032;

/// Kinematic viscosity of air at the tunnel's temperature (m^2/s).
pub const NU_AIR: f64 = 1.5e-5;

/// `U1 theta / nu` from which a custom flow's trailing-edge boundary layer counts as turbulent.
/// The paper's facts fix the side of each condition: LS is laminar (229 by this definition),
/// HS turbulent (486); the paper's own Re_theta figures (500, 2000) use a definition it does
/// not give. 350 lies between them (their geometric mean is 334). The textbook natural
/// transition of a flat-plate layer (Re_theta ~ 470 at Re_x = 5e5) separates them too, but
/// within 3 % of HS.
pub const RE_THETA_TRANSITION: f64 = 350.0;

/// The paper's two rake stations (m downstream of the trailing edge).
pub const X200: f64 = 0.2;
pub const X500: f64 = 0.5;

/// Invalid flow condition or plant configuration.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum FlowError {
    #[error(
        "unknown flow condition {0:?}: allowed are \"ls\" (low speed), \"hs\" (high speed) and a custom \"U1,U2,THETA_MM\" (e.g. \"6,1.5,0.8\")"
    )]
    UnknownFlow(String),
    /// A custom `U1,U2,THETA_MM` whose field `position` (1-based) is not a number.
    #[error("flow {spec:?}: field {position} ({field}) is {got:?}, not a number")]
    BadCustomField {
        spec: String,
        position: usize,
        field: &'static str,
        got: String,
    },
    /// A custom flow with another number of fields than `U1,U2,THETA_MM`.
    #[error("flow {spec:?}: expected 3 comma-separated fields U1,U2,THETA_MM, got {got}")]
    CustomFieldCount { spec: String, got: usize },
    #[error("{field} = {value} is out of range: {allowed}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
}

fn check(
    field: &'static str,
    value: f64,
    ok: bool,
    allowed: &'static str,
) -> Result<(), FlowError> {
    if value.is_finite() && ok {
        Ok(())
    } else {
        Err(FlowError::OutOfRange {
            field,
            value,
            allowed,
        })
    }
}

/// The two streams and the boundary layer at the trailing edge.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Flow {
    /// High-speed stream (m/s).
    pub u1: f64,
    /// Low-speed stream (m/s).
    pub u2: f64,
    /// Momentum thickness of the (upper) boundary layer at the trailing edge (m).
    pub theta_bl: f64,
    /// Turbulent (true) or laminar trailing-edge boundary layer: sets the fine-scale turbulence
    /// the layer starts with.
    pub turbulent_bl: bool,
    /// Kelvin-Helmholtz frequency at the trailing edge (Hz) when known (LS: 90 Hz, measured);
    /// otherwise derived from `theta_bl` with the LS ratio theta_0 / theta_bl.
    pub f_kh: Option<f64>,
}

impl Flow {
    /// Low speed: U1 = 4.7, U2 = 1.3 m/s, laminar BL theta = 0.73 mm, f_KH = 90 Hz.
    pub fn ls() -> Self {
        Flow {
            u1: 4.7,
            u2: 1.3,
            theta_bl: 0.73e-3,
            turbulent_bl: false,
            f_kh: Some(90.0),
        }
    }
    /// High speed: U1 = 9, U2 = 1.7 m/s, turbulent BL theta = 0.81 mm (f_KH derived).
    pub fn hs() -> Self {
        Flow {
            u1: 9.0,
            u2: 1.7,
            theta_bl: 0.81e-3,
            turbulent_bl: true,
            f_kh: None,
        }
    }
    /// Any two streams `u1 > u2 >= 0` and a boundary-layer thickness, laminar below
    /// [`RE_THETA_TRANSITION`].
    pub fn custom(u1: f64, u2: f64, theta_bl: f64) -> Result<Self, FlowError> {
        let f = Flow {
            u1,
            u2,
            theta_bl,
            turbulent_bl: u1 * theta_bl / NU_AIR >= RE_THETA_TRANSITION,
            f_kh: None,
        };
        f.validate()?;
        Ok(f)
    }
    /// A flow condition as the command line names it: `"ls"`, `"hs"` (see [`Self::by_name`]) or
    /// a custom `"U1,U2,THETA_MM"` (m/s, m/s, trailing-edge boundary layer in mm, as a campaign
    /// config's `custom` gives them), e.g. `"6,1.5,0.8"`; see [`Self::custom`].
    pub fn from_spec(spec: &str) -> Result<Self, FlowError> {
        if !spec.contains(',') {
            return Self::by_name(spec);
        }
        const FIELDS: [&str; 3] = ["u1, m/s", "u2, m/s", "theta, mm"];
        let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
        if parts.len() != FIELDS.len() {
            return Err(FlowError::CustomFieldCount {
                spec: spec.to_string(),
                got: parts.len(),
            });
        }
        let mut v = [0.0; 3];
        for (i, (part, field)) in parts.iter().zip(FIELDS).enumerate() {
            v[i] = part.parse().map_err(|_| FlowError::BadCustomField {
                spec: spec.to_string(),
                position: i + 1,
                field,
                got: part.to_string(),
            })?;
        }
        // The thickness's range in the unit it was typed in (`custom` checks it in metres).
        check(
            "theta (field 3, mm)",
            v[2],
            v[2] > 0.01 && v[2] < 50.0,
            "0.01 < theta < 50 mm",
        )?;
        Self::custom(v[0], v[1], v[2] * 1e-3)
    }
    /// `"ls"` or `"hs"` (case-insensitive).
    pub fn by_name(name: &str) -> Result<Self, FlowError> {
        match name.to_ascii_lowercase().as_str() {
            "ls" | "low" | "low-speed" => Ok(Self::ls()),
            "hs" | "high" | "high-speed" => Ok(Self::hs()),
            _ => Err(FlowError::UnknownFlow(name.to_string())),
        }
    }
    pub fn validate(&self) -> Result<(), FlowError> {
        check(
            "u1",
            self.u1,
            self.u1 > 0.0 && self.u1 <= 100.0,
            "0 < u1 <= 100 m/s",
        )?;
        check(
            "u2",
            self.u2,
            self.u2 >= 0.0 && self.u2 < self.u1,
            "0 <= u2 < u1",
        )?;
        check(
            "theta",
            self.theta_bl,
            self.theta_bl > 1e-5 && self.theta_bl < 0.05,
            "1e-5 < theta < 0.05 m",
        )?;
        if let Some(f) = self.f_kh {
            check("f_kh", f, f > 1.0 && f < 10_000.0, "1 < f_kh < 10000 Hz")?;
        }
        Ok(())
    }
    /// Convective velocity `Uc = (U1 + U2) / 2` (equal densities).
    pub fn uc(&self) -> f64 {
        0.5 * (self.u1 + self.u2)
    }
    /// Velocity difference `dU = U1 - U2`.
    pub fn du(&self) -> f64 {
        self.u1 - self.u2
    }
    /// Velocity ratio parameter `lambda = (U1 - U2) / (U1 + U2)`.
    pub fn lambda(&self) -> f64 {
        (self.u1 - self.u2) / (self.u1 + self.u2)
    }
    /// Initial momentum thickness of the free shear layer, from `f_KH = ST_MAX Uc / theta_0` when
    /// f_KH is known, else `ratio * theta_bl` with the LS ratio (both sides' boundary layers and
    /// the wake of the splitter plate feed the initial layer; the ratio carries that over).
    pub fn theta0(&self) -> f64 {
        match self.f_kh {
            Some(f) => ST_MAX * self.uc() / f,
            None => {
                let ls = Self::ls();
                let ratio = ls.theta0() / ls.theta_bl;
                ratio * self.theta_bl
            }
        }
    }
    /// Trailing-edge Kelvin-Helmholtz frequency (Hz).
    pub fn f_te(&self) -> f64 {
        ST_MAX * self.uc() / self.theta0()
    }
}

/// Gains of the plenum-pressure PI controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PiSetting {
    /// Well damped (the paper's usual setting).
    Nominal,
    /// Ten times more sensitive: over- and undershoots through the tubing delay.
    HighGain,
}

/// Everything that fixes a mixing-layer plant except its model constants and noise seed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlConfig {
    pub flow: Flow,
    /// Rake station downstream of the trailing edge (m); 0.2 and 0.5 in the paper.
    pub x: f64,
    pub pi: PiSetting,
    /// Plenum-pressure set point (Pa); 1500 (15 mbar) nominal, 2500 in the high-gain experiment.
    pub p_set: f64,
}

impl MlConfig {
    /// The paper's nominal setting: PI well damped, 15 mbar.
    pub fn new(flow: Flow, x: f64) -> Self {
        MlConfig {
            flow,
            x,
            pi: PiSetting::Nominal,
            p_set: 1500.0,
        }
    }
    /// LS at x = 200 mm, nominal actuation (the calibration condition).
    pub fn ls200() -> Self {
        Self::new(Flow::ls(), X200)
    }
    /// The high-gain experiment: PI ten times more sensitive, 25 mbar.
    pub fn high_gain(mut self) -> Self {
        self.pi = PiSetting::HighGain;
        self.p_set = 2500.0;
        self
    }
    pub fn validate(&self) -> Result<(), FlowError> {
        self.flow.validate()?;
        check(
            "x",
            self.x,
            self.x > 0.0 && self.x <= 2.0,
            "0 < x <= 2 m (station downstream of the trailing edge)",
        )?;
        check(
            "p_set",
            self.p_set,
            self.p_set > 0.0 && self.p_set <= 10_000.0,
            "0 < p_set <= 10000 Pa",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_conditions() {
        let ls = Flow::ls();
        assert!((ls.uc() - 3.0).abs() < 1e-12);
        assert!((ls.lambda() - 3.4 / 6.0).abs() < 1e-12);
        assert!((ls.f_te() - 90.0).abs() < 1e-9);
        let hs = Flow::hs();
        assert!((hs.uc() - 5.35).abs() < 1e-12);
        // HS: thicker BL but faster flow: higher trailing-edge frequency.
        assert!(hs.f_te() > 120.0 && hs.f_te() < 170.0, "{}", hs.f_te());
    }

    #[test]
    fn bad_input() {
        assert_eq!(
            Flow::by_name("medium"),
            Err(FlowError::UnknownFlow("medium".into()))
        );
        assert!(Flow::by_name("LS").is_ok());
        assert!(matches!(
            MlConfig::new(Flow::ls(), 0.0).validate(),
            Err(FlowError::OutOfRange { field: "x", .. })
        ));
        assert!(MlConfig::new(Flow::ls(), f64::NAN).validate().is_err());
        assert!(Flow::custom(1.0, 2.0, 1e-3).is_err());
        // The command line's custom form, in the config's units (theta in mm).
        let f = Flow::from_spec(" 6, 1.5 ,0.8").unwrap();
        assert_eq!(f, Flow::custom(6.0, 1.5, 0.8e-3).unwrap());
        assert!(!f.turbulent_bl, "Re_theta = 320 is laminar");
        assert!(Flow::from_spec("9,1.7,2").unwrap().turbulent_bl);
        // A custom flow with a paper condition's numbers is that condition.
        let hs = Flow::hs();
        let like_hs = Flow::custom(hs.u1, hs.u2, hs.theta_bl).unwrap();
        assert_eq!(like_hs, hs);
        let ls = Flow::ls();
        let like_ls = Flow::custom(ls.u1, ls.u2, ls.theta_bl).unwrap();
        assert!(!like_ls.turbulent_bl);
        assert!(
            (like_ls.f_te() - ls.f_te()).abs() < 1e-9,
            "{}",
            like_ls.f_te()
        );
        assert_eq!(Flow::from_spec("HS"), Ok(Flow::hs()));
        assert_eq!(
            Flow::from_spec("6,fast,0.8"),
            Err(FlowError::BadCustomField {
                spec: "6,fast,0.8".into(),
                position: 2,
                field: "u2, m/s",
                got: "fast".into()
            })
        );
        assert_eq!(
            Flow::from_spec("6,1.5,0.8,1"),
            Err(FlowError::CustomFieldCount {
                spec: "6,1.5,0.8,1".into(),
                got: 4
            })
        );
        assert!(matches!(
            Flow::from_spec("6,1.5,60"),
            Err(FlowError::OutOfRange {
                field: "theta (field 3, mm)",
                ..
            })
        ));
        assert!(matches!(
            Flow::from_spec("1.5,6,0.8"),
            Err(FlowError::OutOfRange { field: "u2", .. })
        ));
        assert!(matches!(
            Flow::from_spec("6,1.5,NaN"),
            Err(FlowError::OutOfRange {
                field: "theta (field 3, mm)",
                ..
            })
        ));
        assert!(Flow::custom(6.0, 2.0, 1e-3).is_ok());
    }
}
