//! The event hub between running campaigns and SSE clients. The campaign's thread calls
//! [`Hub::publish`] for every event; it takes one short lock, never waits for a client, and
//! returns: events get a per-campaign sequence number, go into a bounded ring buffer per
//! campaign (for `Last-Event-ID` replay) and into one tokio broadcast (a client that falls
//! behind it is told `lagged`). Evaluation events are coalesced into `progress` events, at most
//! one per [`PROGRESS_INTERVAL`]; every other event (start, map, references, generation, end,
//! failure) is published as it comes and never dropped from the ring before older ones.
//! Evaluation states (a cluster's queued / running / lost) are folded into the campaign's
//! in-flight table and go out as one `evaluation_states` snapshot per [`PROGRESS_INTERVAL`] at
//! most (its counts and its rows), so a generation of thousands of queued tasks is a few events.
//!
//! It must never block the publisher on I/O or on a client, and never depend on a request.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tokio::sync::broadcast;

use crate::campaign::in_flight::InFlight;
use crate::campaign::{Event, EventKind};

/// Shortest time between two progress events of one campaign (the contract's 10 per second).
pub const PROGRESS_INTERVAL: Duration = Duration::from_millis(100);
/// Evaluation events carried by one progress event (the newest ones).
pub const PROGRESS_LAST: usize = 32;
/// Rows of in-flight evaluations carried by one `evaluation_states` event (the first by key).
pub const FLIGHT_ROWS: usize = 200;

/// One event as it goes out on the wire.
#[derive(Debug)]
pub struct Item {
    pub campaign_id: i64,
    /// Per-campaign sequence number, from 1 (the SSE `id`).
    pub seq: u64,
    /// Order across campaigns, for the all-campaigns stream's replay.
    pub gseq: u64,
    /// The SSE `event:` name.
    pub name: String,
    /// The JSON `data:` (the event with `campaign_id` and `seq`).
    pub data: String,
    /// `ended` or `failed`: the campaign's run is over.
    pub terminal: bool,
}

/// What a reconnecting client gets before the live events.
#[derive(Debug, Default)]
pub struct Replay {
    pub items: Vec<Arc<Item>>,
    /// The client asked for events no longer in the buffer (or from another server run): it
    /// must fetch a snapshot.
    pub resync: bool,
    /// The newest buffered event of the campaign is an end: nothing more will come until a
    /// resume.
    pub ended: bool,
}

#[derive(Debug, Default)]
struct Progress {
    committed: u64,
    expected: u64,
    /// Evaluations measured (not replayed) in this run.
    measured: u64,
    started: Option<Instant>,
    generation: u32,
    best_j: Option<f64>,
    pending: VecDeque<Value>,
    pending_count: u64,
    last_emit: Option<Instant>,
}

#[derive(Debug, Default)]
struct CampaignStream {
    seq: u64,
    ring: VecDeque<Arc<Item>>,
    ended: bool,
    /// Larger J is better (for `best_j_so_far`); unknown until told.
    is_max: Option<bool>,
    progress: Progress,
    flight: InFlight,
    /// The in-flight table changed since its last snapshot went out.
    flight_dirty: bool,
    flight_emit: Option<Instant>,
}

#[derive(Debug, Default)]
struct State {
    campaigns: HashMap<i64, CampaignStream>,
    gseq: u64,
}

pub struct Hub {
    state: Mutex<State>,
    tx: broadcast::Sender<Arc<Item>>,
    ring_capacity: usize,
}

impl Hub {
    /// `ring_capacity` events are kept per campaign for replay; a client more than
    /// `broadcast_capacity` events behind the newest is lagged.
    pub fn new(ring_capacity: usize, broadcast_capacity: usize) -> Hub {
        let (tx, _) = broadcast::channel(broadcast_capacity.max(1));
        Hub {
            state: Mutex::new(State::default()),
            tx,
            ring_capacity: ring_capacity.max(1),
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A poisoned lock still holds consistent data (every update is a few assignments).
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Arc<Item>> {
        self.tx.subscribe()
    }

    /// Tell the hub which way J improves for a campaign (for `best_j_so_far`).
    pub fn set_direction(&self, campaign_id: i64, is_max: bool) {
        self.lock().campaigns.entry(campaign_id).or_default().is_max = Some(is_max);
    }

    /// Drop a deleted campaign's buffer.
    pub fn forget(&self, campaign_id: i64) {
        self.lock().campaigns.remove(&campaign_id);
    }

    /// Publish one campaign event: its evaluation states are folded into the in-flight table
    /// (sent as coalesced `evaluation_states` snapshots); everything else as
    /// [`Hub::publish_value`].
    pub fn publish(&self, e: &Event) {
        let state = matches!(e.kind, EventKind::EvaluationState { .. });
        let now = Instant::now();
        {
            let mut st = self.lock();
            let c = st.campaigns.entry(e.campaign_id).or_default();
            if c.flight.observe(&e.kind) {
                c.flight_dirty = true;
            }
            let due = c
                .flight_emit
                .is_none_or(|t| now.duration_since(t) >= PROGRESS_INTERVAL);
            // A run's end goes out after the snapshot that empties the table.
            if c.flight_dirty && (due || e.kind.is_last()) {
                Self::flush_flight(&mut st, &self.tx, self.ring_capacity, e.campaign_id, now);
            }
        }
        if state {
            return;
        }
        // Serialising an event cannot fail (plain fields); if it ever did, the event is
        // dropped rather than the campaign thread stopped.
        if let Ok(v) = serde_json::to_value(e) {
            self.publish_value(e.campaign_id, v);
        }
    }

    /// Publish one event given as its JSON (`{"event": name, "campaign_id", ...}`).
    pub fn publish_value(&self, campaign_id: i64, mut value: Value) {
        let name = value
            .get("event")
            .and_then(Value::as_str)
            .unwrap_or("event")
            .to_string();
        let now = Instant::now();
        let mut st = self.lock();
        let c = st.campaigns.entry(campaign_id).or_default();
        let p = &mut c.progress;
        match name.as_str() {
            "evaluation" => {
                let replayed = value["replayed"].as_bool().unwrap_or(false);
                if !replayed {
                    p.measured += 1;
                }
                if let Some(g) = value["generation"].as_u64() {
                    p.generation = g as u32;
                }
                let bad = value["bad"].as_bool().unwrap_or(false);
                if let (Some(j), false, Some(is_max)) = (value["j"].as_f64(), bad, c.is_max)
                    && j.is_finite()
                {
                    let better = p.best_j.is_none_or(|b| if is_max { j > b } else { j < b });
                    if better {
                        p.best_j = Some(j);
                    }
                }
                if let Some(o) = value.as_object_mut() {
                    o.remove("event");
                    o.remove("campaign_id");
                }
                p.pending.push_back(value);
                if p.pending.len() > PROGRESS_LAST {
                    p.pending.pop_front();
                }
                p.pending_count += 1;
                let due = p
                    .last_emit
                    .is_none_or(|t| now.duration_since(t) >= PROGRESS_INTERVAL);
                if due {
                    Self::flush_progress(&mut st, &self.tx, self.ring_capacity, campaign_id, now);
                }
                return;
            }
            "started" => {
                *p = Progress {
                    committed: value["committed"].as_u64().unwrap_or(0),
                    expected: value["expected"].as_u64().unwrap_or(0),
                    started: Some(now),
                    ..Progress::default()
                };
                c.ended = false;
            }
            "generation" => {
                if let Some(g) = value["generation"].as_u64() {
                    p.generation = g as u32;
                }
                if let Some(j) = value["best_j"].as_f64()
                    && j.is_finite()
                {
                    p.best_j = Some(j);
                }
            }
            _ => {}
        }
        // An event that is never coalesced goes after the progress it follows.
        Self::flush_progress(&mut st, &self.tx, self.ring_capacity, campaign_id, now);
        let terminal = matches!(name.as_str(), "ended" | "failed");
        Self::emit(
            &mut st,
            &self.tx,
            self.ring_capacity,
            campaign_id,
            name,
            value,
            terminal,
        );
    }

    /// Emit the progress events and in-flight snapshots that waited for the interval (called
    /// by a ticker).
    pub fn tick(&self) {
        let now = Instant::now();
        let mut st = self.lock();
        let due =
            |last: Option<Instant>| last.is_none_or(|t| now.duration_since(t) >= PROGRESS_INTERVAL);
        let mut progress = Vec::new();
        let mut flight = Vec::new();
        for (&id, c) in &st.campaigns {
            if c.progress.pending_count > 0 && due(c.progress.last_emit) {
                progress.push(id);
            }
            if c.flight_dirty && due(c.flight_emit) {
                flight.push(id);
            }
        }
        for id in progress {
            Self::flush_progress(&mut st, &self.tx, self.ring_capacity, id, now);
        }
        for id in flight {
            Self::flush_flight(&mut st, &self.tx, self.ring_capacity, id, now);
        }
    }

    /// Emit the campaign's in-flight snapshot: counts and rows.
    fn flush_flight(
        st: &mut State,
        tx: &broadcast::Sender<Arc<Item>>,
        ring: usize,
        id: i64,
        now: Instant,
    ) {
        let Some(c) = st.campaigns.get_mut(&id) else {
            return;
        };
        let value = json!({
            "event": "evaluation_states",
            "campaign_id": id,
            "summary": c.flight.summary(),
            "in_flight": c.flight.rows(FLIGHT_ROWS),
        });
        c.flight_dirty = false;
        c.flight_emit = Some(now);
        Self::emit(st, tx, ring, id, "evaluation_states".into(), value, false);
    }

    fn flush_progress(
        st: &mut State,
        tx: &broadcast::Sender<Arc<Item>>,
        ring: usize,
        id: i64,
        now: Instant,
    ) {
        let Some(c) = st.campaigns.get_mut(&id) else {
            return;
        };
        let p = &mut c.progress;
        if p.pending_count == 0 {
            return;
        }
        let evaluations = p.committed + p.measured;
        let secs = p
            .started
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        let rate = if secs > 0.0 && p.measured > 0 {
            p.measured as f64 / secs
        } else {
            0.0
        };
        let eta = (rate > 0.0).then(|| p.expected.saturating_sub(evaluations) as f64 / rate);
        let value = json!({
            "event": "progress",
            "campaign_id": id,
            "generation": p.generation,
            "evaluations": evaluations,
            "expected": p.expected,
            "best_j_so_far": p.best_j,
            "rate": rate,
            "eta_s": eta,
            "coalesced": p.pending_count,
            "last": p.pending.drain(..).collect::<Vec<_>>(),
        });
        p.pending_count = 0;
        p.last_emit = Some(now);
        Self::emit(st, tx, ring, id, "progress".into(), value, false);
    }

    fn emit(
        st: &mut State,
        tx: &broadcast::Sender<Arc<Item>>,
        ring: usize,
        id: i64,
        name: String,
        mut value: Value,
        terminal: bool,
    ) {
        st.gseq += 1;
        let gseq = st.gseq;
        let c = st.campaigns.entry(id).or_default();
        c.seq += 1;
        if let Some(o) = value.as_object_mut() {
            o.insert("seq".into(), json!(c.seq));
            o.insert("campaign_id".into(), json!(id));
        }
        let item = Arc::new(Item {
            campaign_id: id,
            seq: c.seq,
            gseq,
            name,
            data: value.to_string(),
            terminal,
        });
        c.ended = terminal;
        c.ring.push_back(item.clone());
        while c.ring.len() > ring {
            c.ring.pop_front();
        }
        // No receiver is not an error: nobody is watching.
        let _ = tx.send(item);
    }

    /// The buffered events of one campaign after sequence number `after` (`None`: none, the
    /// client follows from now).
    pub fn replay_campaign(&self, id: i64, after: Option<u64>) -> Replay {
        let st = self.lock();
        let Some(c) = st.campaigns.get(&id) else {
            // Nothing was published since this server started: an id from an earlier run
            // cannot be honoured.
            return Replay {
                resync: after.is_some_and(|a| a > 0),
                ..Replay::default()
            };
        };
        let mut r = Replay {
            ended: c.ended,
            ..Replay::default()
        };
        let Some(after) = after else {
            return r;
        };
        let oldest = c.ring.front().map_or(c.seq + 1, |i| i.seq);
        if after > c.seq || after + 1 < oldest {
            r.resync = true;
            return r;
        }
        r.items = c.ring.iter().filter(|i| i.seq > after).cloned().collect();
        r
    }

    /// The buffered events of every campaign published after event `(campaign, seq)`.
    pub fn replay_all(&self, after: Option<(i64, u64)>) -> Replay {
        let st = self.lock();
        let Some((cid, seq)) = after else {
            return Replay::default();
        };
        let Some(g) = st
            .campaigns
            .get(&cid)
            .and_then(|c| c.ring.iter().find(|i| i.seq == seq))
            .map(|i| i.gseq)
        else {
            return Replay {
                resync: true,
                ..Replay::default()
            };
        };
        let mut items: Vec<Arc<Item>> = st
            .campaigns
            .values()
            .flat_map(|c| c.ring.iter().filter(|i| i.gseq > g).cloned())
            .collect();
        items.sort_by_key(|i| i.gseq);
        // A ring that dropped events and whose oldest kept one is newer than the client's may
        // have dropped something the client did not see (conservatively: resync).
        let lost = st
            .campaigns
            .values()
            .any(|c| c.ring.front().is_some_and(|f| f.seq > 1 && f.gseq > g));
        Replay {
            items,
            resync: lost,
            ended: false,
        }
    }

    /// Newest sequence number of a campaign (0 before its first event).
    pub fn last_seq(&self, id: i64) -> u64 {
        self.lock().campaigns.get(&id).map_or(0, |c| c.seq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(name: &str, extra: Value) -> Value {
        let mut v = json!({"event": name, "campaign_id": 1});
        if let (Some(o), Some(e)) = (v.as_object_mut(), extra.as_object()) {
            for (k, x) in e {
                o.insert(k.clone(), x.clone());
            }
        }
        v
    }

    fn evaluation(g: u32, slot: u32, j: f64) -> Value {
        ev(
            "evaluation",
            json!({"generation": g, "slot": slot, "repetition": 0, "individual": "00",
                   "j": j, "cost": j, "bad": false, "replayed": false}),
        )
    }

    #[test]
    fn evaluations_are_coalesced_and_others_never() {
        let hub = Hub::new(1000, 1000);
        let mut rx = hub.subscribe();
        hub.set_direction(1, true);
        hub.publish_value(
            1,
            ev(
                "started",
                json!({"committed": 0, "expected": 100, "resumed": false}),
            ),
        );
        for s in 0..50 {
            hub.publish_value(1, evaluation(1, s, f64::from(s)));
        }
        hub.publish_value(
            1,
            ev("generation", json!({"generation": 1, "best_j": 49.0})),
        );
        hub.publish_value(1, ev("ended", json!({"reason": {"kind": "finished"}})));
        let mut names = Vec::new();
        let mut seqs = Vec::new();
        let mut counted = 0;
        while let Ok(i) = rx.try_recv() {
            names.push(i.name.clone());
            seqs.push(i.seq);
            if i.name == "progress" {
                let v: Value = serde_json::from_str(&i.data).unwrap();
                counted += v["coalesced"].as_u64().unwrap();
                assert!(v["last"].as_array().unwrap().len() <= PROGRESS_LAST);
                assert_eq!(v["expected"], 100);
            }
        }
        // The first evaluation goes out at once, the other 49 wait for the interval and are
        // flushed before the generation event.
        assert_eq!(
            names,
            ["started", "progress", "progress", "generation", "ended"]
        );
        assert_eq!(counted, 50);
        assert_eq!(seqs, [1, 2, 3, 4, 5]);
        let r = hub.replay_campaign(1, Some(2));
        assert_eq!(r.items.iter().map(|i| i.seq).collect::<Vec<_>>(), [3, 4, 5]);
        assert!(r.ended && !r.resync);
        assert!(hub.replay_campaign(1, Some(99)).resync);
    }

    #[test]
    fn evaluation_states_go_out_as_coalesced_snapshots() {
        use crate::campaign::event::EvaluationState;
        let hub = Hub::new(1000, 1000);
        let mut rx = hub.subscribe();
        let event = |kind| Event {
            campaign_id: 1,
            kind,
        };
        let state = |slot, attempt, state| {
            event(EventKind::EvaluationState {
                generation: 1,
                slot: Some(slot),
                repetition: Some(0),
                reference_run: None,
                attempt,
                state,
            })
        };
        for slot in 0..100 {
            hub.publish(&state(
                slot,
                1,
                EvaluationState::Queued {
                    job: format!("5_{}", slot / 10),
                    reason: "Priority".into(),
                },
            ));
        }
        hub.publish(&state(
            3,
            2,
            EvaluationState::Running {
                job: "6_0".into(),
                node: "n7".into(),
            },
        ));
        // The first state goes out at once; the rest wait for the interval (or a tick).
        let first: Vec<Arc<Item>> = std::iter::from_fn(|| rx.try_recv().ok()).collect();
        assert_eq!(first.len(), 1);
        assert_eq!(first[0].name, "evaluation_states");
        std::thread::sleep(PROGRESS_INTERVAL);
        hub.tick();
        let i = rx.try_recv().unwrap();
        assert_eq!(i.name, "evaluation_states");
        let v: Value = serde_json::from_str(&i.data).unwrap();
        assert_eq!(v["summary"]["queued"], 99);
        assert_eq!(v["summary"]["running"], 1);
        assert_eq!(v["summary"]["retried"], 1);
        assert_eq!(v["summary"]["nodes"]["n7"], 1);
        assert_eq!(v["in_flight"][3]["node"], "n7");
        assert_eq!(v["in_flight"].as_array().unwrap().len(), 100);
        assert!(rx.try_recv().is_err());
        // The end of the run empties the table, and its snapshot goes out before `ended`.
        hub.publish(&event(EventKind::Ended {
            reason: crate::campaign::EndReason::Finished,
        }));
        let names: Vec<String> = std::iter::from_fn(|| rx.try_recv().ok())
            .map(|i| i.name.clone())
            .collect();
        assert_eq!(names, ["evaluation_states", "ended"]);
    }

    #[test]
    fn the_ring_is_bounded_and_old_ids_resync() {
        let hub = Hub::new(4, 8);
        for g in 1..=10 {
            hub.publish_value(1, ev("generation", json!({"generation": g, "best_j": 1.0})));
        }
        let r = hub.replay_campaign(1, Some(6));
        assert_eq!(
            r.items.iter().map(|i| i.seq).collect::<Vec<_>>(),
            [7, 8, 9, 10]
        );
        assert!(!r.resync);
        assert!(hub.replay_campaign(1, Some(5)).resync);
        assert!(hub.replay_campaign(1, None).items.is_empty());
        // Across campaigns, in publication order.
        hub.publish_value(2, ev("generation", json!({"generation": 1})));
        hub.publish_value(1, ev("generation", json!({"generation": 11})));
        let r = hub.replay_all(Some((1, 10)));
        assert_eq!(
            r.items
                .iter()
                .map(|i| (i.campaign_id, i.seq))
                .collect::<Vec<_>>(),
            [(2, 1), (1, 11)]
        );
        assert!(hub.replay_all(Some((1, 2))).resync);
    }

    #[test]
    fn tick_flushes_waiting_progress() {
        let hub = Hub::new(100, 100);
        let mut rx = hub.subscribe();
        hub.publish_value(1, evaluation(1, 0, 1.0));
        hub.publish_value(1, evaluation(1, 1, 2.0));
        assert_eq!(rx.try_recv().unwrap().name, "progress");
        assert!(rx.try_recv().is_err(), "the second waits for the interval");
        std::thread::sleep(PROGRESS_INTERVAL);
        hub.tick();
        let i = rx.try_recv().unwrap();
        assert_eq!(i.name, "progress");
        assert!(i.data.contains("\"coalesced\":1"));
    }
}
