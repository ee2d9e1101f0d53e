//! The open-loop reference: periodic on/off forcing at (f, dc), the f x dc map the campaign runs
//! (or is given), and its best point for the goal. Stores the map through the store; never
//! touches GP.

use std::sync::atomic::AtomicBool;

use crate::store::Store;

use super::CampaignError;
use super::config::{CampaignConfig, OpenLoopSource};
use super::evaluate::{Outcome, Unforced};
use super::run::Event;

/// The forcing (f, dc) of the open-loop reference, running and storing the map if the config
/// asks for one and the store has none yet.
pub fn reference_forcing(
    _store: &mut Store,
    _id: i64,
    cfg: &CampaignConfig,
    _pool: &rayon::ThreadPool,
    _stop: &AtomicBool,
    _on_event: &mut dyn FnMut(&Event),
) -> Result<Option<(f64, f64)>, CampaignError> {
    match &cfg.references.open_loop {
        OpenLoopSource::None => Ok(None),
        OpenLoopSource::Given { f, dc } => Ok(Some((*f, *dc))),
        OpenLoopSource::Map(_) => Err(CampaignError::Plant(
            "open-loop map needs the mixing layer".into(),
        )),
    }
}

pub fn measure(
    _cfg: &CampaignConfig,
    _f: f64,
    _dc: f64,
    _seed: u64,
    _unforced: &[Unforced],
) -> Result<Outcome, CampaignError> {
    Err(CampaignError::Plant(
        "open-loop forcing needs the mixing layer".into(),
    ))
}

pub fn store_trace(
    _store: &mut Store,
    _id: i64,
    _cfg: &CampaignConfig,
    _f: f64,
    _dc: f64,
    _seed: u64,
) -> Result<(), CampaignError> {
    Err(CampaignError::Plant(
        "open-loop forcing needs the mixing layer".into(),
    ))
}
