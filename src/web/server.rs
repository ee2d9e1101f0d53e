//! Starting and stopping the server: the address rule (loopback unless a token is set), the
//! campaign manager fed into the event hub, resuming the campaigns a previous run left, the
//! progress ticker, and the graceful shutdown (campaigns commit and stop, event streams end,
//! connections drain) within a bounded time.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use thiserror::Error;
use tokio::net::TcpListener;
use tokio::sync::watch;

use crate::campaign::CampaignError;
use crate::campaign::{Event, EventSink, Manager, ManagerOptions};
use crate::store::Durability;

use super::App;
use super::hub::{Hub, PROGRESS_INTERVAL};

/// How `mlc serve` runs.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    pub addr: SocketAddr,
    pub db: PathBuf,
    /// Bearer token; required for a non-loopback address.
    pub token: Option<String>,
    /// Campaigns running at once.
    pub concurrent: usize,
    /// Worker threads per campaign (`None`: the config's).
    pub parallelism: Option<usize>,
    /// Events kept per campaign for `Last-Event-ID` replay.
    pub replay_buffer: usize,
    /// Events a client may fall behind before it is told `lagged`.
    pub broadcast_buffer: usize,
    /// Queue the campaigns a previous run left running (or created) on start.
    pub resume_interrupted: bool,
    /// How long shutdown waits for campaigns to commit and stop.
    pub shutdown_timeout: Duration,
}

impl Default for ServeOptions {
    fn default() -> Self {
        ServeOptions {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            db: PathBuf::from("mlc.db"),
            token: None,
            concurrent: 1,
            parallelism: None,
            replay_buffer: 4096,
            broadcast_buffer: 1024,
            resume_interrupted: true,
            shutdown_timeout: Duration::from_secs(4),
        }
    }
}

#[derive(Debug, Error)]
pub enum ServeError {
    #[error(
        "refusing to listen on {0} without a token: anyone who can reach it could run campaigns. \
         Give --token (or MLC_TOKEN), or bind 127.0.0.1"
    )]
    TokenRequired(SocketAddr),
    #[error("the token must not be empty")]
    EmptyToken,
    #[error("binding {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("campaign manager: {0}")]
    Campaign(#[from] CampaignError),
    #[error("server: {0}")]
    Io(#[from] std::io::Error),
}

/// A bound server: its address is known before it serves (tests bind port 0).
pub struct Server {
    pub app: Arc<App>,
    listener: TcpListener,
    shutdown_tx: watch::Sender<bool>,
    opts: ServeOptions,
}

/// Check the address rule and the token.
pub fn check_options(opts: &ServeOptions) -> Result<(), ServeError> {
    if opts.token.as_deref().is_some_and(|t| t.trim().is_empty()) {
        return Err(ServeError::EmptyToken);
    }
    if !opts.addr.ip().is_loopback() && opts.token.is_none() {
        return Err(ServeError::TokenRequired(opts.addr));
    }
    Ok(())
}

/// The application state without a listener (for tests through `oneshot`).
pub fn build_app(opts: &ServeOptions) -> Result<(Arc<App>, watch::Sender<bool>), ServeError> {
    check_options(opts)?;
    let hub = Arc::new(Hub::new(opts.replay_buffer, opts.broadcast_buffer));
    let h = hub.clone();
    let sink: EventSink = Arc::new(move |e: &Event| h.publish(e));
    let manager = Manager::new(
        ManagerOptions {
            db: opts.db.clone(),
            concurrent: opts.concurrent.max(1),
            durability: Durability::Normal,
            parallelism: opts.parallelism,
        },
        sink,
    )?;
    let (tx, rx) = watch::channel(false);
    let app = Arc::new(App {
        db: opts.db.clone(),
        stores: super::StorePool::new(&opts.db),
        hub,
        token: opts.token.clone(),
        manager,
        shutdown: rx,
        maps: Default::default(),
        sysid: Default::default(),
        robust: Default::default(),
        figures: Default::default(),
        views: Default::default(),
        simulations: tokio::sync::Semaphore::new(super::routes::figures::SIMULATIONS),
    });
    Ok((app, tx))
}

impl Server {
    /// Build the state, resume interrupted campaigns and bind the address.
    pub async fn bind(opts: ServeOptions) -> Result<Server, ServeError> {
        let (app, shutdown_tx) = build_app(&opts)?;
        let listener = TcpListener::bind(opts.addr)
            .await
            .map_err(|source| ServeError::Bind {
                addr: opts.addr,
                source,
            })?;
        if opts.resume_interrupted {
            let a = app.clone();
            let ids = tokio::task::spawn_blocking(move || -> Result<Vec<i64>, ServeError> {
                // The hub must know each campaign's direction before its first event.
                let store = crate::store::Store::open(&a.db, Durability::Normal)
                    .map_err(CampaignError::from)?;
                for c in store.campaigns().map_err(CampaignError::from)? {
                    if let Ok(cfg) =
                        serde_json::from_str::<crate::campaign::CampaignConfig>(&c.config_json)
                    {
                        a.hub.set_direction(c.id, cfg.goal.is_max());
                    }
                }
                Ok(a.manager.resume_interrupted()?)
            })
            .await
            .map_err(|e| ServeError::Io(std::io::Error::other(e.to_string())))??;
            if !ids.is_empty() {
                tracing::info!(?ids, "resuming interrupted campaigns");
            }
        }
        Ok(Server {
            app,
            listener,
            shutdown_tx,
            opts,
        })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.listener.local_addr()
    }

    /// A handle that starts the shutdown (what Ctrl-C and SIGTERM do).
    pub fn shutdown_handle(&self) -> watch::Sender<bool> {
        self.shutdown_tx.clone()
    }

    /// Serve until `stop` resolves; then stop the campaigns (each commits what it has), end
    /// the event streams and drain the connections.
    pub async fn run(
        self,
        stop: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> Result<(), ServeError> {
        let Server {
            app,
            listener,
            shutdown_tx,
            opts,
        } = self;
        let ticker = {
            let hub = app.hub.clone();
            let mut rx = app.shutdown.clone();
            tokio::spawn(async move {
                let mut t = tokio::time::interval(PROGRESS_INTERVAL);
                loop {
                    tokio::select! {
                        _ = t.tick() => hub.tick(),
                        _ = rx.changed() => return,
                    }
                }
            })
        };
        let router = super::routes::router(app.clone());
        let mut external = shutdown_tx.subscribe();
        let tx = shutdown_tx.clone();
        tokio::spawn(async move {
            tokio::select! {
                _ = stop => {}
                _ = external.wait_for(|s| *s) => {}
            }
            let _ = tx.send(true);
        });
        let mut on_shutdown = shutdown_tx.subscribe();
        let manager = app.manager.clone();
        let timeout = opts.shutdown_timeout;
        let jobs = app.clone();
        let graceful = async move {
            let _ = on_shutdown.wait_for(|s| *s).await;
            tracing::info!("shutting down: stopping campaigns");
            // Science jobs stop at their next run; nothing of theirs is stored.
            jobs.sysid.stop_all();
            jobs.robust.stop_all();
            // Campaign threads commit and stop; their streams see the shutdown flag.
            let _ = tokio::task::spawn_blocking(move || manager.shutdown(timeout)).await;
        };
        let served = axum::serve(listener, router)
            .with_graceful_shutdown(graceful)
            .await;
        ticker.abort();
        served.map_err(ServeError::Io)
    }
}

/// What Ctrl-C or SIGTERM resolve.
pub async fn signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::Router;
    use axum::body::Body;
    use axum::routing::get;
    use http_body_util::BodyExt;
    use tower::ServiceExt;

    /// A panicking handler answers 500 with the error shape, and the server keeps serving.
    #[tokio::test]
    async fn a_panic_is_a_500_with_the_error_shape() {
        let dir = std::env::temp_dir().join(format!("mlc-web-panic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let opts = ServeOptions {
            db: dir.join("mlc.db"),
            ..Default::default()
        };
        let (app, _tx) = build_app(&opts).unwrap();
        let api = Router::new().route(
            "/panic",
            get(|| async {
                if std::hint::black_box(true) {
                    panic!("boom");
                }
                "unreachable"
            }),
        );
        let router = crate::web::routes::layered(api, app);
        let call = |uri: &'static str| {
            let r = router.clone();
            async move {
                let resp = r
                    .oneshot(axum::http::Request::get(uri).body(Body::empty()).unwrap())
                    .await
                    .unwrap();
                let status = resp.status();
                let body = resp.into_body().collect().await.unwrap().to_bytes();
                (
                    status,
                    serde_json::from_slice::<serde_json::Value>(&body).unwrap(),
                )
            }
        };
        let (status, v) = call("/api/v1/panic").await;
        assert_eq!(status, 500);
        assert_eq!(v["error"]["code"], "internal");
        assert!(v["error"]["message"].as_str().unwrap().contains("boom"));
        let (status, v) = call("/healthz").await;
        assert_eq!(status, 200);
        assert_eq!(v["ok"], true);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
