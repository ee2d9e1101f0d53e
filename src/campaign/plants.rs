//! Building the campaign's plants from its config: one plant per flow condition, as trait
//! objects so a worker can hold any of them. The only place that maps config names to sim types;
//! it must never hold state of its own.

use std::time::Duration;

use crate::plant::Plant;
use crate::rt::{RigConfig, RigPlant};
use crate::sim::mixing_layer::{self as ml, MixingLayer, MlConfig, PiSetting};
use crate::sim::{Gmfm, Lorenz};

use super::config::{CampaignConfig, FlowCondition, PiGain, PlantKind};
use super::{CampaignError, PlantError};

/// A plant and what the campaign needs to know about it beyond the Plant contract.
pub struct BuiltPlant {
    pub plant: Box<dyn Plant>,
    /// `C_mu` per kg/s of mean jet mass flow (`C_mu` is linear in it), for plants with jets.
    pub c_mu_per_kg_s: Option<f64>,
}

/// Number of flow conditions a law is scored over (1 for the verification plants).
pub fn n_conditions(cfg: &CampaignConfig) -> usize {
    match cfg.plant {
        PlantKind::MixingLayer => cfg.mixing_layer.flow.len(),
        PlantKind::Gmfm | PlantKind::Lorenz | PlantKind::Rig | PlantKind::Command => 1,
    }
}

/// The sim config of the mixing layer for condition `condition`.
pub fn ml_config(cfg: &CampaignConfig, condition: usize) -> Result<MlConfig, CampaignError> {
    let m = &cfg.mixing_layer;
    let flow = match m.flow.get(condition) {
        Some(FlowCondition::Ls) => ml::Flow::ls(),
        Some(FlowCondition::Hs) => ml::Flow::hs(),
        Some(FlowCondition::Custom(c)) => {
            ml::Flow::custom(c.u1, c.u2, c.theta_mm * 1e-3).map_err(PlantError::from)?
        }
        None => return Err(CampaignError::Internal("flow condition index out of range")),
    };
    let out = MlConfig {
        flow,
        x: m.station_mm * 1e-3,
        pi: match m.pi {
            PiGain::Nominal => PiSetting::Nominal,
            PiGain::HighGain => PiSetting::HighGain,
        },
        p_set: m.plenum_mbar * 100.0,
    };
    out.validate().map_err(PlantError::from)?;
    Ok(out)
}

/// The mixing layer of condition `condition`.
pub fn mixing_layer(cfg: &CampaignConfig, condition: usize) -> Result<MixingLayer, CampaignError> {
    Ok(MixingLayer::new(ml_config(cfg, condition)?).map_err(PlantError::from)?)
}

/// The plant of condition `condition` (an index into the config's flow conditions).
pub fn build(cfg: &CampaignConfig, condition: usize) -> Result<BuiltPlant, CampaignError> {
    Ok(match cfg.plant {
        PlantKind::Gmfm => BuiltPlant {
            plant: Box::new(Gmfm::new()),
            c_mu_per_kg_s: None,
        },
        PlantKind::Lorenz => BuiltPlant {
            plant: Box::new(Lorenz::new()),
            c_mu_per_kg_s: None,
        },
        PlantKind::Rig => BuiltPlant {
            plant: Box::new(rig(cfg)?),
            // No aux signals over the protocol: C_mu is not known (stored as null).
            c_mu_per_kg_s: None,
        },
        PlantKind::Command => {
            return Err(PlantError::NotSteppable.into());
        }
        PlantKind::MixingLayer => {
            let p = mixing_layer(cfg, condition)?;
            BuiltPlant {
                c_mu_per_kg_s: Some(p.c_mu_of(1.0)),
                plant: Box::new(p),
            }
        }
    })
}

/// Connect to the campaign's rig and check it is the plant the campaign's laws are bred for.
pub fn rig(cfg: &CampaignConfig) -> Result<RigPlant, CampaignError> {
    let r = &cfg.rig;
    let err = |what: String| CampaignError::Rig {
        addr: r.addr.clone(),
        what,
    };
    let addr = r
        .socket_addr()
        .ok_or_else(|| err("not an IP:port".into()))?;
    let plant = RigPlant::connect(
        addr,
        RigConfig {
            timeout: Duration::from_millis(r.timeout_ms),
            handshake_timeout: Duration::from_millis(r.handshake_timeout_ms),
        },
    )
    .map_err(|e| err(e.to_string()))?;
    let d = plant.description();
    let dt = cfg.plant.dt();
    if (d.dt - dt).abs() > 1e-12 * dt {
        return Err(err(format!(
            "its period is {} s; a rig campaign runs at {dt} s",
            d.dt
        )));
    }
    if d.feedback.len() != cfg.n_feedback() || d.n_actuators != 1 || d.probes.is_empty() {
        return Err(err(format!(
            "it describes {} feedback sensors, {} actuators and {} cost probes; the campaign \
             needs {} feedback sensors, 1 actuator and the rake's probes",
            d.feedback.len(),
            d.n_actuators,
            d.probes.len(),
            cfg.n_feedback()
        )));
    }
    Ok(plant)
}
