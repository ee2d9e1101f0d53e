//! `mlc serve`: the REST API, live event streams and the dashboard over one SQLite database.
//! Loopback by default; any other address needs a token. Prints where to open the page.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use mlc::web::{ServeOptions, Server};

#[derive(Args, Debug)]
pub struct ServeArgs {
    /// Address to listen on. Anything but loopback requires --token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub addr: SocketAddr,
    /// The campaign database (created if missing).
    #[arg(long, default_value = "mlc.db")]
    pub db: PathBuf,
    /// Bearer token every /api request must carry (or set MLC_TOKEN).
    #[arg(long)]
    pub token: Option<String>,
    /// Campaigns running at once (one campaign already uses every core).
    #[arg(long, default_value_t = 1)]
    pub concurrent: usize,
    /// Worker threads per campaign (default: the campaign's config).
    #[arg(long)]
    pub parallelism: Option<usize>,
}

pub fn run(args: ServeArgs) -> Result<()> {
    // The environment keeps the token out of the process list.
    let token = args
        .token
        .clone()
        .or_else(|| std::env::var("MLC_TOKEN").ok().filter(|t| !t.is_empty()));
    let opts = ServeOptions {
        addr: args.addr,
        db: args.db.clone(),
        token: token.clone(),
        concurrent: args.concurrent,
        parallelism: args.parallelism,
        ..ServeOptions::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let token = opts.token.clone();
    rt.block_on(async move {
        let server = Server::bind(opts).await?;
        let addr = server.local_addr()?;
        let host = if addr.ip().is_unspecified() {
            format!("127.0.0.1:{}", addr.port())
        } else {
            addr.to_string()
        };
        println!("mlc serve: database {}", args.db.display());
        if token.is_some() {
            println!(
                "open http://{host}/#token=<your token>  (API: Authorization: Bearer <token>)"
            );
        } else {
            println!("open http://{host}/");
        }
        println!("API http://{host}/api/v1 (OpenAPI: /api/v1/openapi.json); Ctrl-C stops");
        server.run(mlc::web::server::signal()).await?;
        println!("mlc serve: stopped");
        anyhow::Ok(())
    })
}
