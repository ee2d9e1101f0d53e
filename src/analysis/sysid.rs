//! Linear system identification from input/output records: OKID (observer/Kalman filter
//! identification) for the Markov parameters, a tanh taper, ERA (the eigensystem realization
//! algorithm) for a discrete state-space model of chosen order, and what the model is used for:
//! its impulse response, the simulation of a given input with the error per output, Bode
//! magnitude and phase, and the kinetic energy it predicts for periodic on/off forcing.
//!
//! Slices in, numbers out: records are sample-major (`u[k * q + j]`, `y[k * p + i]`), sampled at
//! one period `dt`. The linear algebra is nalgebra's (Householder QR, SVD, Schur); nothing here
//! hand-writes a decomposition, and nothing here may know about a plant, a campaign or GP.
//!
//! Conventions: the model is `x(k+1) = A x(k) + B u(k)`, `y(k) = C x(k) + D u(k)`; its Markov
//! parameters are `Y_0 = D`, `Y_k = C A^(k-1) B` (the response at sample `k` to a unit pulse of
//! one sample at 0).

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why an identification step could not be made.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum SysidError {
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("{field} = {value} is out of range: {allowed}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        allowed: &'static str,
    },
    #[error("{0} holds a non-finite value")]
    NotFinite(&'static str),
    #[error(
        "the record is too short: {samples} samples for {unknowns} unknowns per output (observer order {order})"
    )]
    TooShort {
        samples: usize,
        unknowns: usize,
        order: usize,
    },
    #[error("{0}")]
    Degenerate(&'static str),
}

fn check_finite(x: &[f64], what: &'static str) -> Result<(), SysidError> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(SysidError::NotFinite(what))
    }
}

/// Block means of `factor` consecutive samples of a sample-major record of `channels` channels
/// (an incomplete last block is dropped): the coarsening of a 1 kHz record to a longer step,
/// which is also the anti-alias filter of that step (a moving average).
pub fn coarsen(x: &[f64], channels: usize, factor: usize) -> Result<Vec<f64>, SysidError> {
    if channels == 0 || factor == 0 {
        return Err(SysidError::OutOfRange {
            field: "channels, factor",
            value: 0.0,
            allowed: ">= 1",
        });
    }
    if !x.len().is_multiple_of(channels) {
        return Err(SysidError::Shape {
            what: "record",
            expected: x.len() / channels * channels,
            got: x.len(),
        });
    }
    let n = x.len() / channels / factor;
    let mut out = vec![0.0; n * channels];
    let inv = 1.0 / factor as f64;
    for k in 0..n {
        let o = &mut out[k * channels..(k + 1) * channels];
        for s in 0..factor {
            let row = &x[(k * factor + s) * channels..(k * factor + s + 1) * channels];
            for (a, &v) in o.iter_mut().zip(row) {
                *a += v;
            }
        }
        o.iter_mut().for_each(|a| *a *= inv);
    }
    Ok(out)
}

/// Markov parameters `Y_0 = D, Y_1, ..., Y_{m-1}`, each `p x q`.
#[derive(Clone, Debug, PartialEq)]
pub struct Markov {
    pub p: usize,
    pub q: usize,
    pub blocks: Vec<DMatrix<f64>>,
}

impl Markov {
    /// The impulse response of output `i` to input `j`: `Y_k[i, j]` for every `k`.
    pub fn response(&self, i: usize, j: usize) -> Vec<f64> {
        self.blocks.iter().map(|b| b[(i, j)]).collect()
    }
    pub fn len(&self) -> usize {
        self.blocks.len()
    }
    pub fn is_empty(&self) -> bool {
        self.blocks.is_empty()
    }
}

/// The tanh taper applied to the Markov parameters before ERA: `w_k = (1 - tanh((k - c) / s)) / 2`
/// with `c = center * m` and `s = width * m` for `m` parameters (`w ~ 1` before the centre, `~ 0`
/// at the end). Noise in the tail of an identified impulse response is what ERA would otherwise
/// fit with spurious slow modes; an abrupt truncation would put a step into the Hankel matrix.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Taper {
    /// Centre of the roll-off as a fraction of the number of Markov parameters.
    pub center: f64,
    /// Width of the roll-off as a fraction of the number of Markov parameters.
    pub width: f64,
}

impl Default for Taper {
    fn default() -> Self {
        Taper {
            center: 0.7,
            width: 0.1,
        }
    }
}

impl Taper {
    /// The weight of Markov parameter `k` of `m` (`Y_0 = D` is never tapered).
    pub fn weight(&self, k: usize, m: usize) -> f64 {
        if k == 0 {
            return 1.0;
        }
        let m = m as f64;
        0.5 * (1.0 - ((k as f64 - self.center * m) / (self.width * m)).tanh())
    }
    pub fn validate(&self) -> Result<(), SysidError> {
        if !(self.center.is_finite() && self.center > 0.0 && self.center <= 1.0) {
            return Err(SysidError::OutOfRange {
                field: "taper.center",
                value: self.center,
                allowed: "0 < center <= 1 (a fraction of the Markov parameters)",
            });
        }
        if !(self.width.is_finite() && self.width > 0.0 && self.width <= 1.0) {
            return Err(SysidError::OutOfRange {
                field: "taper.width",
                value: self.width,
                allowed: "0 < width <= 1",
            });
        }
        Ok(())
    }
    /// A copy of `markov` with every block weighted.
    pub fn apply(&self, markov: &Markov) -> Markov {
        let m = markov.len();
        Markov {
            p: markov.p,
            q: markov.q,
            blocks: markov
                .blocks
                .iter()
                .enumerate()
                .map(|(k, b)| b * self.weight(k, m))
                .collect(),
        }
    }
}

/// What OKID fits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OkidOptions {
    /// Observer order `l`: how many past samples of `u` and `y` predict `y(k)`. A deadbeat
    /// observer of a system of order `n` with `p` outputs needs `l p >= n`; a transport delay
    /// of `d` samples needs `l > d` on top.
    pub observer_order: usize,
    /// Number of system Markov parameters recovered (`Y_0 .. Y_{m-1}`), may exceed `l`.
    pub markov: usize,
    /// Relative singular-value threshold of the least-squares solve (directions of the
    /// regressor below `rcond * sigma_max` are dropped rather than amplified).
    pub rcond: f64,
}

impl Default for OkidOptions {
    fn default() -> Self {
        OkidOptions {
            observer_order: 40,
            markov: 100,
            rcond: 1e-10,
        }
    }
}

/// The result of OKID.
#[derive(Clone, Debug, PartialEq)]
pub struct Okid {
    /// System Markov parameters (untapered).
    pub markov: Markov,
    /// Rms of the observer's one-step prediction residual per output (in-sample).
    pub residual_rms: Vec<f64>,
    /// Numerical rank of the regressor (of its `q + l (q + p)` columns).
    pub rank: usize,
    pub unknowns: usize,
}

/// OKID: fit the observer Markov parameters by least squares and recover the system's.
///
/// The observer form `y(k) = D u(k) + sum_{i=1..l} (Ybar1_i u(k-i) + Ybar2_i y(k-i))` is linear
/// in its parameters; it is fitted over every `k >= l` by Householder QR of the regressor and an
/// SVD of its triangular factor (rank-revealing, thresholded at `rcond`). Substituting
/// `y = sum_j Y_j u(k - j)` gives the system Markov parameters exactly:
/// `Y_k = [k = 0] D + Ybar1_k + sum_{i=1..min(k,l)} Ybar2_i Y_{k-i}`.
pub fn okid(
    u: &[f64],
    y: &[f64],
    q: usize,
    p: usize,
    opts: &OkidOptions,
) -> Result<Okid, SysidError> {
    if q == 0 || p == 0 {
        return Err(SysidError::Degenerate(
            "OKID needs at least one input and output",
        ));
    }
    let n = u.len() / q;
    if u.len() != n * q || y.len() != n * p {
        return Err(SysidError::Shape {
            what: "outputs (samples x p)",
            expected: n * p,
            got: y.len(),
        });
    }
    check_finite(u, "the input record")?;
    check_finite(y, "the output record")?;
    let l = opts.observer_order;
    if l == 0 || opts.markov == 0 {
        return Err(SysidError::OutOfRange {
            field: "observer_order, markov",
            value: 0.0,
            allowed: ">= 1",
        });
    }
    if !(opts.rcond.is_finite() && opts.rcond >= 0.0 && opts.rcond < 1.0) {
        return Err(SysidError::OutOfRange {
            field: "rcond",
            value: opts.rcond,
            allowed: "0 <= rcond < 1",
        });
    }
    let unknowns = q + l * (q + p);
    let rows = n.saturating_sub(l);
    if rows < 2 * unknowns {
        return Err(SysidError::TooShort {
            samples: n,
            unknowns,
            order: l,
        });
    }
    // Regressor, one row per predicted sample: [u(k), u(k-1), y(k-1), ..., u(k-l), y(k-l)].
    let mut phi = DMatrix::<f64>::zeros(rows, unknowns);
    let mut yt = DMatrix::<f64>::zeros(rows, p);
    for r in 0..rows {
        let k = r + l;
        for j in 0..q {
            phi[(r, j)] = u[k * q + j];
        }
        for i in 1..=l {
            let c0 = q + (i - 1) * (q + p);
            for j in 0..q {
                phi[(r, c0 + j)] = u[(k - i) * q + j];
            }
            for o in 0..p {
                phi[(r, c0 + q + o)] = y[(k - i) * p + o];
            }
        }
        for o in 0..p {
            yt[(r, o)] = y[k * p + o];
        }
    }
    // Least squares by QR: min |phi theta - yt| = min |R theta - Q^T yt| over the first
    // `unknowns` rows; the SVD of R (small) then gives the rank and a pseudo-inverse solve.
    let qr = phi.clone().qr();
    let mut qty = yt.clone();
    qr.q_tr_mul(&mut qty);
    let rhs = qty.rows(0, unknowns).into_owned();
    let svd = nalgebra::SVD::new(qr.r(), true, true);
    let smax = svd.singular_values.iter().cloned().fold(0.0, f64::max);
    if smax.is_nan() || smax <= 0.0 {
        return Err(SysidError::Degenerate("the regressor is zero"));
    }
    let eps = opts.rcond * smax;
    let rank = svd.rank(eps);
    let theta = svd
        .solve(&rhs, eps)
        .map_err(|_| SysidError::Degenerate("the least-squares solve failed"))?;
    let resid = &yt - &phi * &theta;
    let residual_rms = (0..p)
        .map(|o| (resid.column(o).norm_squared() / rows as f64).sqrt())
        .collect();
    // theta is unknowns x p: row c of theta is the coefficient of regressor column c.
    let d = theta.rows(0, q).transpose();
    let ybar1 = |i: usize| theta.rows(q + (i - 1) * (q + p), q).transpose(); // p x q
    let ybar2 = |i: usize| theta.rows(q + (i - 1) * (q + p) + q, p).transpose(); // p x p
    let mut blocks: Vec<DMatrix<f64>> = Vec::with_capacity(opts.markov);
    blocks.push(d);
    for k in 1..opts.markov {
        let mut yk = if k <= l {
            ybar1(k)
        } else {
            DMatrix::zeros(p, q)
        };
        for i in 1..=k.min(l) {
            yk += ybar2(i) * &blocks[k - i];
        }
        blocks.push(yk);
    }
    Ok(Okid {
        markov: Markov { p, q, blocks },
        residual_rms,
        rank,
        unknowns,
    })
}

/// The response of the finite impulse response `markov` (`Y_0 .. Y_{m-1}`, no state) to `u`
/// (sample-major, `n x q`) from rest: `y(k) = sum_{j < m, j <= k} Y_j u(k - j)` (`n x p`). Used
/// to judge OKID's Markov parameters as a model on their own, before ERA truncates them.
pub fn fir_response(markov: &Markov, u: &[f64]) -> Result<Vec<f64>, SysidError> {
    let (p, q) = (markov.p, markov.q);
    if q == 0 || !u.len().is_multiple_of(q) {
        return Err(SysidError::Shape {
            what: "input record (samples x q)",
            expected: u.len() / q.max(1) * q,
            got: u.len(),
        });
    }
    let n = u.len() / q;
    let mut y = vec![0.0; n * p];
    for (j, yj) in markov.blocks.iter().enumerate() {
        for k in j..n {
            let uk = &u[(k - j) * q..(k - j + 1) * q];
            let out = &mut y[k * p..(k + 1) * p];
            for (i, o) in out.iter_mut().enumerate() {
                for (l, &v) in uk.iter().enumerate() {
                    *o += yj[(i, l)] * v;
                }
            }
        }
    }
    Ok(y)
}

/// A discrete-time state-space model with sample period `dt`.
#[derive(Clone, Debug, PartialEq)]
pub struct StateSpace {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: DMatrix<f64>,
    pub dt: f64,
}

impl StateSpace {
    pub fn order(&self) -> usize {
        self.a.nrows()
    }
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }

    /// Check the dimensions agree and every entry is finite.
    pub fn validate(&self) -> Result<(), SysidError> {
        let n = self.a.nrows();
        let shapes = [
            ("A", self.a.shape(), (n, n)),
            ("B", self.b.shape(), (n, self.b.ncols())),
            ("C", self.c.shape(), (self.c.nrows(), n)),
            ("D", self.d.shape(), (self.c.nrows(), self.b.ncols())),
        ];
        for (what, got, want) in shapes {
            if got != want {
                return Err(SysidError::Shape {
                    what,
                    expected: want.0 * want.1,
                    got: got.0 * got.1,
                });
            }
        }
        for (m, what) in [
            (&self.a, "A"),
            (&self.b, "B"),
            (&self.c, "C"),
            (&self.d, "D"),
        ] {
            check_finite(m.as_slice(), what)?;
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(SysidError::OutOfRange {
                field: "dt",
                value: self.dt,
                allowed: "> 0 s",
            });
        }
        Ok(())
    }

    /// The first `m` Markov parameters `D, CB, CAB, ...`.
    pub fn markov(&self, m: usize) -> Markov {
        let mut blocks = Vec::with_capacity(m);
        if m > 0 {
            blocks.push(self.d.clone());
        }
        let mut ab = self.b.clone();
        for _ in 1..m {
            blocks.push(&self.c * &ab);
            ab = &self.a * ab;
        }
        Markov {
            p: self.n_outputs(),
            q: self.n_inputs(),
            blocks,
        }
    }

    /// Eigenvalues of A (discrete-time poles), by nalgebra's real Schur form.
    pub fn eigenvalues(&self) -> Vec<Complex<f64>> {
        self.a.complex_eigenvalues().iter().copied().collect()
    }

    /// Largest pole modulus (< 1: stable).
    pub fn spectral_radius(&self) -> f64 {
        self.eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    /// Simulate from the zero state: `u` sample-major (`n x q`), returns `y` (`n x p`).
    pub fn simulate(&self, u: &[f64]) -> Result<Vec<f64>, SysidError> {
        self.validate()?;
        let (q, p, r) = (self.n_inputs(), self.n_outputs(), self.order());
        if q == 0 || !u.len().is_multiple_of(q) {
            return Err(SysidError::Shape {
                what: "input record (samples x q)",
                expected: u.len() / q.max(1) * q,
                got: u.len(),
            });
        }
        let n = u.len() / q;
        let mut y = vec![0.0; n * p];
        let mut x = nalgebra::DVector::<f64>::zeros(r);
        let mut xn = nalgebra::DVector::<f64>::zeros(r);
        for k in 0..n {
            let uk = nalgebra::DVector::from_column_slice(&u[k * q..(k + 1) * q]);
            let yk = &self.c * &x + &self.d * &uk;
            y[k * p..(k + 1) * p].copy_from_slice(yk.as_slice());
            xn.gemv(1.0, &self.a, &x, 0.0);
            xn.gemv(1.0, &self.b, &uk, 1.0);
            std::mem::swap(&mut x, &mut xn);
        }
        Ok(y)
    }

    /// The transfer matrix `G(z) = C (zI - A)^-1 B + D` at `z = exp(i 2 pi f dt)` (`p x q`).
    /// `None` when `zI - A` is singular (a pole on the unit circle at `f`) or the model does not
    /// pass [`Self::validate`].
    pub fn frequency_response(&self, f_hz: f64) -> Option<DMatrix<Complex<f64>>> {
        self.validate().ok()?;
        let r = self.order();
        let z = Complex::from_polar(1.0, 2.0 * std::f64::consts::PI * f_hz * self.dt);
        let cplx = |m: &DMatrix<f64>| m.map(|v| Complex::new(v, 0.0));
        let mut zi_a = -cplx(&self.a);
        for i in 0..r {
            zi_a[(i, i)] += z;
        }
        let x = zi_a.lu().solve(&cplx(&self.b))?;
        Some(cplx(&self.c) * x + cplx(&self.d))
    }

    /// The Nyquist frequency `1 / (2 dt)` (Hz).
    pub fn nyquist(&self) -> f64 {
        0.5 / self.dt
    }
}

/// How ERA builds its Hankel matrix and which order it keeps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EraOptions {
    /// Model order r.
    pub order: usize,
    /// Block rows of the Hankel matrix (`None`: half the Markov parameters after `D`).
    pub rows: Option<usize>,
    /// Block columns (`None`: the rest).
    pub cols: Option<usize>,
}

impl Default for EraOptions {
    fn default() -> Self {
        EraOptions {
            order: 15,
            rows: None,
            cols: None,
        }
    }
}

/// The result of ERA.
#[derive(Clone, Debug, PartialEq)]
pub struct Era {
    pub model: StateSpace,
    /// Every singular value of the Hankel matrix H(0), descending: their decay says how many
    /// states the data support.
    pub hankel_singular_values: Vec<f64>,
    pub rows: usize,
    pub cols: usize,
}

/// ERA: the SVD `H0 = U S V^T` of the block Hankel matrix `H0[i, j] = Y_{1+i+j}`, truncated to
/// the order, and the shifted `H1[i, j] = Y_{2+i+j}` give the balanced realisation
/// `A = S^-1/2 U^T H1 V S^-1/2`, `B` = the first `q` columns of `S^1/2 V^T`, `C` = the first
/// `p` rows of `U S^1/2`, `D = Y_0`.
pub fn era(markov: &Markov, dt: f64, opts: &EraOptions) -> Result<Era, SysidError> {
    let (p, q, m) = (markov.p, markov.q, markov.len());
    if m < 3 {
        return Err(SysidError::Degenerate(
            "ERA needs at least three Markov parameters",
        ));
    }
    // H1 reaches Y_{rows + cols}: rows + cols <= m - 1.
    let avail = m - 1;
    let rows = opts.rows.unwrap_or(avail / 2);
    let cols = opts.cols.unwrap_or(avail - rows);
    if rows == 0 || cols == 0 || rows + cols > avail {
        return Err(SysidError::OutOfRange {
            field: "era rows + cols",
            value: (rows + cols) as f64,
            allowed: "rows, cols >= 1 and rows + cols <= Markov parameters - 1",
        });
    }
    let r = opts.order;
    if r == 0 || r > (rows * p).min(cols * q) {
        return Err(SysidError::OutOfRange {
            field: "order",
            value: r as f64,
            allowed: "1 <= order <= min(rows p, cols q) of the Hankel matrix",
        });
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SysidError::OutOfRange {
            field: "dt",
            value: dt,
            allowed: "> 0 s",
        });
    }
    for b in &markov.blocks {
        if b.shape() != (p, q) {
            return Err(SysidError::Shape {
                what: "a Markov parameter (p x q)",
                expected: p * q,
                got: b.len(),
            });
        }
        check_finite(b.as_slice(), "the Markov parameters")?;
    }
    let mut h0 = DMatrix::<f64>::zeros(rows * p, cols * q);
    let mut h1 = DMatrix::<f64>::zeros(rows * p, cols * q);
    for i in 0..rows {
        for j in 0..cols {
            h0.view_mut((i * p, j * q), (p, q))
                .copy_from(&markov.blocks[1 + i + j]);
            h1.view_mut((i * p, j * q), (p, q))
                .copy_from(&markov.blocks[2 + i + j]);
        }
    }
    let svd = nalgebra::SVD::new(h0, true, true);
    let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    let (Some(u), Some(vt)) = (svd.u.as_ref(), svd.v_t.as_ref()) else {
        return Err(SysidError::Degenerate(
            "the SVD returned no singular vectors",
        ));
    };
    if sv[r - 1].is_nan() || sv[r - 1] <= 0.0 {
        return Err(SysidError::Degenerate(
            "the Hankel matrix has fewer nonzero singular values than the order",
        ));
    }
    let ur = u.columns(0, r);
    let vr_t = vt.rows(0, r);
    let s_half = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        r,
        sv[..r].iter().map(|s| s.sqrt()),
    ));
    let s_mhalf = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        r,
        sv[..r].iter().map(|s| 1.0 / s.sqrt()),
    ));
    let a = &s_mhalf * ur.transpose() * &h1 * vr_t.transpose() * &s_mhalf;
    let b = (&s_half * vr_t).columns(0, q).into_owned();
    let c = (ur * &s_half).rows(0, p).into_owned();
    let model = StateSpace {
        a,
        b,
        c,
        d: markov.blocks[0].clone(),
        dt,
    };
    model.validate()?;
    Ok(Era {
        model,
        hankel_singular_values: sv,
        rows,
        cols,
    })
}

/// Normalised rms error per channel, `|y_i - yhat_i| / |y_i|` over the samples of a
/// sample-major record of `channels` channels (1 = no better than predicting zero; NaN for a
/// channel that is zero throughout).
pub fn nrmse(y: &[f64], yhat: &[f64], channels: usize) -> Result<Vec<f64>, SysidError> {
    if channels == 0 || y.len() != yhat.len() || !y.len().is_multiple_of(channels) {
        return Err(SysidError::Shape {
            what: "prediction (same shape as the record)",
            expected: y.len(),
            got: yhat.len(),
        });
    }
    let mut e = vec![0.0; channels];
    let mut s = vec![0.0; channels];
    for (k, (a, b)) in y.iter().zip(yhat).enumerate() {
        e[k % channels] += (a - b) * (a - b);
        s[k % channels] += a * a;
    }
    Ok(e.iter()
        .zip(&s)
        .map(|(e, s)| if *s > 0.0 { (e / s).sqrt() } else { f64::NAN })
        .collect())
}

/// The same error over all channels together, `|y - yhat| / |y|` (energy-weighted).
pub fn nrmse_total(y: &[f64], yhat: &[f64]) -> f64 {
    let e: f64 = y.iter().zip(yhat).map(|(a, b)| (a - b) * (a - b)).sum();
    let s: f64 = y.iter().map(|a| a * a).sum();
    (e / s).sqrt()
}

/// Bode diagram of one input to every output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bode {
    pub freq_hz: Vec<f64>,
    /// `|G_i(f)|` per output `i`, then per frequency (output units per input unit).
    pub magnitude: Vec<Vec<f64>>,
    /// `arg G_i(f)` in radians, unwrapped along the frequency grid (continuous from the first
    /// frequency, whose value lies in (-pi, pi]).
    pub phase_rad: Vec<Vec<f64>>,
}

/// Bode magnitude and phase of input `input` to every output at `freqs` (Hz, ascending, below
/// the Nyquist frequency).
pub fn bode(model: &StateSpace, freqs: &[f64], input: usize) -> Result<Bode, SysidError> {
    if input >= model.n_inputs() {
        return Err(SysidError::OutOfRange {
            field: "input",
            value: input as f64,
            allowed: "an input of the model",
        });
    }
    model.validate()?;
    let p = model.n_outputs();
    let mut magnitude: Vec<Vec<f64>> = vec![Vec::with_capacity(freqs.len()); p];
    let mut phase: Vec<Vec<f64>> = vec![Vec::with_capacity(freqs.len()); p];
    for &f in freqs {
        if !(f.is_finite() && f >= 0.0 && f < model.nyquist()) {
            return Err(SysidError::OutOfRange {
                field: "frequency",
                value: f,
                allowed: "0 <= f < the Nyquist frequency 1/(2 dt)",
            });
        }
        let g = model
            .frequency_response(f)
            .ok_or(SysidError::Degenerate("a pole lies on the unit circle"))?;
        for i in 0..p {
            let z = g[(i, input)];
            magnitude[i].push(z.norm());
            let mut ph = z.arg();
            if let Some(&prev) = phase[i].last() {
                // Unwrap: the nearest 2 pi branch to the previous frequency's phase.
                let tau = 2.0 * std::f64::consts::PI;
                ph += tau * ((prev - ph) / tau).round();
            }
            phase[i].push(ph);
        }
    }
    Ok(Bode {
        freq_hz: freqs.to_vec(),
        magnitude,
        phase_rad: phase,
    })
}

/// The coherent kinetic energy the model predicts for on/off square-wave forcing of input
/// `input` at frequency `f` with duty cycle `dc` (on for the first `dc` of every period), summed
/// over the outputs: `K_model = sum_i sum_{n >= 1, n f < f_N} 2 |c_n|^2 |G_i(n f)|^2` with the
/// square wave's Fourier coefficients `|c_n| = |sin(pi n dc)| / (pi n)` (two-sided, so
/// `sum_n 2 |c_n|^2 = dc (1 - dc)`, the wave's variance) and `f_N` the model's Nyquist
/// frequency. The mean `dc` (harmonic 0) is left out: it shifts the means, which u' removes.
/// Harmonics at or above `f_N` are not represented by a model sampled at `dt`; the share of the
/// wave's variance they carry is returned too (`(K_model, dropped share)`).
pub fn square_wave_energy(
    model: &StateSpace,
    f: f64,
    dc: f64,
    input: usize,
) -> Result<(f64, f64), SysidError> {
    if !(f.is_finite() && f > 0.0 && f < model.nyquist()) {
        return Err(SysidError::OutOfRange {
            field: "f",
            value: f,
            allowed: "0 < f < the Nyquist frequency 1/(2 dt)",
        });
    }
    if !(dc.is_finite() && dc > 0.0 && dc < 1.0) {
        return Err(SysidError::OutOfRange {
            field: "dc",
            value: dc,
            allowed: "0 < dc < 1",
        });
    }
    if input >= model.n_inputs() {
        return Err(SysidError::OutOfRange {
            field: "input",
            value: input as f64,
            allowed: "an input of the model",
        });
    }
    model.validate()?;
    // A bound on the work: the harmonics below Nyquist number nyquist / f.
    if model.nyquist() / f > 1e6 {
        return Err(SysidError::OutOfRange {
            field: "f",
            value: f,
            allowed: "f >= 1e-6 of the Nyquist frequency (at most a million harmonics)",
        });
    }
    let pi = std::f64::consts::PI;
    let (mut k, mut kept) = (0.0, 0.0);
    let mut n = 1usize;
    while (n as f64) * f < model.nyquist() {
        let c2 = ((pi * n as f64 * dc).sin() / (pi * n as f64)).powi(2);
        let g = model
            .frequency_response(n as f64 * f)
            .ok_or(SysidError::Degenerate("a pole lies on the unit circle"))?;
        let g2: f64 = (0..model.n_outputs())
            .map(|i| g[(i, input)].norm_sqr())
            .sum();
        k += 2.0 * c2 * g2;
        kept += 2.0 * c2;
        n += 1;
    }
    let var = dc * (1.0 - dc);
    Ok((k, ((var - kept) / var).max(0.0)))
}

/// `J_model(f, dc) = (K_u + K_model(f, dc)) / K_u`: the open-loop map's J_K as the linear model
/// predicts it. The model is identified from phase-averaged records, so it describes only the
/// fluctuation locked to the actuation; the turbulence that is not locked to it is the unforced
/// flow's, `K_u`. If the flow responded linearly, a forced run's K would be the unforced K plus
/// the coherent energy ([`square_wave_energy`]), uncorrelated with each other, and J_K the ratio
/// above. Hence `J_model >= 1` by construction: a linear model cannot predict forcing that
/// *lowers* the turbulence (lock-on that starves the incoherent fluctuations), one reason it
/// can fail for this flow. `k_u` must be measured with the same u' (same tau, probes and units)
/// as the records the model came from.
pub fn j_model(
    model: &StateSpace,
    f: f64,
    dc: f64,
    input: usize,
    k_u: f64,
) -> Result<f64, SysidError> {
    if !(k_u.is_finite() && k_u > 0.0) {
        return Err(SysidError::OutOfRange {
            field: "k_u",
            value: k_u,
            allowed: "> 0 (the unforced K)",
        });
    }
    let (k, _) = square_wave_energy(model, f, dc, input)?;
    Ok((k_u + k) / k_u)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, dt: f64) -> StateSpace {
        StateSpace {
            a: DMatrix::from_element(1, 1, a),
            b: DMatrix::from_element(1, 1, 1.0),
            c: DMatrix::from_element(1, 1, 1.0 - a),
            d: DMatrix::zeros(1, 1),
            dt,
        }
    }

    #[test]
    fn coarsen_takes_block_means_and_drops_the_tail() {
        let x = [1.0, 10.0, 3.0, 30.0, 5.0, 50.0, 7.0, 70.0, 9.0, 90.0];
        let c = coarsen(&x, 2, 2).expect("shape");
        assert_eq!(c, vec![2.0, 20.0, 6.0, 60.0]);
        assert!(coarsen(&x[..9], 2, 2).is_err());
    }

    #[test]
    fn markov_simulation_and_frequency_response_agree() {
        let m = first_order(0.8, 1e-3);
        let mk = m.markov(5);
        let pulse = [1.0, 0.0, 0.0, 0.0, 0.0];
        let y = m.simulate(&pulse).expect("shape");
        for (k, b) in mk.blocks.iter().enumerate() {
            assert!((b[(0, 0)] - y[k]).abs() < 1e-15);
        }
        // 60 Markov parameters of a pole at 0.8 (0.8^60 ~ 1e-6) as an FIR filter.
        let u: Vec<f64> = (0..40).map(|k| ((k * 7 % 5) as f64) - 2.0).collect();
        let fir = fir_response(&m.markov(60), &u).expect("shape");
        let sim = m.simulate(&u).expect("shape");
        assert!(fir.iter().zip(&sim).all(|(a, b)| (a - b).abs() < 1e-12));
        // DC gain of (1-a)/(z-a) is 1; at Nyquist (z = -1) it is (1-a)/(1+a).
        let g0 = m.frequency_response(0.0).expect("regular")[(0, 0)];
        assert!((g0.re - 1.0).abs() < 1e-12 && g0.im.abs() < 1e-12);
        assert!((m.spectral_radius() - 0.8).abs() < 1e-12);
    }

    #[test]
    fn square_wave_energy_of_a_unit_gain_is_the_wave_variance() {
        // D = 1, no dynamics: K is the variance of the square wave minus the harmonics beyond
        // Nyquist, which the second number reports.
        let m = StateSpace {
            a: DMatrix::zeros(1, 1),
            b: DMatrix::zeros(1, 1),
            c: DMatrix::zeros(1, 1),
            d: DMatrix::from_element(1, 1, 1.0),
            dt: 1e-5,
        };
        let (k, dropped) = square_wave_energy(&m, 10.0, 0.3, 0).expect("valid");
        let var = 0.3 * 0.7;
        assert!(
            ((k - var) / var - (-dropped)).abs() < 1e-12,
            "{k} {dropped}"
        );
        assert!(dropped < 1e-3, "{dropped}");
        let j = j_model(&m, 10.0, 0.3, 0, var).expect("valid");
        assert!((j - (1.0 + k / var)).abs() < 1e-15);
        assert!(square_wave_energy(&m, 0.0, 0.3, 0).is_err());
        assert!(square_wave_energy(&m, 10.0, 1.0, 0).is_err());
    }

    #[test]
    fn bode_unwraps_the_phase_of_a_delay() {
        // A pure delay of 3 samples: |G| = 1, phase -2 pi f 3 dt, continuous past -pi.
        let mut a = DMatrix::zeros(3, 3);
        a[(1, 0)] = 1.0;
        a[(2, 1)] = 1.0;
        let mut b = DMatrix::zeros(3, 1);
        b[(0, 0)] = 1.0;
        let mut c = DMatrix::zeros(1, 3);
        c[(0, 2)] = 1.0;
        let m = StateSpace {
            a,
            b,
            c,
            d: DMatrix::zeros(1, 1),
            dt: 1e-3,
        };
        let freqs: Vec<f64> = (0..50).map(|k| k as f64 * 9.0).collect();
        let bd = bode(&m, &freqs, 0).expect("valid");
        for (k, &f) in freqs.iter().enumerate() {
            assert!((bd.magnitude[0][k] - 1.0).abs() < 1e-12);
            let want = -2.0 * std::f64::consts::PI * f * 3e-3;
            assert!((bd.phase_rad[0][k] - want).abs() < 1e-9, "{f}");
        }
    }

    #[test]
    fn nrmse_of_zero_is_one() {
        let y = [1.0, 2.0, -1.0, 0.5];
        let e = nrmse(&y, &[0.0; 4], 2).expect("shape");
        assert_eq!(e, vec![1.0, 1.0]);
        assert!(nrmse(&y, &[0.0; 3], 2).is_err());
    }
}
