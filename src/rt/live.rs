//! A running loop that takes new laws without stopping (the learning side of an experiment hands
//! laws to a rig that never pauses). The loop thread owns the plant and the current law; a new law
//! arrives over a bounded channel polled with `try_recv` once per tick, between ticks, and the old
//! law goes back over a return channel, so its code is dropped (and a JIT module freed) on the
//! control side. The loop thread never blocks on either channel and never drops a law: if the
//! return channel is full it keeps the old law and accepts no new one until it has handed it back.
//! Each law is scored after a configurable settle time, with the analysis cost accumulator.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use serde::Serialize;
use thiserror::Error;

use crate::analysis::costs::{PAPER_SETTLE, PAPER_T};
use crate::analysis::{CostAccumulator, CostSpec};
use crate::law::Law;
use crate::plant::Plant;

use super::RtError;
use super::control::{Counters, Loop};
use super::inputs::InputConfig;
use super::timing::{
    Granted, Pacer, Pacing, RtRequest, TimingReport, TimingStats, request_realtime,
};

/// How a live loop runs.
#[derive(Clone, Debug, PartialEq)]
pub struct LiveConfig {
    pub inputs: InputConfig,
    pub pacing: Pacing,
    /// Plant seed at start (a live loop resets its plant once).
    pub seed: u64,
    /// Time each new law runs before it is scored (s).
    pub settle: f64,
    /// Scoring time per law (s); the law keeps running after it until the next swap.
    pub duration: f64,
    /// Real-time privileges to ask for in the loop thread.
    pub realtime: Option<RtRequest>,
    /// Capacity of the return channel (old laws waiting to be collected).
    pub return_capacity: usize,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            inputs: InputConfig::default(),
            pacing: Pacing::AsFastAsPossible,
            seed: 0,
            settle: PAPER_SETTLE,
            duration: PAPER_T,
            realtime: None,
            return_capacity: 4,
        }
    }
}

/// What one law did while it was in the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Segment {
    /// The id the swap returned (0 for the first law).
    pub id: u64,
    /// Loop tick at which the law took over.
    pub first_tick: u64,
    pub ticks: u64,
    pub nonfinite: u64,
    pub safe_ticks: u64,
    /// Plant faults while this law ran: its score is not a measurement when > 0.
    pub faults: u64,
    /// Scored ticks (after settle, up to T) and how many of them had actuator 0 on.
    pub scored_ticks: u64,
    pub on_ticks: u64,
    /// K and W over the scoring window, once it is complete.
    pub k: Option<f64>,
    pub w: Option<f64>,
}

impl Segment {
    pub fn duty_cycle(&self) -> f64 {
        if self.scored_ticks == 0 {
            f64::NAN
        } else {
            self.on_ticks as f64 / self.scored_ticks as f64
        }
    }
    pub fn valid(&self) -> bool {
        self.faults == 0 && self.k.is_some()
    }
}

/// A law the loop has let go of, with what it did.
pub struct Retired {
    pub law: Box<dyn Law>,
    pub segment: Segment,
}

impl std::fmt::Debug for Retired {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Retired")
            .field("segment", &self.segment)
            .finish()
    }
}

struct Swap {
    law: Box<dyn Law>,
    id: u64,
}

/// Why a swap was not made.
#[derive(Error)]
pub enum SwapError {
    #[error("the law does not fit the loop: {0}")]
    Shape(RtError),
    #[error("a swap is already waiting to be taken by the loop")]
    Busy(Box<dyn Law>),
    #[error("the loop has stopped")]
    Stopped(Box<dyn Law>),
}

impl std::fmt::Debug for SwapError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "SwapError({self})")
    }
}

/// What a stopped live loop reports.
#[derive(Debug)]
pub struct LiveReport {
    pub ticks: u64,
    pub swaps: u64,
    pub counters: Counters,
    pub timing: TimingReport,
    pub granted: Option<Granted>,
    /// The law running at the stop, and any old laws not yet collected.
    pub laws: Vec<Retired>,
}

/// Handle to a loop running on its own thread.
pub struct LiveLoop {
    swap_tx: SyncSender<Swap>,
    retired_rx: Receiver<Retired>,
    stop: Arc<AtomicBool>,
    ticks: Arc<AtomicU64>,
    swaps: Arc<AtomicU64>,
    next_id: u64,
    /// Old laws collected while `swap` waited.
    collected: VecDeque<Retired>,
    n_inputs: usize,
    n_outputs: usize,
    handle: Option<JoinHandle<LiveReport>>,
}

impl LiveLoop {
    /// Start a loop with `first` on `plant` (moved into the loop thread).
    pub fn start<P>(mut plant: P, first: Box<dyn Law>, cfg: LiveConfig) -> Result<LiveLoop, RtError>
    where
        P: Plant + 'static,
    {
        let mut lp = Loop::new(&plant, &cfg.inputs)?;
        lp.check_law(first.as_ref())?;
        lp.reset(&mut plant, cfg.seed)?;
        let dt = lp.dt();
        let spec = CostSpec {
            dt,
            tau: cfg.inputs.tau,
            settle: cfg.settle,
            t_eval: cfg.duration,
        };
        let probes = plant.cost_probes().to_vec();
        let mut acc = CostAccumulator::new(probes.len(), spec)?;
        let settle_ticks = spec.settle_ticks() as u64;
        let eval_ticks = spec.eval_ticks() as u64;
        let (swap_tx, swap_rx) = sync_channel::<Swap>(1);
        let (ret_tx, retired_rx) = sync_channel::<Retired>(cfg.return_capacity.max(1));
        let stop = Arc::new(AtomicBool::new(false));
        let ticks = Arc::new(AtomicU64::new(0));
        let swaps = Arc::new(AtomicU64::new(0));
        let n_inputs = lp.inputs().len();
        let n_outputs = plant.n_actuators();
        let (stop2, ticks2, swaps2) = (stop.clone(), ticks.clone(), swaps.clone());
        let period_ns = cfg.pacing.period_ns();
        let handle = std::thread::Builder::new()
            .name("mlc-loop".into())
            .spawn(move || {
                let granted = cfg.realtime.as_ref().map(request_realtime);
                let mut timing = TimingStats::new(period_ns);
                let mut pacer = Pacer::new(cfg.pacing);
                let mut probe_buf = vec![0.0; probes.len()];
                let mut current = first;
                let mut seg = Segment::default();
                let mut pending: Option<Retired> = None;
                let mut base = *lp.counters();
                while !stop2.load(Ordering::Relaxed) {
                    let (start, late) = pacer.wait();
                    timing.tick_started(start, late);
                    lp.tick(current.as_ref(), &mut plant, &mut timing);
                    for (b, &i) in probe_buf.iter_mut().zip(&probes) {
                        *b = lp.sensors()[i];
                    }
                    let was_complete = acc.is_complete();
                    acc.feed(&probe_buf);
                    let c = lp.counters();
                    seg.ticks += 1;
                    seg.nonfinite = c.nonfinite - base.nonfinite;
                    seg.safe_ticks = c.safe_ticks - base.safe_ticks;
                    seg.faults = c.faults() - base.faults();
                    if seg.ticks > settle_ticks && seg.scored_ticks < eval_ticks {
                        seg.scored_ticks += 1;
                        if lp.command().first().is_some_and(|&u| u > 0.5) {
                            seg.on_ticks += 1;
                        }
                    }
                    if !was_complete && acc.is_complete() {
                        seg.k = Some(acc.k());
                        seg.w = Some(acc.w());
                    }
                    ticks2.store(lp.ticks(), Ordering::Release);
                    // between ticks: hand back an old law first; only then take a new one,
                    // so every law runs at least one tick
                    if let Some(r) = pending.take() {
                        match ret_tx.try_send(r) {
                            Ok(()) => {}
                            Err(TrySendError::Full(r)) | Err(TrySendError::Disconnected(r)) => {
                                pending = Some(r)
                            }
                        }
                    }
                    if pending.is_none()
                        && let Ok(sw) = swap_rx.try_recv()
                    {
                        let old = std::mem::replace(&mut current, sw.law);
                        pending = Some(Retired {
                            law: old,
                            segment: seg,
                        });
                        seg = Segment {
                            id: sw.id,
                            first_tick: lp.ticks(),
                            ..Default::default()
                        };
                        base = *lp.counters();
                        acc.clear();
                        swaps2.fetch_add(1, Ordering::Relaxed);
                    }
                }
                let mut laws = Vec::with_capacity(2);
                laws.push(Retired {
                    law: current,
                    segment: seg,
                });
                laws.extend(pending);
                LiveReport {
                    ticks: lp.ticks(),
                    swaps: swaps2.load(Ordering::Relaxed),
                    counters: *lp.counters(),
                    timing: timing.report(pacer.overruns()),
                    granted,
                    laws,
                }
            })?;
        Ok(LiveLoop {
            swap_tx,
            retired_rx,
            stop,
            ticks,
            swaps,
            next_id: 1,
            collected: VecDeque::new(),
            n_inputs,
            n_outputs,
            handle: Some(handle),
        })
    }

    fn check(&self, law: &dyn Law) -> Result<(), RtError> {
        if law.n_inputs() > self.n_inputs {
            return Err(RtError::Inputs {
                law: law.n_inputs(),
                provided: self.n_inputs,
                layout: format!("{} inputs", self.n_inputs),
            });
        }
        if law.n_outputs() != self.n_outputs {
            return Err(RtError::Outputs {
                law: law.n_outputs(),
                plant: self.n_outputs,
            });
        }
        Ok(())
    }

    /// Offer a new law; it takes over at the start of one of the next ticks. Returns its id, or
    /// the law back when a previous swap has not been taken yet.
    pub fn try_swap(&mut self, law: Box<dyn Law>) -> Result<u64, SwapError> {
        if let Err(e) = self.check(law.as_ref()) {
            return Err(SwapError::Shape(e));
        }
        let id = self.next_id;
        match self.swap_tx.try_send(Swap { law, id }) {
            Ok(()) => {
                self.next_id += 1;
                Ok(id)
            }
            Err(TrySendError::Full(s)) => Err(SwapError::Busy(s.law)),
            Err(TrySendError::Disconnected(s)) => Err(SwapError::Stopped(s.law)),
        }
    }

    /// Offer a new law, waiting until the loop can take it. Old laws that come back meanwhile
    /// are kept for [`try_retired`](Self::try_retired), so waiting here cannot deadlock on a
    /// full return channel.
    pub fn swap(&mut self, law: Box<dyn Law>) -> Result<u64, SwapError> {
        let mut law = law;
        loop {
            match self.try_swap(law) {
                Err(SwapError::Busy(l)) => law = l,
                other => return other,
            }
            self.collected.extend(self.retired_rx.try_iter());
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    /// An old law the loop has let go of, if one is waiting.
    pub fn try_retired(&mut self) -> Option<Retired> {
        self.collected
            .pop_front()
            .or_else(|| self.retired_rx.try_recv().ok())
    }

    /// Wait up to `timeout` for an old law.
    pub fn recv_retired(&mut self, timeout: Duration) -> Option<Retired> {
        if let Some(r) = self.collected.pop_front() {
            return Some(r);
        }
        match self.retired_rx.recv_timeout(timeout) {
            Ok(r) => Some(r),
            Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => None,
        }
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.ticks.load(Ordering::Acquire)
    }

    /// Swaps the loop has taken so far.
    pub fn swaps(&self) -> u64 {
        self.swaps.load(Ordering::Relaxed)
    }

    /// Stop the loop after its current tick and collect everything it still holds.
    pub fn stop(mut self) -> LiveReport {
        self.stop.store(true, Ordering::Relaxed);
        let handle = self.handle.take();
        let mut report = match handle.map(|h| h.join()) {
            Some(Ok(r)) => r,
            // the loop thread only panics on a bug (a law or plant that panics); re-raise it
            Some(Err(p)) => std::panic::resume_unwind(p),
            None => unreachable!("stop consumes the handle once"),
        };
        report.laws.extend(self.collected.drain(..));
        report.laws.extend(self.retired_rx.try_iter());
        report
    }
}

impl Drop for LiveLoop {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
