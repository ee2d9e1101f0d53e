//! TEMPORARY stand-in for the campaign layer's manager until its branch is merged.
#![allow(dead_code, clippy::all)]
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use crate::campaign::{CampaignConfig, CampaignError};
use crate::store::Durability;

#[derive(Clone, Debug, Serialize)]
pub struct Event {
    pub campaign_id: i64,
    #[serde(flatten)]
    pub kind: crate::campaign::Event,
}
pub type EventSink = Arc<dyn Fn(&Event) + Send + Sync>;
pub struct ManagerOptions {
    pub db: PathBuf,
    pub concurrent: usize,
    pub durability: Durability,
    pub parallelism: Option<usize>,
}
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunState {
    Queued { position: usize },
    Running,
    Idle,
}
#[derive(Clone, Debug)]
pub struct Progress {
    pub evaluations: u64,
    pub rate: f64,
    pub eta_s: Option<f64>,
}
#[derive(Clone)]
pub struct Manager {
    db: PathBuf,
}
impl Manager {
    pub fn new(o: ManagerOptions, _s: EventSink) -> Result<Manager, CampaignError> {
        Ok(Manager { db: o.db })
    }
    pub fn submit(&self, cfg: CampaignConfig) -> Result<i64, CampaignError> {
        let s = crate::store::Store::open(&self.db, Durability::Normal)?;
        crate::campaign::create(&s, &cfg)
    }
    pub fn resume(&self, _id: i64) -> Result<(), CampaignError> {
        Ok(())
    }
    pub fn stop(&self, _id: i64) -> Result<bool, CampaignError> {
        Ok(false)
    }
    pub fn delete(&self, id: i64) -> Result<(), CampaignError> {
        let s = crate::store::Store::open(&self.db, Durability::Normal)?;
        Ok(s.delete_campaign(id)?)
    }
    pub fn state(&self, _id: i64) -> RunState {
        RunState::Idle
    }
    pub fn progress(&self, _id: i64) -> Option<Progress> {
        None
    }
    pub fn resume_interrupted(&self) -> Result<Vec<i64>, CampaignError> {
        Ok(vec![])
    }
    pub fn shutdown(&self, _t: Duration) -> bool {
        true
    }
}
pub enum ConfigRequestError {
    UnknownPreset(String),
    UnknownField { path: String },
    Type { path: String, message: String },
    Invalid(crate::campaign::Violations),
}
pub fn from_preset_request(v: &serde_json::Value) -> Result<CampaignConfig, ConfigRequestError> {
    let cfg: CampaignConfig =
        serde_json::from_value(v.clone()).map_err(|e| ConfigRequestError::Type {
            path: String::new(),
            message: e.to_string(),
        })?;
    cfg.validate().map_err(ConfigRequestError::Invalid)?;
    Ok(cfg)
}
