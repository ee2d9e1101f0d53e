//! Building the campaign's plants from its config: one plant per flow condition, as trait
//! objects so a worker can hold any of them. The only place that maps config names to sim types;
//! it must never hold state of its own.

use crate::plant::Plant;
use crate::sim::{Gmfm, Lorenz};

use super::CampaignError;
use super::config::{CampaignConfig, PlantKind};

/// Number of flow conditions a law is scored over (1 for the verification plants).
pub fn n_conditions(cfg: &CampaignConfig) -> usize {
    match cfg.plant {
        PlantKind::MixingLayer => cfg.mixing_layer.flow.len(),
        PlantKind::Gmfm | PlantKind::Lorenz => 1,
    }
}

/// The plant of condition `condition` (an index into the config's flow conditions).
pub fn build(cfg: &CampaignConfig, condition: usize) -> Result<Box<dyn Plant>, CampaignError> {
    match cfg.plant {
        PlantKind::Gmfm => Ok(Box::new(Gmfm::new())),
        PlantKind::Lorenz => Ok(Box::new(Lorenz::new())),
        PlantKind::MixingLayer => {
            let _ = condition;
            Err(CampaignError::Internal(
                "the mixing-layer plant is not in this build yet",
            ))
        }
    }
}
