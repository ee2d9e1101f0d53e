//! `/campaigns/{id}/export?format=json|csv`, streamed: a blocking thread walks the store's
//! evaluations one row at a time and hands the bytes over a small bounded channel to the
//! response body, so a 100 000-evaluation campaign is never held in memory and a slow client
//! slows the walk instead of growing a buffer. The CSV is the store's own (`mlc export` writes
//! the same bytes); the JSON has the keys of the store's JSON export.

use std::io::Write;
use std::sync::Arc;

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use tokio::sync::mpsc;

use crate::store::{Store, StoreError};

use super::dto::ExportQuery;
use super::read::require_campaign;
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{ApiPath, ApiQuery};

const CHUNK: usize = 64 * 1024;

/// `Write` into the response body, a chunk at a time; fails once the client is gone.
struct ChannelWriter {
    tx: mpsc::Sender<Result<Bytes, std::io::Error>>,
    buf: Vec<u8>,
}

impl ChannelWriter {
    fn send(&mut self) -> std::io::Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = Bytes::from(std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK)));
        self.tx
            .blocking_send(Ok(chunk))
            .map_err(|_| std::io::Error::new(std::io::ErrorKind::BrokenPipe, "client gone"))
    }
}

impl Write for ChannelWriter {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(data);
        if self.buf.len() >= CHUNK {
            self.send()?;
        }
        Ok(data.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.send()
    }
}

fn write_json(store: &Store, id: i64, out: &mut ChannelWriter) -> Result<(), StoreError> {
    let c = store.campaign(id)?.ok_or(StoreError::NoCampaign(id))?;
    let config: serde_json::Value =
        serde_json::from_str(&c.config_json).unwrap_or(serde_json::Value::Null);
    out.write_all(b"{\"campaign\":")?;
    serde_json::to_writer(&mut *out, &c)?;
    out.write_all(b",\"config\":")?;
    serde_json::to_writer(&mut *out, &config)?;
    out.write_all(b",\"individuals\":")?;
    serde_json::to_writer(&mut *out, &store.individuals(id)?)?;
    out.write_all(b",\"evaluations\":[")?;
    let mut first = true;
    store.for_each_evaluation(id, &mut |e| {
        if !first {
            out.write_all(b",")?;
        }
        first = false;
        serde_json::to_writer(&mut *out, e)?;
        Ok(())
    })?;
    out.write_all(b"],\"generations\":")?;
    serde_json::to_writer(&mut *out, &store.generations(id)?)?;
    out.write_all(b",\"reference_runs\":")?;
    serde_json::to_writer(&mut *out, &store.reference_runs(id)?)?;
    out.write_all(b",\"open_loop_map\":")?;
    serde_json::to_writer(&mut *out, &store.open_loop_map(id)?)?;
    out.write_all(b"}\n")?;
    Ok(())
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/export", params(("id" = i64, Path), ExportQuery),
    responses((status = 200, description = "the campaign as JSON or CSV (one line per evaluation), streamed"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn export(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<ExportQuery>,
) -> Result<Response, ApiError> {
    let csv = match q.format.as_deref().unwrap_or("json") {
        "json" => false,
        "csv" => true,
        other => {
            return Err(ApiError::field(
                "format",
                format!("must be json or csv, got {other:?}"),
            ));
        }
    };
    // 404 before the stream starts (after it, a status can no longer change).
    app.store(move |s| require_campaign(s, id).map(|_| ()))
        .await?;
    let store = app.open_store()?;
    let (tx, rx) = mpsc::channel(4);
    tokio::task::spawn_blocking(move || {
        let mut out = ChannelWriter {
            tx: tx.clone(),
            buf: Vec::with_capacity(CHUNK),
        };
        let r = if csv {
            store.export_csv(id, &mut out)
        } else {
            write_json(&store, id, &mut out)
        };
        let r = r.and_then(|()| out.flush().map_err(StoreError::from));
        if let Err(e) = r {
            // The status line is gone; cutting the body short tells the client it is
            // incomplete. A client that went away is not worth a log line.
            if !matches!(&e, StoreError::Io(io) if io.kind() == std::io::ErrorKind::BrokenPipe) {
                tracing::error!(campaign = id, error = %e, "export failed");
            }
            let _ = tx.blocking_send(Err(std::io::Error::other(e.to_string())));
        }
    });
    let stream = tokio_stream::wrappers::ReceiverStream::new(rx);
    let (ctype, ext) = if csv {
        ("text/csv; charset=utf-8", "csv")
    } else {
        ("application/json", "json")
    };
    Ok((
        [
            (header::CONTENT_TYPE, ctype.to_string()),
            (
                header::CONTENT_DISPOSITION,
                format!("attachment; filename=\"campaign-{id}.{ext}\""),
            ),
        ],
        Body::from_stream(stream),
    )
        .into_response())
}
