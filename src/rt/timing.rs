//! Clocks, pacing and timing statistics of the control loop: a monotonic nanosecond clock, a
//! fixed-size log-linear histogram (percentiles without storing samples), the wall-clock pacer
//! (sleep to shortly before the deadline, then spin) with its overrun rule, and the real-time
//! privileges the loop asks the kernel for. Nothing here allocates after construction, so it can
//! run inside the tick; nothing here may hide an overrun or a refused privilege.

use serde::Serialize;

/// Monotonic time in nanoseconds (CLOCK_MONOTONIC, the clock `clock_nanosleep` sleeps on).
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The median cost of one [`now_ns`] read, measured now (1001 back-to-back reads, ~20 µs). Each
/// law call figure includes one such read, since the call is timed between two of them.
pub fn clock_read_ns() -> u64 {
    let mut d = [0u64; 1001];
    let mut last = now_ns();
    for x in d.iter_mut() {
        let t = now_ns();
        *x = t - last;
        last = t;
    }
    d.sort_unstable();
    d[d.len() / 2]
}

/// Sleep until the absolute monotonic time `t_ns` (returns early only on a signal).
fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: plain syscall with a valid timespec; a null remainder is allowed for TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        )
    };
}

/// Sub-buckets per power of two: bucket width is 1/64 of its value, so a percentile read from the
/// histogram is within 1.6 % of the true sample.
const SUB_BITS: u32 = 6;
const SUB: usize = 1 << SUB_BITS;
const N_BUCKETS: usize = (64 - SUB_BITS as usize + 1) * SUB;

/// A histogram of nanosecond values with bounded relative error and a fixed footprint.
#[derive(Clone)]
pub struct Histogram {
    counts: Box<[u64]>,
    n: u64,
    max: u64,
    sum: u128,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Histogram")
            .field("n", &self.n)
            .field("max", &self.max)
            .finish()
    }
}

impl Histogram {
    pub fn new() -> Histogram {
        Histogram {
            counts: vec![0u64; N_BUCKETS].into_boxed_slice(),
            n: 0,
            max: 0,
            sum: 0,
        }
    }

    fn bucket(v: u64) -> usize {
        if v < SUB as u64 {
            return v as usize;
        }
        let e = 63 - v.leading_zeros(); // >= SUB_BITS
        let sub = ((v >> (e - SUB_BITS)) as usize) & (SUB - 1);
        (e - SUB_BITS + 1) as usize * SUB + sub
    }

    /// Largest value that falls in bucket `b`.
    fn bucket_upper(b: usize) -> u64 {
        if b < SUB {
            return b as u64;
        }
        let e = (b / SUB) as u32 + SUB_BITS - 1;
        let sub = (b % SUB) as u64;
        let lo = (1u64 << e) | (sub << (e - SUB_BITS));
        lo + ((1u64 << (e - SUB_BITS)) - 1)
    }

    #[inline]
    pub fn record(&mut self, v: u64) {
        self.counts[Self::bucket(v)] += 1;
        self.n += 1;
        self.max = self.max.max(v);
        self.sum += v as u128;
    }

    pub fn clear(&mut self) {
        if self.n > 0 {
            self.counts.iter_mut().for_each(|c| *c = 0);
        }
        self.n = 0;
        self.max = 0;
        self.sum = 0;
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    pub fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum as f64 / self.n as f64
        }
    }

    /// The value at quantile `q` in [0, 1] (upper edge of its bucket, never above the maximum);
    /// 0 when empty.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::bucket_upper(b).min(self.max);
            }
        }
        self.max
    }
}

/// Period error percentiles in microseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PeriodErrorUs {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

impl PeriodErrorUs {
    fn from(h: &Histogram) -> PeriodErrorUs {
        let us = |v: u64| v as f64 / 1e3;
        PeriodErrorUs {
            p50: us(h.quantile(0.5)),
            p99: us(h.quantile(0.99)),
            p999: us(h.quantile(0.999)),
            max: us(h.max()),
        }
    }
}

/// Law call time percentiles in nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LawCallNs {
    pub p50: u64,
    pub p99: u64,
    pub max: u64,
    /// Cost of one clock read on this machine, contained in each figure above.
    pub clock_read_ns: u64,
    /// Law calls timed (every tick, or every `timing_stride`-th of a free-running episode).
    pub calls: u64,
}

/// What the loop's clock saw over a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TimingReport {
    /// Ticks whose period was measured (all but the first; in a free-running episode sampled
    /// with a stride, the sampled ticks).
    pub periods: u64,
    /// `|t_k - t_{k-1} - period|` over consecutive tick starts (period 0 when as fast as
    /// possible, so this is then the tick time).
    pub period_error_us: PeriodErrorUs,
    /// Wall-clock pacing only: how late each tick started after its deadline.
    pub lateness_us: Option<PeriodErrorUs>,
    pub law_call_ns: LawCallNs,
    /// Ticks that started a full period or more after their deadline (wall-clock pacing only).
    pub overruns: u64,
    /// Wall-clock seconds the run took.
    pub wall_s: f64,
}

/// The loop's timing statistics, preallocated.
///
/// By default every tick is measured. A free-running episode may sample instead (see
/// `EpisodeRunner`): it reports only some tick starts, calls [`TimingStats::tick_unread`] for
/// the others (so no period is taken across them) and switches the law-call timing off for the
/// ticks it does not sample ([`TimingStats::time_law`]), because at ~20 ns a clock read is a
/// tenth of a simulated tick.
#[derive(Clone, Debug)]
pub struct TimingStats {
    period_ns: u64,
    last_start: Option<u64>,
    first_start: Option<u64>,
    /// A tick started without its start being read since `last_start`.
    gap: bool,
    /// Whether the loop times the law call of the current tick.
    law_timed: bool,
    period_error: Histogram,
    lateness: Histogram,
    law_call: Histogram,
    clock_read_ns: u64,
}

impl TimingStats {
    pub fn new(period_ns: u64) -> TimingStats {
        TimingStats {
            period_ns,
            last_start: None,
            first_start: None,
            gap: false,
            law_timed: true,
            period_error: Histogram::new(),
            lateness: Histogram::new(),
            law_call: Histogram::new(),
            // measured once here, not per report: a report per evaluation would pay ~20 µs
            clock_read_ns: clock_read_ns(),
        }
    }

    pub fn clear(&mut self) {
        self.last_start = None;
        self.first_start = None;
        self.gap = false;
        self.law_timed = true;
        self.period_error.clear();
        self.lateness.clear();
        self.law_call.clear();
    }

    #[inline]
    pub fn tick_started(&mut self, t_ns: u64, lateness_ns: Option<u64>) {
        match self.last_start {
            Some(last) if !self.gap => {
                let period = t_ns.saturating_sub(last);
                self.period_error.record(period.abs_diff(self.period_ns));
            }
            Some(_) => {}
            None => self.first_start = Some(t_ns),
        }
        self.gap = false;
        self.last_start = Some(t_ns);
        if let Some(l) = lateness_ns {
            self.lateness.record(l);
        }
    }

    /// A tick started whose start time was not read: the next read start closes no period.
    #[inline]
    pub fn tick_unread(&mut self) {
        self.gap = true;
    }

    /// Whether the law call of the coming tick is to be timed (true unless a sampling loop
    /// says otherwise).
    #[inline]
    pub fn time_law(&mut self, on: bool) {
        self.law_timed = on;
    }

    #[inline]
    pub fn law_timed(&self) -> bool {
        self.law_timed
    }

    #[inline]
    pub fn law_called(&mut self, ns: u64) {
        self.law_call.record(ns);
    }

    pub fn report(&self, overruns: u64) -> TimingReport {
        let wall_s = match (self.first_start, self.last_start) {
            (Some(a), Some(b)) => (b - a) as f64 / 1e9,
            _ => 0.0,
        };
        TimingReport {
            periods: self.period_error.count(),
            period_error_us: PeriodErrorUs::from(&self.period_error),
            lateness_us: (self.lateness.count() > 0).then(|| PeriodErrorUs::from(&self.lateness)),
            law_call_ns: LawCallNs {
                p50: self.law_call.quantile(0.5),
                p99: self.law_call.quantile(0.99),
                max: self.law_call.max(),
                clock_read_ns: self.clock_read_ns,
                calls: self.law_call.count(),
            },
            overruns,
            wall_s,
        }
    }
}

/// How the loop is paced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Pacing {
    /// Next tick as soon as the last one is done (simulation). There is no period: the
    /// "period error" statistics then measure the tick time itself.
    AsFastAsPossible,
    /// The plant paces the loop (a rig: `step` blocks until the rig's next frame); period error
    /// is measured against the plant's period `period_ns`.
    ByPlant { period_ns: u64 },
    /// Wall clock: one tick per `period_ns`; sleep until `spin_ns` before each deadline, then spin.
    WallClock { period_ns: u64, spin_ns: u64 },
}

impl Pacing {
    /// The nominal period the period error is measured against (0 when as fast as possible).
    pub fn period_ns(&self) -> u64 {
        match *self {
            Pacing::AsFastAsPossible => 0,
            Pacing::ByPlant { period_ns } | Pacing::WallClock { period_ns, .. } => period_ns,
        }
    }

    /// Wall-clock pacing at `dt` seconds with the default 300 µs spin.
    pub fn wall_clock(dt: f64) -> Pacing {
        Pacing::WallClock {
            period_ns: (dt * 1e9).round() as u64,
            spin_ns: 300_000,
        }
    }
}

/// The pacer. Overrun rule: a tick that starts a full period or more after its deadline is an
/// overrun; it is counted and the schedule is re-based to that tick's start, so the periods that
/// were missed are skipped rather than run back to back (no catch-up burst). A tick that is late by
/// less than a period keeps the schedule.
#[derive(Clone, Debug)]
pub struct Pacer {
    pacing: Pacing,
    next: Option<u64>,
    overruns: u64,
}

impl Pacer {
    pub fn new(pacing: Pacing) -> Pacer {
        Pacer {
            pacing,
            next: None,
            overruns: 0,
        }
    }

    pub fn pacing(&self) -> Pacing {
        self.pacing
    }

    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Wait for the next tick; returns its start time and, when paced, its lateness.
    #[inline]
    pub fn wait(&mut self) -> (u64, Option<u64>) {
        match self.pacing {
            Pacing::AsFastAsPossible | Pacing::ByPlant { .. } => (now_ns(), None),
            Pacing::WallClock { period_ns, spin_ns } => {
                let deadline = match self.next {
                    None => {
                        let t = now_ns();
                        self.next = Some(t + period_ns);
                        return (t, Some(0));
                    }
                    Some(d) => d,
                };
                let mut t = now_ns();
                if t + spin_ns < deadline {
                    sleep_until_ns(deadline - spin_ns);
                    t = now_ns();
                }
                while t < deadline {
                    std::hint::spin_loop();
                    t = now_ns();
                }
                let late = t - deadline;
                if late >= period_ns {
                    self.overruns += 1;
                    self.next = Some(t + period_ns);
                } else {
                    self.next = Some(deadline + period_ns);
                }
                (t, Some(late))
            }
        }
    }
}

/// Which real-time privileges were asked for and granted (for the calling thread / process).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Granted {
    pub sched_fifo: bool,
    pub mlockall: bool,
    pub timer_slack: bool,
    /// One line per privilege that was refused (with the OS error) or not asked for.
    pub notes: Vec<String>,
}

/// What to ask the kernel for before a paced run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority (1..=99), or `None` to stay SCHED_OTHER.
    pub fifo_priority: Option<i32>,
    pub mlockall: bool,
    /// Timer slack in ns (1 = the tightest the kernel allows), or `None` to leave it.
    pub timer_slack_ns: Option<u64>,
}

impl Default for RtRequest {
    fn default() -> Self {
        RtRequest {
            fifo_priority: Some(80),
            mlockall: true,
            timer_slack_ns: Some(1),
        }
    }
}

/// Ask for the privileges of `req` for the calling thread (SCHED_FIFO, timer slack) and the
/// process (mlockall), and say plainly what was granted. Call it from the loop thread, before the
/// loop; it allocates (the notes).
pub fn request_realtime(req: &RtRequest) -> Granted {
    let mut g = Granted::default();
    let os_err = || std::io::Error::last_os_error().to_string();
    match req.fifo_priority {
        Some(prio) => {
            let param = libc::sched_param {
                sched_priority: prio,
            };
            // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param.
            let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
            g.sched_fifo = rc == 0;
            if rc != 0 {
                g.notes
                    .push(format!("SCHED_FIFO {prio} refused: {}", os_err()));
            }
        }
        None => g.notes.push("SCHED_FIFO not requested".into()),
    }
    if req.mlockall {
        // SAFETY: plain syscall with constant flags.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        g.mlockall = rc == 0;
        if rc != 0 {
            g.notes.push(format!("mlockall refused: {}", os_err()));
        }
    } else {
        g.notes.push("mlockall not requested".into());
    }
    match req.timer_slack_ns {
        Some(ns) => {
            // SAFETY: PR_SET_TIMERSLACK takes an unsigned long; the other arguments are ignored.
            let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
            g.timer_slack = rc == 0;
            if rc != 0 {
                g.notes
                    .push(format!("timer slack {ns} ns refused: {}", os_err()));
            }
        }
        None => g.notes.push("timer slack not requested".into()),
    }
    g
}

/// Undo the scheduling part of [`request_realtime`] for the calling thread (back to SCHED_OTHER).
pub fn drop_realtime() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: as in `request_realtime`.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_quantiles_are_within_bucket_error() {
        let mut h = Histogram::new();
        for v in 1..=100_000u64 {
            h.record(v);
        }
        for (q, exact) in [(0.5, 50_000.0), (0.99, 99_000.0), (0.999, 99_900.0)] {
            let got = h.quantile(q) as f64;
            assert!(
                (got - exact).abs() / exact < 0.02,
                "q {q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.max(), 100_000);
        assert_eq!(h.quantile(1.0), 100_000);
        assert_eq!(h.count(), 100_000);
    }

    #[test]
    fn histogram_small_values_are_exact_and_buckets_cover_u64() {
        let mut h = Histogram::new();
        for v in [0u64, 1, 2, 63] {
            h.record(v);
        }
        assert_eq!(h.quantile(0.25), 0);
        assert_eq!(h.quantile(0.5), 1);
        assert_eq!(h.quantile(1.0), 63);
        for v in [64u64, 65, 1 << 20, u64::MAX / 3, u64::MAX] {
            let b = Histogram::bucket(v);
            assert!(b < N_BUCKETS);
            assert!(Histogram::bucket_upper(b) >= v, "{v}");
            if b > 0 {
                assert!(Histogram::bucket_upper(b - 1) < v, "{v}");
            }
        }
    }

    #[test]
    fn timing_stats_measure_period_error_against_dt() {
        let mut s = TimingStats::new(1_000_000);
        for (k, t) in [0u64, 1_000_000, 2_010_000, 3_000_000].iter().enumerate() {
            s.tick_started(*t, Some(k as u64));
        }
        let r = s.report(0);
        assert_eq!(r.periods, 3);
        // errors are 0, 10 µs, 10 µs
        assert!((r.period_error_us.max - 10.0).abs() < 0.2);
        assert!(r.period_error_us.p50 > 9.0);
        assert!(r.lateness_us.is_some());
    }

    #[test]
    fn unread_ticks_close_no_period() {
        // starts read at ticks 0, 1 (closes tick 0: 100 ns), then 5, 6 (closes tick 5: 300 ns);
        // ticks 2-4 unread: no 4-tick "period" from tick 1 to tick 5
        let mut s = TimingStats::new(0);
        s.tick_started(1_000, None);
        s.tick_started(1_100, None);
        for _ in 2..5 {
            s.tick_unread();
        }
        s.tick_started(1_500, None);
        s.tick_started(1_800, None);
        let r = s.report(0);
        assert_eq!(r.periods, 2);
        assert!((r.period_error_us.max - 0.3).abs() < 0.01, "{r:?}");
        assert!((r.wall_s - 800e-9).abs() < 1e-12);
        assert!(s.law_timed());
        s.time_law(false);
        assert!(!s.law_timed());
        s.clear();
        assert!(s.law_timed());
        assert_eq!(s.report(0).periods, 0);
    }

    #[test]
    fn free_pacing_never_counts_overruns() {
        let mut p = Pacer::new(Pacing::AsFastAsPossible);
        let (a, late) = p.wait();
        let (b, _) = p.wait();
        assert!(b >= a);
        assert_eq!(late, None);
        assert_eq!(p.overruns(), 0);
    }

    #[test]
    fn wall_clock_pacer_rebases_after_a_stall_instead_of_bursting() {
        // A 1 ms period; stall 5 ms between two ticks: one overrun, and the next tick waits a
        // full period again (no burst of back-to-back ticks).
        let mut p = Pacer::new(Pacing::WallClock {
            period_ns: 1_000_000,
            spin_ns: 300_000,
        });
        p.wait();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let (t1, late1) = p.wait();
        assert_eq!(p.overruns(), 1);
        assert!(late1.unwrap() >= 1_000_000);
        let (t2, _) = p.wait();
        // re-based: the tick after the overrun is scheduled one period after it, not at once
        assert!(t2 >= t1 + 1_000_000);
    }
}
