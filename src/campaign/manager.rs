//! The campaign manager: what the server and `mlc run` drive campaigns through. A queue with a
//! fixed number of campaigns running at once (default 1: one campaign already uses every
//! core); each runs [`run`] on its own std thread with its own store connection. Submit,
//! stop (at the next evaluation boundary, everything committed), resume, delete, live
//! progress, and a shutdown that leaves interrupted campaigns to be resumed by the next start.
//! Events go to one [`EventSink`], called on the campaign's thread. It never spawns an async
//! runtime and never waits on a client: a caller's thread only ever takes short locks here.

use std::collections::{HashMap, HashSet, VecDeque};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde::Serialize;

use crate::store::{CampaignStatus, Durability, Store, StoreError};

use super::CampaignError;
use super::config::CampaignConfig;
use super::event::{EndReason, Event, EventKind};
use super::in_flight::{FlightRow, FlightSummary, InFlight};
use super::run::{RunOptions, create, run};

/// A sink call longer than this is logged: the campaign waited for it.
const SLOW_SINK: Duration = Duration::from_millis(20);

/// How a [`Manager`] runs its campaigns.
#[derive(Clone, Debug)]
pub struct ManagerOptions {
    /// The SQLite database (every campaign thread opens its own connection to it).
    pub db: PathBuf,
    /// Campaigns running at once; 0 counts as 1.
    pub concurrent: usize,
    pub durability: Durability,
    /// Worker threads per campaign instead of each stored config's (changes no result).
    pub parallelism: Option<usize>,
}

impl ManagerOptions {
    /// One campaign at a time on `db`, normal durability, each config's own parallelism.
    pub fn new(db: impl Into<PathBuf>) -> ManagerOptions {
        ManagerOptions {
            db: db.into(),
            concurrent: 1,
            durability: Durability::Normal,
            parallelism: None,
        }
    }
}

/// Called on the campaign's own thread for every event of every campaign. It must return at
/// once (push into a channel or a ring buffer): the campaign waits while it runs. A panic in it
/// is caught and logged; the campaign goes on.
pub type EventSink = Arc<dyn Fn(&Event) + Send + Sync>;

/// Where a campaign is in the manager (the store's status says the rest when `Idle`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum RunState {
    /// Waiting for a free slot; position 0 runs next.
    Queued {
        position: usize,
    },
    Running,
    Idle,
}

/// Live progress of a running campaign.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Progress {
    pub campaign_id: i64,
    /// The generation being worked on (0 before the first one's references), of `generations`.
    pub generation: u32,
    pub generations: usize,
    /// Generations complete.
    pub completed: u32,
    /// Evaluations done: committed before this run plus measured in it.
    pub evaluations: u64,
    /// Evaluations of the whole campaign if it runs to N_g (an upper bound: a stop rule or
    /// fewer good individuals to re-evaluate end it sooner).
    pub expected: u64,
    /// When this run started (Unix ms) and how long ago.
    pub started_ms: i64,
    pub elapsed_s: f64,
    /// Evaluations per second measured in this run, from its start (after the open-loop map,
    /// when one was measured) to now, replayed evaluations excluded; `None` before the first.
    pub rate: Option<f64>,
    /// Seconds left at that rate for the evaluations still expected.
    pub eta_s: Option<f64>,
    /// The best J of the last complete generation.
    pub best_j: Option<f64>,
    /// The evaluations in flight, when the evaluator reports where they are (a cluster).
    pub in_flight: Option<FlightSummary>,
}

/// The manager: cheap to clone (one `Arc`), shared by every handler and thread.
#[derive(Clone)]
pub struct Manager {
    inner: Arc<Inner>,
}

struct Inner {
    opts: ManagerOptions,
    sink: EventSink,
    /// The manager's own connection, for creating, stopping and deleting (never a run's).
    store: Mutex<Store>,
    /// Lock order: `state`, then `store`. The sink is never called under either.
    state: Mutex<State>,
    /// Notified whenever a campaign thread has ended (its last event delivered).
    ended: Condvar,
}

#[derive(Default)]
struct State {
    queue: VecDeque<i64>,
    running: HashMap<i64, Slot>,
    /// Being deleted right now.
    deleting: HashSet<i64>,
    /// Campaign threads alive (a thread leaves `running` before it delivers its last event,
    /// and is counted here until it has).
    threads: usize,
    /// Shut down: nothing is queued or started any more.
    closed: bool,
}

#[derive(Clone)]
struct Slot {
    stop: Arc<AtomicBool>,
    interrupt: Arc<AtomicBool>,
    live: Arc<Mutex<Live>>,
}

/// What the events of a run tell about its progress.
struct Live {
    generation: u32,
    generations: usize,
    completed: u32,
    committed: u64,
    fresh: u64,
    expected: u64,
    started: Instant,
    started_ms: i64,
    /// Start of the rate's window.
    clock: Instant,
    best_j: Option<f64>,
    flight: InFlight,
}

impl Live {
    fn new() -> Live {
        let now = Instant::now();
        Live {
            generation: 0,
            generations: 0,
            completed: 0,
            committed: 0,
            fresh: 0,
            expected: 0,
            started: now,
            started_ms: unix_ms(),
            clock: now,
            best_j: None,
            flight: InFlight::default(),
        }
    }

    fn observe(&mut self, k: &EventKind) {
        self.flight.observe(k);
        match k {
            EventKind::Started {
                committed,
                expected,
                generations,
                ..
            } => {
                self.committed = *committed;
                self.expected = *expected;
                self.generations = *generations;
                self.clock = Instant::now();
            }
            // A measured map is a one-off cost: the rate of the evaluations starts after it.
            EventKind::OpenLoopMap { measured: true, .. } if self.fresh == 0 => {
                self.clock = Instant::now();
            }
            EventKind::References { generation, .. } => self.generation = *generation,
            EventKind::Evaluation {
                generation,
                replayed,
                ..
            } => {
                self.generation = *generation;
                if !replayed {
                    self.fresh += 1;
                }
            }
            EventKind::Generation {
                generation, best_j, ..
            } => {
                self.completed = *generation;
                self.best_j = best_j.is_finite().then_some(*best_j);
            }
            _ => {}
        }
    }

    fn progress(&self, campaign_id: i64) -> Progress {
        let evaluations = self.committed + self.fresh;
        let window = self.clock.elapsed().as_secs_f64();
        let rate = (self.fresh > 0 && window > 0.0).then(|| self.fresh as f64 / window);
        Progress {
            campaign_id,
            generation: self.generation,
            generations: self.generations,
            completed: self.completed,
            evaluations,
            expected: self.expected,
            started_ms: self.started_ms,
            elapsed_s: self.started.elapsed().as_secs_f64(),
            rate,
            eta_s: rate.map(|r| self.expected.saturating_sub(evaluations) as f64 / r),
            best_j: self.best_j,
            in_flight: self.flight.reporting().then(|| self.flight.summary()),
        }
    }
}

fn unix_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// A poisoned lock (a panic while it was held) still guards consistent data here: every
/// critical section is a few assignments.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn store_error(e: StoreError) -> CampaignError {
    match e {
        StoreError::NoCampaign(id) => CampaignError::NoCampaign(id),
        e => CampaignError::Store(e),
    }
}

impl Inner {
    fn deliver(&self, e: &Event) {
        let t0 = Instant::now();
        if catch_unwind(AssertUnwindSafe(|| (self.sink)(e))).is_err() {
            tracing::error!(
                campaign = e.campaign_id,
                event = e.kind.name(),
                "the event sink panicked"
            );
        }
        // The campaign waited all that time: say so, a sink must return at once.
        let took = t0.elapsed();
        if took > SLOW_SINK {
            tracing::warn!(
                campaign = e.campaign_id,
                event = e.kind.name(),
                ms = took.as_secs_f64() * 1e3,
                "the event sink blocked the campaign"
            );
        }
    }

    /// Start queued campaigns while slots are free. Returns the events of campaigns that could
    /// not start (no thread), to deliver once the locks are released.
    fn pump(self: &Arc<Inner>, st: &mut State) -> Vec<Event> {
        let mut failed = Vec::new();
        while !st.closed && st.running.len() < self.opts.concurrent.max(1) {
            let Some(id) = st.queue.pop_front() else {
                break;
            };
            let slot = Slot {
                stop: Arc::new(AtomicBool::new(false)),
                interrupt: Arc::new(AtomicBool::new(false)),
                live: Arc::new(Mutex::new(Live::new())),
            };
            let (inner, s) = (self.clone(), slot.clone());
            let spawned = std::thread::Builder::new()
                .name(format!("campaign-{id}"))
                .spawn(move || inner.campaign_thread(id, s));
            match spawned {
                Ok(_) => {
                    st.running.insert(id, slot);
                    st.threads += 1;
                }
                Err(e) => {
                    let error = format!("cannot start the campaign's thread: {e}");
                    let _ = lock(&self.store).set_status(id, CampaignStatus::Failed, Some(&error));
                    failed.push(Event {
                        campaign_id: id,
                        kind: EventKind::Failed { error },
                    });
                }
            }
        }
        failed
    }

    fn campaign_thread(self: Arc<Inner>, id: i64, slot: Slot) {
        // The last event (ended / failed) is held back until the manager no longer counts the
        // campaign as running, so whoever reacts to it can resume or delete it at once.
        let mut last: Option<Event> = None;
        let result = Store::open(&self.opts.db, self.opts.durability)
            .map_err(CampaignError::Store)
            .and_then(|mut store| {
                let opts = RunOptions {
                    stop: slot.stop.clone(),
                    interrupt: slot.interrupt.clone(),
                    parallelism: self.opts.parallelism,
                    ..RunOptions::default()
                };
                let mut on_event = |e: &Event| {
                    lock(&slot.live).observe(&e.kind);
                    if e.kind.is_last() {
                        last = Some(e.clone());
                    } else {
                        self.deliver(e);
                    }
                };
                // A panic in the run fails the campaign, never the manager's bookkeeping.
                catch_unwind(AssertUnwindSafe(|| {
                    run(&mut store, id, &opts, &mut on_event)
                }))
                .unwrap_or_else(|p| {
                    let what = p
                        .downcast_ref::<&str>()
                        .map(|s| s.to_string())
                        .or_else(|| p.downcast_ref::<String>().cloned())
                        .unwrap_or_default();
                    Err(CampaignError::Panic(what))
                })
            });
        if let Err(e) = &result {
            tracing::warn!(campaign = id, error = %e, "campaign failed");
            if last.is_none() {
                // It failed before the run could say so (no connection, no such campaign).
                let error = e.to_string();
                let _ = lock(&self.store).set_status(id, CampaignStatus::Failed, Some(&error));
                last = Some(Event {
                    campaign_id: id,
                    kind: EventKind::Failed { error },
                });
            }
        }
        lock(&self.state).running.remove(&id);
        // Delivered before this thread starts the next queued campaign, so a client sees this
        // one's end before the next one's start.
        if let Some(e) = &last {
            self.deliver(e);
        }
        let failed = {
            let mut st = lock(&self.state);
            st.threads -= 1;
            self.pump(&mut st)
        };
        self.ended.notify_all();
        for e in &failed {
            self.deliver(e);
        }
    }
}

impl Manager {
    /// Open the database (creating it and its schema if needed) and start with an empty queue;
    /// [`Manager::resume_interrupted`] picks up what a previous process left running.
    pub fn new(opts: ManagerOptions, sink: EventSink) -> Result<Manager, CampaignError> {
        let store = Store::open(&opts.db, opts.durability)?;
        Ok(Manager {
            inner: Arc::new(Inner {
                opts,
                sink,
                store: Mutex::new(store),
                state: Mutex::new(State::default()),
                ended: Condvar::new(),
            }),
        })
    }

    pub fn options(&self) -> &ManagerOptions {
        &self.inner.opts
    }

    /// Validate, store (status `created`) and queue a campaign; returns its id. It runs when a
    /// slot is free. `Err(Config)` names every violation; `Err(Conflict)` after a shutdown.
    pub fn submit(&self, cfg: CampaignConfig) -> Result<i64, CampaignError> {
        cfg.validate()?;
        if lock(&self.inner.state).closed {
            return Err(shutting_down());
        }
        // Stored outside the state lock (a write may wait for a campaign's commit). A shutdown
        // in between leaves it `created`: the next start runs it.
        let id = create(&lock(&self.inner.store), &cfg)?;
        let mut st = lock(&self.inner.state);
        if st.closed {
            return Err(shutting_down());
        }
        st.queue.push_back(id);
        let failed = self.inner.pump(&mut st);
        drop(st);
        self.deliver_all(&failed);
        Ok(id)
    }

    /// Queue a stopped, failed or interrupted campaign again (it continues from its last
    /// committed evaluation). `Err(Conflict)` if it is queued or running, `Err(NoCampaign)` if
    /// unknown, `Ok` without queueing if it is finished (nothing to do).
    pub fn resume(&self, id: i64) -> Result<(), CampaignError> {
        let mut st = lock(&self.inner.state);
        if st.closed {
            return Err(shutting_down());
        }
        if let Some(s) = busy(&st, id) {
            return Err(CampaignError::Conflict(format!("campaign {id} is {s}")));
        }
        {
            let store = lock(&self.inner.store);
            let row = store
                .campaign(id)
                .map_err(store_error)?
                .ok_or(CampaignError::NoCampaign(id))?;
            if row.status == CampaignStatus::Finished {
                return Ok(());
            }
            // Meant to run from now on: a shutdown before its turn leaves it to the next start.
            if row.status != CampaignStatus::Created {
                store
                    .set_status(id, CampaignStatus::Running, None)
                    .map_err(store_error)?;
            }
        }
        st.queue.push_back(id);
        let failed = self.inner.pump(&mut st);
        drop(st);
        self.deliver_all(&failed);
        Ok(())
    }

    /// Stop a campaign: a running one at the next evaluation boundary, with everything
    /// evaluated committed (it becomes `stopped` and ends with `Ended { Stopped }`); a queued
    /// one leaves the queue and becomes `stopped` at once. `Ok(false)` if it was neither,
    /// `Err(NoCampaign)` if unknown.
    pub fn stop(&self, id: i64) -> Result<bool, CampaignError> {
        let mut st = lock(&self.inner.state);
        if let Some(slot) = st.running.get(&id) {
            slot.stop.store(true, Ordering::SeqCst);
            return Ok(true);
        }
        if let Some(pos) = st.queue.iter().position(|&q| q == id) {
            st.queue.remove(pos);
            lock(&self.inner.store)
                .set_status(id, CampaignStatus::Stopped, None)
                .map_err(store_error)?;
            drop(st);
            self.inner.deliver(&Event {
                campaign_id: id,
                kind: EventKind::Ended {
                    reason: EndReason::Stopped,
                },
            });
            return Ok(true);
        }
        lock(&self.inner.store)
            .campaign(id)
            .map_err(store_error)?
            .ok_or(CampaignError::NoCampaign(id))?;
        Ok(false)
    }

    /// Delete a campaign and everything stored of it. Refused (`Err(Conflict)`) while it is
    /// queued or running: stop it first.
    pub fn delete(&self, id: i64) -> Result<(), CampaignError> {
        {
            let mut st = lock(&self.inner.state);
            if let Some(s) = busy(&st, id) {
                return Err(CampaignError::Conflict(format!(
                    "campaign {id} is {s}; stop it before deleting it"
                )));
            }
            // Marked, so nothing queues it while its rows go (outside the state lock: a large
            // campaign takes a while to delete).
            st.deleting.insert(id);
        }
        let result = lock(&self.inner.store)
            .delete_campaign(id)
            .map_err(store_error);
        lock(&self.inner.state).deleting.remove(&id);
        self.inner.ended.notify_all();
        result
    }

    /// Where campaign `id` is in the manager.
    pub fn state(&self, id: i64) -> RunState {
        state_of(&lock(&self.inner.state), id)
    }

    /// Every queued or running campaign with its state (for a list of all campaigns).
    pub fn active(&self) -> Vec<(i64, RunState)> {
        let st = lock(&self.inner.state);
        let mut v: Vec<(i64, RunState)> = st
            .running
            .keys()
            .map(|&id| (id, RunState::Running))
            .collect();
        v.sort_by_key(|&(id, _)| id);
        v.extend(
            st.queue
                .iter()
                .enumerate()
                .map(|(position, &id)| (id, RunState::Queued { position })),
        );
        v
    }

    /// Live progress of a running campaign (`None` unless it is running).
    pub fn progress(&self, id: i64) -> Option<Progress> {
        let live = lock(&self.inner.state).running.get(&id)?.live.clone();
        let p = lock(&live).progress(id);
        Some(p)
    }

    /// The evaluations of a running campaign in flight on its evaluator (at most `limit`, in
    /// key order); `None` unless it is running. Empty for an in-process evaluator.
    pub fn in_flight(&self, id: i64, limit: usize) -> Option<Vec<FlightRow>> {
        let live = lock(&self.inner.state).running.get(&id)?.live.clone();
        let rows = lock(&live).flight.rows(limit);
        Some(rows)
    }

    /// Queue every campaign whose stored status is `running` or `created` (a previous process
    /// died or was shut down under it, or never got to it), oldest first; returns their ids.
    pub fn resume_interrupted(&self) -> Result<Vec<i64>, CampaignError> {
        let mut st = lock(&self.inner.state);
        if st.closed {
            return Err(shutting_down());
        }
        let mut ids: Vec<i64> = lock(&self.inner.store)
            .campaigns()?
            .into_iter()
            .filter(|c| matches!(c.status, CampaignStatus::Running | CampaignStatus::Created))
            .map(|c| c.id)
            .filter(|&id| busy(&st, id).is_none())
            .collect();
        ids.sort_unstable();
        st.queue.extend(&ids);
        let failed = self.inner.pump(&mut st);
        drop(st);
        self.deliver_all(&failed);
        Ok(ids)
    }

    /// Wait until campaign `id` is neither queued nor running, at most `timeout` (forever with
    /// `None`). Returns whether it is idle.
    pub fn wait(&self, id: i64, timeout: Option<Duration>) -> bool {
        let deadline = timeout.map(|t| Instant::now() + t);
        let mut st = lock(&self.inner.state);
        // A campaign is done once its thread has delivered its last event, not just left
        // `running`; `threads` tells, as a thread counts there until then.
        let busy_now = |st: &State| busy(st, id).is_some() || st.threads > st.running.len();
        while busy_now(&st) {
            st = match deadline {
                None => self
                    .inner
                    .ended
                    .wait(st)
                    .unwrap_or_else(PoisonError::into_inner),
                Some(d) => {
                    let left = d.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return busy(&st, id).is_none();
                    }
                    self.inner
                        .ended
                        .wait_timeout(st, left)
                        .unwrap_or_else(PoisonError::into_inner)
                        .0
                }
            };
        }
        true
    }

    /// Shut down: nothing more is queued or started; every running campaign stops at its next
    /// evaluation boundary, commits and keeps status `running`, and the queued ones keep theirs
    /// (`created` or `running`), so the next start's [`Manager::resume_interrupted`] takes them
    /// all up again (a campaign a user already asked to stop becomes `stopped`, as asked). Waits
    /// up to `timeout` for the campaign threads to end; returns whether they all did.
    pub fn shutdown(&self, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut st = lock(&self.inner.state);
        st.closed = true;
        st.queue.clear();
        for slot in st.running.values() {
            // A user's stop already under way stays a stop (`stop` takes the state lock too, so
            // it cannot slip in between). `interrupt` first: the run reads it once `stop` has
            // made it stop.
            if !slot.stop.load(Ordering::SeqCst) {
                slot.interrupt.store(true, Ordering::SeqCst);
            }
            slot.stop.store(true, Ordering::SeqCst);
        }
        while st.threads > 0 {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            st = self
                .inner
                .ended
                .wait_timeout(st, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
        true
    }

    fn deliver_all(&self, events: &[Event]) {
        for e in events {
            self.inner.deliver(e);
        }
    }
}

fn shutting_down() -> CampaignError {
    CampaignError::Conflict("the campaign manager is shutting down".into())
}

fn state_of(st: &State, id: i64) -> RunState {
    if st.running.contains_key(&id) {
        RunState::Running
    } else if let Some(position) = st.queue.iter().position(|&q| q == id) {
        RunState::Queued { position }
    } else {
        RunState::Idle
    }
}

/// "running" / "queued" / "being deleted" if the campaign is any of them.
fn busy(st: &State, id: i64) -> Option<&'static str> {
    match state_of(st, id) {
        RunState::Running => Some("running"),
        RunState::Queued { .. } => Some("queued"),
        RunState::Idle if st.deleting.contains(&id) => Some("being deleted"),
        RunState::Idle => None,
    }
}
