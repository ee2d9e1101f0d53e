//! Server-Sent Events: `/campaigns/{id}/events` (ids are the campaign's sequence numbers) and
//! `/events` (every campaign; ids `"{campaign_id}:{seq}"`). A reconnecting client sends
//! `Last-Event-ID` (or `?last_event_id=`, since `EventSource` cannot set headers on its first
//! connection) and gets exactly what it missed from the hub's buffer, or a `resync` event when
//! that is gone; a client that falls behind the broadcast gets `lagged`. A campaign's stream ends
//! after its `ended`/`failed` event; every stream ends on shutdown. Keep-alive every 15 s.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::State;
use axum::http::HeaderMap;
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use futures_util::Stream;
use serde::Deserialize;
use serde_json::json;
use tokio::sync::broadcast::error::RecvError;
use utoipa::IntoParams;

use crate::campaign::RunState;
use crate::store::CampaignStatus;

use super::read::require_campaign;
use crate::web::App;
use crate::web::error::ApiError;
use crate::web::extract::{ApiPath, ApiQuery};
use crate::web::hub::Item;

pub const KEEP_ALIVE: Duration = Duration::from_secs(15);

#[derive(Clone, Debug, Deserialize, IntoParams)]
pub struct EventsQuery {
    /// Same as the `Last-Event-ID` header (which wins when both are given).
    pub last_event_id: Option<String>,
    /// The bearer token (for `EventSource`, which cannot send headers); checked by the guard.
    #[allow(dead_code)]
    pub token: Option<String>,
}

fn last_event_id(headers: &HeaderMap, q: &EventsQuery) -> Option<String> {
    headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string)
        .or_else(|| q.last_event_id.clone())
        .filter(|s| !s.trim().is_empty())
}

fn sse_of(item: &Item, global: bool) -> SseEvent {
    let id = if global {
        format!("{}:{}", item.campaign_id, item.seq)
    } else {
        item.seq.to_string()
    };
    SseEvent::default()
        .event(item.name.as_str())
        .id(id)
        .data(item.data.as_str())
}

fn notice(name: &str, data: serde_json::Value) -> SseEvent {
    SseEvent::default().event(name).data(data.to_string())
}

type Events = Response;

fn sse(stream: impl Stream<Item = Result<SseEvent, Infallible>> + Send + 'static) -> Events {
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(KEEP_ALIVE))
        .into_response()
}

#[utoipa::path(get, path = "/api/v1/campaigns/{id}/events", params(("id" = i64, Path), EventsQuery),
    responses((status = 200, description = "text/event-stream of started, open_loop_map, references, progress, evaluation_states, generation, ended, failed, lagged, resync"),
              (status = 404, body = crate::web::error::ErrorResponse)))]
pub async fn campaign_events(
    State(app): State<Arc<App>>,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<EventsQuery>,
    headers: HeaderMap,
) -> Result<Events, ApiError> {
    let finished = app
        .store(move |s| require_campaign(s, id).map(|r| r.status == CampaignStatus::Finished))
        .await?;
    let after = match last_event_id(&headers, &q) {
        None => None,
        Some(s) => Some(s.trim().parse::<u64>().map_err(|_| {
            ApiError::field("last_event_id", "a campaign stream's event id is a number")
        })?),
    };
    // Subscribe before reading the buffer: an event published in between is in both, and the
    // sequence filter below drops the second copy.
    let mut rx = app.hub.subscribe();
    let replay = app.hub.replay_campaign(id, after);
    let active = !matches!(app.manager.state(id), RunState::Idle);
    let mut shutdown = app.shutdown.clone();
    let stream = async_stream(move |mut y| async move {
        let mut last = after.unwrap_or(0);
        if replay.resync {
            y.send(notice(
                "resync",
                json!({"campaign_id": id, "reason": "the events after this id are no longer buffered: fetch a snapshot"}),
            ))
            .await;
            last = 0;
        }
        let mut ended = false;
        for item in &replay.items {
            last = item.seq;
            ended = item.terminal;
            y.send(sse_of(item, false)).await;
        }
        // Nothing more will come: the run is over and no thread is behind it (a stopped or
        // failed campaign's stream stays open, a resume feeds it).
        if ended || (!active && (replay.ended || finished)) {
            return;
        }
        if *shutdown.borrow() {
            return;
        }
        // After a resync the client starts over from the live events.
        let skip_below = if replay.resync {
            app.hub.last_seq(id)
        } else {
            last
        };
        let mut last = skip_below;
        loop {
            tokio::select! {
                r = rx.recv() => match r {
                    Ok(item) => {
                        if item.campaign_id != id || item.seq <= last {
                            continue;
                        }
                        last = item.seq;
                        let terminal = item.terminal;
                        y.send(sse_of(&item, false)).await;
                        if terminal {
                            return;
                        }
                    }
                    Err(RecvError::Lagged(n)) => {
                        y.send(notice("lagged", json!({"campaign_id": id, "missed": n, "last_seq": last}))).await;
                    }
                    Err(RecvError::Closed) => return,
                },
                _ = shutdown.changed() => return,
            }
        }
    });
    Ok(sse(stream))
}

#[utoipa::path(get, path = "/api/v1/events", params(EventsQuery),
    responses((status = 200, description = "text/event-stream of every campaign's events, ids \"{campaign_id}:{seq}\"")))]
pub async fn all_events(
    State(app): State<Arc<App>>,
    ApiQuery(q): ApiQuery<EventsQuery>,
    headers: HeaderMap,
) -> Result<Events, ApiError> {
    let after = match last_event_id(&headers, &q) {
        None => None,
        Some(s) => {
            let bad = || {
                ApiError::field(
                    "last_event_id",
                    "an event id of /events is \"{campaign_id}:{seq}\"",
                )
            };
            let (c, n) = s.trim().split_once(':').ok_or_else(bad)?;
            Some((
                c.parse::<i64>().map_err(|_| bad())?,
                n.parse::<u64>().map_err(|_| bad())?,
            ))
        }
    };
    let mut rx = app.hub.subscribe();
    let replay = app.hub.replay_all(after);
    let mut shutdown = app.shutdown.clone();
    let stream = async_stream(move |mut y| async move {
        if replay.resync {
            y.send(notice("resync", json!({"reason": "the events after this id are no longer buffered: fetch a snapshot"}))).await;
        }
        let mut last_g = 0;
        for item in &replay.items {
            last_g = item.gseq;
            y.send(sse_of(item, true)).await;
        }
        if *shutdown.borrow() {
            return;
        }
        loop {
            tokio::select! {
                r = rx.recv() => match r {
                    Ok(item) => {
                        if item.gseq <= last_g {
                            continue;
                        }
                        last_g = item.gseq;
                        y.send(sse_of(&item, true)).await;
                    }
                    Err(RecvError::Lagged(n)) => {
                        y.send(notice("lagged", json!({"missed": n}))).await;
                    }
                    Err(RecvError::Closed) => return,
                },
                _ = shutdown.changed() => return,
            }
        }
    });
    Ok(sse(stream))
}

/// A tiny generator: the body gets a sender and pushes events; the stream yields them. A
/// bounded channel of one, so the producer runs only as fast as the client reads.
pub struct Yielder(tokio::sync::mpsc::Sender<SseEvent>);

impl Yielder {
    async fn send(&mut self, e: SseEvent) {
        // The client is gone when this fails; the producer ends at its next select.
        let _ = self.0.send(e).await;
    }
}

fn async_stream<F, Fut>(body: F) -> impl Stream<Item = Result<SseEvent, Infallible>> + Send
where
    F: FnOnce(Yielder) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(1);
    let fut = body(Yielder(tx));
    let task = tokio::spawn(fut);
    let guard = AbortOnDrop(task);
    futures_util::stream::unfold((rx, guard), |(mut rx, g)| async move {
        rx.recv().await.map(|e| (Ok(e), (rx, g)))
    })
}

/// Ends the producer task when the client's stream is dropped.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}
