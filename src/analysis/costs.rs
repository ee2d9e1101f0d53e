//! The paper's costs: `u'_i = u_i - <u_i>_tau` with a causal moving mean over
//! `tau` (2 s), `K = sum_i <u'_i^2>_T`, `W = 2K / max_i <u'_i^2>_T`, `J_K = K/K_u`, `J_W = W/W_u`.
//!
//! [`CostAccumulator`] is streaming: the control loop feeds it one tick of all cost probes and it
//! allocates nothing after construction. A run is `settle` seconds (the moving mean fills, the
//! flow forgets the previous law) followed by `T` seconds of accumulation. The moving mean runs
//! from the first tick, so after a settle of at least `tau` every accumulated `u'` has a full
//! window behind it. Nothing here knows about plants or laws: numbers in, numbers out.

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use crate::cost::BAD_COST;

/// The paper's moving-mean window for u' (s).
pub const PAPER_TAU: f64 = 2.0;
/// The paper's settle time before a law is scored (s): one full moving-mean window, and time for
/// the flow to forget the previous law.
pub const PAPER_SETTLE: f64 = 2.0;
/// The paper's scoring time T (s).
pub const PAPER_T: f64 = 10.0;

/// Invalid timing of a cost specification.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum CostError {
    #[error("{field} = {value} must be finite and > 0 (seconds)")]
    NotPositive { field: &'static str, value: f64 },
    #[error("settle = {0} must be finite and >= 0 (seconds)")]
    BadSettle(f64),
    #[error("cost needs at least one probe")]
    NoProbes,
}

/// Timing of one evaluation: sample period, moving-mean window, settle time, evaluation time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CostSpec {
    /// Sample period (s); 1e-3 for the 1 kHz loop.
    pub dt: f64,
    /// Moving-mean window for u' (s); 2 s in the paper.
    pub tau: f64,
    /// Time before accumulation starts (s).
    pub settle: f64,
    /// Accumulation time T (s); 10 s in the paper.
    pub t_eval: f64,
}

impl Default for CostSpec {
    /// The paper's timing at 1 kHz: tau = 2 s, settle = 2 s (one full window), T = 10 s.
    fn default() -> Self {
        CostSpec {
            dt: 1e-3,
            tau: PAPER_TAU,
            settle: PAPER_SETTLE,
            t_eval: PAPER_T,
        }
    }
}

impl CostSpec {
    pub fn validate(&self) -> Result<(), CostError> {
        for (field, value) in [("dt", self.dt), ("tau", self.tau), ("t_eval", self.t_eval)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CostError::NotPositive { field, value });
            }
        }
        if !(self.settle.is_finite() && self.settle >= 0.0) {
            return Err(CostError::BadSettle(self.settle));
        }
        Ok(())
    }
    /// Samples in the moving-mean window (at least 1).
    pub fn window_ticks(&self) -> usize {
        ((self.tau / self.dt).round() as usize).max(1)
    }
    pub fn settle_ticks(&self) -> usize {
        (self.settle / self.dt).round() as usize
    }
    pub fn eval_ticks(&self) -> usize {
        ((self.t_eval / self.dt).round() as usize).max(1)
    }
    /// Ticks of a whole run (settle + T): how many times to step the plant after `reset`.
    pub fn total_ticks(&self) -> usize {
        self.settle_ticks() + self.eval_ticks()
    }
}

/// Causal moving mean over the last `window` samples of `n` channels (fewer while filling).
///
/// Ring buffer plus running sums; the sums are recomputed exactly at every wrap so rounding
/// cannot drift over long runs (amortised O(1) per sample). The re-summation walks the ring in
/// memory order (all channels of a sample, then the next sample): each channel still adds its
/// samples oldest first, so the sums are the same as a per-channel pass, but the channels are
/// independent chains and the ring is read once, sequentially, instead of once per channel with
/// a stride (which made the wrap the dominant cost of the whole mean).
#[derive(Clone, Debug)]
pub struct MovingMean {
    n: usize,
    window: usize,
    ring: Vec<f64>,
    sum: Vec<f64>,
    mean: Vec<f64>,
    pos: usize,
    filled: usize,
    /// `1 / filled`, recomputed only while the window fills (then constant).
    inv: f64,
}

impl MovingMean {
    /// `n` channels, window of `window` samples (clamped to >= 1).
    pub fn new(n: usize, window: usize) -> Self {
        let window = window.max(1);
        MovingMean {
            n,
            window,
            ring: vec![0.0; n * window],
            sum: vec![0.0; n],
            mean: vec![0.0; n],
            pos: 0,
            filled: 0,
            inv: 0.0,
        }
    }
    pub fn n_channels(&self) -> usize {
        self.n
    }
    /// Forget every sample. The ring is not zeroed: slots are only read once written again
    /// (`push` treats the slots of a filling window as zero), so a new episode costs O(n).
    pub fn clear(&mut self) {
        self.sum.iter_mut().for_each(|v| *v = 0.0);
        self.mean.iter_mut().for_each(|v| *v = 0.0);
        self.pos = 0;
        self.filled = 0;
        self.inv = 0.0;
    }
    /// Push one sample of every channel (`x.len() == n_channels()`; extra values are ignored)
    /// and return the means including it.
    #[inline]
    pub fn push(&mut self, x: &[f64]) -> &[f64] {
        debug_assert!(x.len() >= self.n);
        let n = self.n;
        let slot = &mut self.ring[self.pos * n..(self.pos + 1) * n];
        let x = &x[..n];
        if self.filled < self.window {
            // the slot holds a previous episode's sample: it leaves nothing (as a zero would)
            for ((s, old), &v) in self.sum.iter_mut().zip(slot.iter_mut()).zip(x) {
                *s += v - 0.0;
                *old = v;
            }
            self.filled += 1;
            self.inv = 1.0 / self.filled as f64;
        } else {
            for ((s, old), &v) in self.sum.iter_mut().zip(slot.iter_mut()).zip(x) {
                *s += v - *old;
                *old = v;
            }
        }
        self.pos += 1;
        if self.pos == self.window {
            self.pos = 0;
            self.resum();
        }
        let inv = self.inv;
        for (m, s) in self.mean.iter_mut().zip(&self.sum) {
            *m = s * inv;
        }
        &self.mean
    }
    /// Exact re-summation once per window keeps the running sums drift-free. Only called when
    /// the ring is full (the first wrap fills it), so every slot is this episode's. Each sum
    /// starts at -0.0 and adds its channel's samples oldest slot first, as `Iterator::sum`
    /// would over that channel alone.
    #[cold]
    fn resum(&mut self) {
        let n = self.n;
        if n == 0 {
            return;
        }
        // The plants' probe counts get a copy with the sums in registers (the generic loop
        // loads and stores every sum once per sample); the same additions in the same order.
        match n {
            21 => resum_fixed::<21>(&self.ring, &mut self.sum),
            7 => resum_fixed::<7>(&self.ring, &mut self.sum),
            _ => {
                self.sum.iter_mut().for_each(|s| *s = -0.0);
                for row in self.ring.chunks_exact(n) {
                    for (s, &v) in self.sum.iter_mut().zip(row) {
                        *s += v;
                    }
                }
            }
        }
    }
    /// Means after the last push.
    pub fn means(&self) -> &[f64] {
        &self.mean
    }
}

/// [`MovingMean::resum`] for `N` channels: each sum starts at -0.0 and adds its channel's
/// samples in ring order, in a local array the compiler keeps in registers.
fn resum_fixed<const N: usize>(ring: &[f64], sum: &mut [f64]) {
    let mut acc = [-0.0; N];
    for row in ring.chunks_exact(N) {
        for (a, &v) in acc.iter_mut().zip(row) {
            *a += v;
        }
    }
    sum[..N].copy_from_slice(&acc);
}

/// The costs of one finished (or partial) accumulation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Costs {
    /// `K = sum_i <u'_i^2>_T` (m^2/s^2).
    pub k: f64,
    /// `W = 2K / max_i <u'_i^2>_T` (dimensionless width in probe spacings).
    pub w: f64,
    /// `<u'_i^2>_T` per probe.
    pub profile: Vec<f64>,
}

/// Streaming cost of one run: feed one tick of all cost probes per control period.
///
/// ```
/// use mlc::analysis::{CostAccumulator, CostSpec};
/// let spec = CostSpec { dt: 1e-3, tau: 0.1, settle: 0.1, t_eval: 0.5 };
/// let mut acc = CostAccumulator::new(2, spec).unwrap();
/// for t in 0..spec.total_ticks() {
///     let s = (t as f64 * 0.3).sin();
///     acc.feed(&[5.0 + s, 5.0 + 0.5 * s]);
/// }
/// assert!(acc.is_complete());
/// assert!((acc.w() - 2.0 * (1.0 + 0.25)).abs() < 0.05);
/// ```
#[derive(Clone, Debug)]
pub struct CostAccumulator {
    spec: CostSpec,
    mm: MovingMean,
    uprime: Vec<f64>,
    sq: Vec<f64>,
    settle_ticks: usize,
    eval_ticks: usize,
    tick: usize,
    counted: usize,
}

impl CostAccumulator {
    /// An accumulator for `n_probes` probes with the timing of `spec`.
    pub fn new(n_probes: usize, spec: CostSpec) -> Result<Self, CostError> {
        spec.validate()?;
        if n_probes == 0 {
            return Err(CostError::NoProbes);
        }
        Ok(CostAccumulator {
            spec,
            mm: MovingMean::new(n_probes, spec.window_ticks()),
            uprime: vec![0.0; n_probes],
            sq: vec![0.0; n_probes],
            settle_ticks: spec.settle_ticks(),
            eval_ticks: spec.eval_ticks(),
            tick: 0,
            counted: 0,
        })
    }
    pub fn spec(&self) -> &CostSpec {
        &self.spec
    }
    pub fn n_probes(&self) -> usize {
        self.uprime.len()
    }
    /// Start a new run (no allocation).
    pub fn clear(&mut self) {
        self.mm.clear();
        self.uprime.iter_mut().for_each(|v| *v = 0.0);
        self.sq.iter_mut().for_each(|v| *v = 0.0);
        self.tick = 0;
        self.counted = 0;
    }
    /// Push a sample taken before the run's first tick (the loop's reset values) into the
    /// moving mean only: it counts as no tick. A loop that reads its inputs' moving mean from
    /// here primes it so that the mean holds every sample from the reset on.
    pub fn prime(&mut self, u: &[f64]) {
        self.mm.push(u);
    }
    /// The moving mean of each probe after the last `feed` (or `prime`), that tick included.
    pub fn means(&self) -> &[f64] {
        self.mm.means()
    }
    /// Feed one tick of raw probe values (`u.len() == n_probes()`), in probe order. Returns the
    /// fluctuations `u'` of this tick (the moving mean includes the tick), which a loop may hand
    /// to a law. Ticks after the evaluation window still update `u'` but are not accumulated.
    pub fn feed(&mut self, u: &[f64]) -> &[f64] {
        let m = self.mm.push(u);
        for ((up, &ui), &mi) in self.uprime.iter_mut().zip(u).zip(m) {
            *up = ui - mi;
        }
        if self.tick >= self.settle_ticks && self.counted < self.eval_ticks {
            for (s, &up) in self.sq.iter_mut().zip(&self.uprime) {
                *s += up * up;
            }
            self.counted += 1;
        }
        self.tick += 1;
        &self.uprime
    }
    /// `u'` of the last tick.
    pub fn fluctuations(&self) -> &[f64] {
        &self.uprime
    }
    /// Ticks fed since `clear`.
    pub fn ticks(&self) -> usize {
        self.tick
    }
    /// Ticks accumulated into the costs so far.
    pub fn counted(&self) -> usize {
        self.counted
    }
    /// True once settle + T ticks have been fed.
    pub fn is_complete(&self) -> bool {
        self.counted >= self.eval_ticks
    }
    /// `<u'_i^2>` of probe `i` over the ticks accumulated so far (0 before any).
    pub fn variance(&self, i: usize) -> f64 {
        if self.counted == 0 {
            0.0
        } else {
            self.sq[i] / self.counted as f64
        }
    }
    /// `K = sum_i <u'_i^2>` over the ticks accumulated so far.
    pub fn k(&self) -> f64 {
        (0..self.sq.len()).map(|i| self.variance(i)).sum()
    }
    /// `W = 2K / max_i <u'_i^2>`; 0 when every probe is silent.
    pub fn w(&self) -> f64 {
        let max = (0..self.sq.len())
            .map(|i| self.variance(i))
            .fold(0.0, f64::max);
        if max > 0.0 { 2.0 * self.k() / max } else { 0.0 }
    }
    /// Write the variance profile `<u'_i^2>` into `out` (no allocation).
    pub fn profile_into(&self, out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.sq.len()) {
            *o = self.variance(i);
        }
    }
    /// K, W and the profile (allocates the profile; call once per run).
    pub fn costs(&self) -> Costs {
        let mut profile = vec![0.0; self.sq.len()];
        self.profile_into(&mut profile);
        Costs {
            k: self.k(),
            w: self.w(),
            profile,
        }
    }
}

/// Costs of a whole record, `record[t * n_probes + i]` = probe `i` at tick `t` (batch form of
/// [`CostAccumulator`]; uses as many ticks as the record holds, up to settle + T).
pub fn costs_of_record(
    record: &[f64],
    n_probes: usize,
    spec: CostSpec,
) -> Result<Costs, CostError> {
    let mut acc = CostAccumulator::new(n_probes, spec)?;
    for tick in record.chunks_exact(n_probes).take(spec.total_ticks()) {
        acc.feed(tick);
    }
    Ok(acc.costs())
}

/// `J_K = K / K_u` (unforced reference `K_u` of the same generation). NaN when `K_u <= 0`.
pub fn j_k(k: f64, k_u: f64) -> f64 {
    if k_u > 0.0 { k / k_u } else { f64::NAN }
}

/// `J_W = W / W_u`. NaN when `W_u <= 0`.
pub fn j_w(w: f64, w_u: f64) -> f64 {
    if w_u > 0.0 { w / w_u } else { f64::NAN }
}

/// What a campaign optimises.
///
/// **Minimisation convention** (the campaign always minimises `cost`): for the Max goals the
/// cost is `1 / J`, for the Min goals it is `J`; so the unforced flow costs 1 for every goal,
/// better is lower, and the paper's "J = 0.42" for MaxK reads as a 2.4-fold K. Non-finite or
/// non-positive J gives [`BAD_COST`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Goal {
    /// Maximise the fluctuation energy K (mixing).
    MaxK,
    /// Maximise the width W of the variance profile (spreading).
    MaxW,
    /// Minimise K.
    MinK,
    /// Minimise W.
    MinW,
}

impl Goal {
    pub const ALL: [Goal; 4] = [Goal::MaxK, Goal::MaxW, Goal::MinK, Goal::MinW];

    pub fn name(self) -> &'static str {
        match self {
            Goal::MaxK => "max_k",
            Goal::MaxW => "max_w",
            Goal::MinK => "min_k",
            Goal::MinW => "min_w",
        }
    }
    /// Parse `max_k`, `maxk`, `MaxK`, ... (case and `_`/`-` insensitive).
    pub fn parse(s: &str) -> Option<Goal> {
        let t: String = s
            .chars()
            .filter(|c| *c != '_' && *c != '-')
            .map(|c| c.to_ascii_lowercase())
            .collect();
        Goal::ALL
            .into_iter()
            .find(|g| g.name().replace('_', "") == t)
    }
    /// True for MaxK and MaxW.
    pub fn is_max(self) -> bool {
        matches!(self, Goal::MaxK | Goal::MaxW)
    }
    /// The normalised quantity this goal looks at.
    pub fn j(self, j_k: f64, j_w: f64) -> f64 {
        match self {
            Goal::MaxK | Goal::MinK => j_k,
            Goal::MaxW | Goal::MinW => j_w,
        }
    }
    /// The cost to minimise for a normalised `j` (see the type's convention).
    pub fn cost(self, j: f64) -> f64 {
        if !j.is_finite() || j <= 0.0 {
            return BAD_COST;
        }
        if self.is_max() { 1.0 / j } else { j }
    }
    /// Inverse of [`Goal::cost`]: the normalised J a cost stands for.
    pub fn j_of_cost(self, cost: f64) -> f64 {
        if self.is_max() { 1.0 / cost } else { cost }
    }
    /// True when `a` is a better normalised J than `b` for this goal.
    pub fn better(self, a: f64, b: f64) -> bool {
        self.cost(a) < self.cost(b)
    }
}

impl std::fmt::Display for Goal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_mean_is_causal_and_exact() {
        let mut mm = MovingMean::new(1, 3);
        assert_eq!(mm.push(&[3.0]), &[3.0]);
        assert_eq!(mm.push(&[6.0]), &[4.5]);
        assert_eq!(mm.push(&[9.0]), &[6.0]);
        assert_eq!(mm.push(&[0.0]), &[5.0]);
        for _ in 0..1000 {
            mm.push(&[1.0 / 3.0]);
        }
        assert_eq!(mm.means()[0], (1.0f64 / 3.0 * 3.0) / 3.0);
    }

    /// The straightforward form of the moving mean (zeroed ring, one strided pass per channel
    /// at each wrap): the optimised one must give the same bits, across episodes too.
    struct ReferenceMean {
        n: usize,
        window: usize,
        ring: Vec<f64>,
        sum: Vec<f64>,
        pos: usize,
        filled: usize,
    }

    impl ReferenceMean {
        fn push(&mut self, x: &[f64]) -> Vec<f64> {
            let slot = &mut self.ring[self.pos * self.n..(self.pos + 1) * self.n];
            for ((s, old), &v) in self.sum.iter_mut().zip(slot.iter_mut()).zip(x) {
                *s += v - *old;
                *old = v;
            }
            self.pos += 1;
            if self.filled < self.window {
                self.filled += 1;
            }
            if self.pos == self.window {
                self.pos = 0;
                for (c, s) in self.sum.iter_mut().enumerate() {
                    *s = (0..self.window).map(|k| self.ring[k * self.n + c]).sum();
                }
            }
            self.sum
                .iter()
                .map(|s| s * (1.0 / self.filled as f64))
                .collect()
        }
    }

    #[test]
    fn moving_mean_matches_the_straightforward_form_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (n, window) in [(1, 1), (3, 7), (21, 50), (7, 64)] {
            let mut mm = MovingMean::new(n, window);
            for episode in 0..3 {
                let mut r = ReferenceMean {
                    n,
                    window,
                    ring: vec![0.0; n * window],
                    sum: vec![0.0; n],
                    pos: 0,
                    filled: 0,
                };
                mm.clear();
                // episodes of different lengths leave the ring part-stale for the next one
                for _ in 0..(5 * window + 3 * episode + 1) {
                    let x: Vec<f64> = (0..n)
                        .map(|c| 3.0 * c as f64 + rng.random_range(-1.0..1.0))
                        .collect();
                    let want = r.push(&x);
                    let got = mm.push(&x);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(got), bits(&want), "n {n} window {window}");
                }
            }
        }
        let mut empty = MovingMean::new(0, 4);
        for _ in 0..9 {
            assert!(empty.push(&[]).is_empty());
        }
    }

    #[test]
    fn accumulator_matches_direct_formula() {
        // A sine of amplitude a_i on probe i: <u'^2> -> a_i^2 / 2 once the window averages the mean.
        let spec = CostSpec {
            dt: 1e-3,
            tau: 1.0,
            settle: 1.0,
            t_eval: 4.0,
        };
        let amps = [0.5, 1.0, 2.0, 1.0];
        let mut acc = CostAccumulator::new(4, spec).unwrap();
        let mut u = [0.0; 4];
        for t in 0..spec.total_ticks() + 100 {
            let s = (2.0 * std::f64::consts::PI * 10.0 * t as f64 * 1e-3).sin();
            for (ui, a) in u.iter_mut().zip(amps) {
                *ui = 7.0 + a * s;
            }
            acc.feed(&u);
        }
        assert_eq!(acc.counted(), 4000);
        let k: f64 = amps.iter().map(|a| a * a / 2.0).sum();
        assert!((acc.k() - k).abs() < 1e-3 * k, "{} vs {k}", acc.k());
        assert!((acc.w() - 2.0 * k / 2.0).abs() < 1e-2);
        let c = acc.costs();
        assert!((c.profile[2] - 2.0).abs() < 1e-2);
    }

    #[test]
    fn settle_ticks_are_not_accumulated() {
        let spec = CostSpec {
            dt: 1.0,
            tau: 1.0,
            settle: 3.0,
            t_eval: 2.0,
        };
        let mut acc = CostAccumulator::new(1, spec).unwrap();
        // With tau = 1 sample, u' = 0 always: K must be 0 whatever the values.
        for v in [1.0, 100.0, -5.0, 2.0, 3.0] {
            acc.feed(&[v]);
        }
        assert!(acc.is_complete());
        assert_eq!(acc.k(), 0.0);
        assert_eq!(acc.w(), 0.0);
    }

    #[test]
    fn bad_spec_is_rejected() {
        let bad = CostSpec {
            tau: 0.0,
            ..CostSpec::default()
        };
        assert!(matches!(
            CostAccumulator::new(3, bad),
            Err(CostError::NotPositive { field: "tau", .. })
        ));
        assert_eq!(
            CostAccumulator::new(0, CostSpec::default()).err(),
            Some(CostError::NoProbes)
        );
        let bad = CostSpec {
            settle: f64::NAN,
            ..CostSpec::default()
        };
        assert!(bad.validate().is_err());
    }

    #[test]
    fn goal_convention() {
        assert_eq!(Goal::MaxK.cost(2.0), 0.5);
        assert_eq!(Goal::MinK.cost(0.7), 0.7);
        assert_eq!(Goal::MaxW.cost(f64::NAN), BAD_COST);
        assert_eq!(Goal::MaxK.cost(-1.0), BAD_COST);
        assert!(Goal::MaxW.better(2.0, 1.5));
        assert!(Goal::MinW.better(0.8, 1.0));
        assert_eq!(Goal::parse("MaxK"), Some(Goal::MaxK));
        assert_eq!(Goal::parse("min-w"), Some(Goal::MinW));
        assert_eq!(Goal::parse("maximum"), None);
        assert_eq!(Goal::MaxK.j_of_cost(Goal::MaxK.cost(2.5)), 2.5);
        assert!(j_k(1.0, 0.0).is_nan());
        assert_eq!(j_w(3.0, 1.5), 2.0);
    }
}
