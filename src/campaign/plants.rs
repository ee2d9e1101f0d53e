//! Building the campaign's plants from its config: one plant per flow condition, as trait
//! objects so a worker can hold any of them. The only place that maps config names to sim types;
//! it must never hold state of its own.

use crate::plant::Plant;
use crate::sim::{Gmfm, Lorenz};

use super::CampaignError;
use super::config::{CampaignConfig, PlantKind};

/// A plant and what the campaign needs to know about it beyond the Plant contract.
pub struct BuiltPlant {
    pub plant: Box<dyn Plant>,
    /// `C_mu` per kg/s of mean jet mass flow (`C_mu` is linear in it), for plants with jets.
    pub c_mu_per_kg_s: Option<f64>,
}

/// Name of the aux signal that carries the jets' mass flow.
pub const MASS_FLOW_AUX: &str = "mass_flow_kg_s";

/// Number of flow conditions a law is scored over (1 for the verification plants).
pub fn n_conditions(cfg: &CampaignConfig) -> usize {
    match cfg.plant {
        PlantKind::MixingLayer => cfg.mixing_layer.flow.len(),
        PlantKind::Gmfm | PlantKind::Lorenz => 1,
    }
}

/// The plant of condition `condition` (an index into the config's flow conditions).
pub fn build(cfg: &CampaignConfig, condition: usize) -> Result<BuiltPlant, CampaignError> {
    match cfg.plant {
        PlantKind::Gmfm => Ok(BuiltPlant {
            plant: Box::new(Gmfm::new()),
            c_mu_per_kg_s: None,
        }),
        PlantKind::Lorenz => Ok(BuiltPlant {
            plant: Box::new(Lorenz::new()),
            c_mu_per_kg_s: None,
        }),
        PlantKind::MixingLayer => {
            let _ = condition;
            Err(CampaignError::Internal(
                "the mixing-layer plant is not in this build yet",
            ))
        }
    }
}
