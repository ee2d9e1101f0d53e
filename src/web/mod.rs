//! The HTTP face of `mlc`: a REST API under `/api/v1` (JSON, OpenAPI document generated from the
//! types), Server-Sent Events for live campaigns, `/healthz`, and the embedded dashboard. axum on
//! tokio; handlers are thin: they parse, call the campaign layer or the store on a blocking
//! thread, and map every failure through one error type ([`error::ApiError`]).
//!
//! Campaigns run on their own threads (the campaign layer's manager); the async runtime never
//! waits on a simulation, and a campaign thread never waits on a client (events go through the
//! [`hub::Hub`]). Nothing below this module knows HTTP or tokio.

pub mod assets;
pub mod auth;
pub mod error;
pub mod extract;
pub mod hub;
pub mod openapi;
mod routes;
pub mod server;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::store::{Durability, Store};

pub use error::ApiError;
pub use routes::router;
pub use server::{ServeError, ServeOptions, Server, build_app};

/// What every handler shares.
pub struct App {
    pub db: PathBuf,
    stores: StorePool,
    pub hub: Arc<hub::Hub>,
    /// The bearer token; `None` on loopback without one.
    pub token: Option<String>,
    pub manager: crate::campaign::Manager,
    /// Set once on shutdown: event streams end.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
    pub maps: routes::maps::MapJobs,
    /// System identification and robustness jobs (one running job of each kind).
    pub sysid: routes::jobs::Jobs,
    pub robust: routes::jobs::Jobs,
    /// Re-simulated figures (they never change).
    pub figures: routes::figures::FigureCache,
    /// Answers of the heavy read routes while their campaign is unchanged.
    pub views: routes::read::ViewCache,
    /// Simulations the API runs at once (figures, `laws/run`).
    pub simulations: tokio::sync::Semaphore,
}

/// Read connections to the database, reused across requests (SQLite in WAL mode lets them read
/// while a campaign thread writes).
struct StorePool {
    db: PathBuf,
    idle: Mutex<Vec<Store>>,
}

impl StorePool {
    fn new(db: &Path) -> StorePool {
        StorePool {
            db: db.to_path_buf(),
            idle: Mutex::new(Vec::new()),
        }
    }

    fn take(&self) -> Result<Store, ApiError> {
        let idle = self.idle.lock().ok().and_then(|mut v| v.pop());
        match idle {
            Some(s) => Ok(s),
            None => Ok(Store::open(&self.db, Durability::Normal)?),
        }
    }

    fn give(&self, s: Store) {
        if let Ok(mut v) = self.idle.lock()
            && v.len() < 16
        {
            v.push(s);
        }
    }
}

impl App {
    /// Run `f` with a store connection on a blocking thread.
    pub async fn store<T, F>(self: &Arc<Self>, f: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&Store) -> Result<T, ApiError> + Send + 'static,
    {
        let app = self.clone();
        tokio::task::spawn_blocking(move || {
            let store = app.stores.take()?;
            let out = f(&store);
            app.stores.give(store);
            out
        })
        .await
        .map_err(error::rethrow)?
    }

    /// A fresh connection for a long job (an export stream) that should not hold a pooled one.
    pub fn open_store(&self) -> Result<Store, ApiError> {
        Ok(Store::open(&self.db, Durability::Normal)?)
    }
}
