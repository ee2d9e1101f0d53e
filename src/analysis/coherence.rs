//! Coherence between two signals at one frequency (Welch's method with rustfft): how much of
//! `y` at `f` is a linear response to `x`, and with what delay. For a forced shear layer it says
//! whether a sensor sees the phase of the structures the forcing locks, or only their envelope.

use rustfft::{FftPlanner, num_complex::Complex};
use serde::Serialize;

/// Coherence of `y` with `x` at one frequency.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Coherence {
    /// The analysed frequency (Hz): the bin nearest the one asked for.
    pub f: f64,
    /// Magnitude-squared coherence `|P_xy|^2 / (P_xx P_yy)`, in [0, 1] (1: `y` is a linear,
    /// noise-free response of `x` at `f`).
    pub msc: f64,
    /// Phase of `y` relative to `x` at `f` (radians, in (-pi, pi]; negative: `y` lags).
    pub phase: f64,
    /// Welch segments averaged.
    pub segments: usize,
}

/// Welch's estimate at the frequency `f` (Hz) of signals sampled every `dt`: segments of
/// whole periods of `f` (so `f` falls on a bin) at least `min_segment_s` long, Hann window,
/// half overlap, means removed per segment. `None` when fewer than two segments fit or `f` is
/// not below the Nyquist frequency.
pub fn coherence_at(
    x: &[f64],
    y: &[f64],
    dt: f64,
    f: f64,
    min_segment_s: f64,
) -> Option<Coherence> {
    let n_all = x.len().min(y.len());
    if !(f > 0.0 && f < 0.5 / dt && dt > 0.0) {
        return None;
    }
    let periods = (min_segment_s * f).ceil().max(1.0);
    let n = (periods / (f * dt)).round() as usize;
    if n < 4 || 2 * n > n_all + n / 2 {
        return None;
    }
    let bin = ((f * n as f64 * dt).round() as usize).min(n / 2);
    let window: Vec<f64> = (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
        .collect();
    let fft = FftPlanner::new().plan_fft_forward(n);
    let transform = |s: &[f64]| -> Complex<f64> {
        let m = s.iter().sum::<f64>() / n as f64;
        let mut buf: Vec<Complex<f64>> = s
            .iter()
            .zip(&window)
            .map(|(&v, &w)| Complex::new((v - m) * w, 0.0))
            .collect();
        fft.process(&mut buf);
        buf[bin]
    };
    let (mut pxx, mut pyy, mut pxy) = (0.0, 0.0, Complex::new(0.0, 0.0));
    let mut segments = 0;
    let mut start = 0;
    while start + n <= n_all {
        let (fx, fy) = (
            transform(&x[start..start + n]),
            transform(&y[start..start + n]),
        );
        pxx += fx.norm_sqr();
        pyy += fy.norm_sqr();
        pxy += fx.conj() * fy;
        segments += 1;
        start += n / 2;
    }
    if segments < 2 {
        return None;
    }
    let msc = if pxx > 0.0 && pyy > 0.0 {
        (pxy.norm_sqr() / (pxx * pyy)).min(1.0)
    } else {
        0.0
    };
    Some(Coherence {
        f: bin as f64 / (n as f64 * dt),
        msc,
        phase: pxy.arg(),
        segments,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn square(n: usize, f: f64, dt: f64) -> Vec<f64> {
        (0..n)
            .map(|k| {
                if (f * k as f64 * dt).fract() < 0.5 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn a_delayed_copy_is_fully_coherent_and_its_phase_is_the_delay() {
        let (dt, f, delay) = (1e-3, 20.0, 7);
        let x = square(10_000, f, dt);
        let y: Vec<f64> = (0..x.len())
            .map(|k| 0.3 * x[k.saturating_sub(delay)])
            .collect();
        let c = coherence_at(&x, &y, dt, f, 1.0).unwrap();
        assert_eq!(c.f, 20.0);
        assert!(c.msc > 0.999_999, "{c:?}");
        let want = -2.0 * std::f64::consts::PI * f * delay as f64 * dt;
        // Not to the last bit: the window does not move with the signal.
        assert!((c.phase - want).abs() < 1e-5, "{} vs {want}", c.phase);
        assert!(c.segments >= 18);
    }

    #[test]
    fn independent_noise_is_incoherent_and_added_noise_lowers_it() {
        let (dt, f) = (1e-3, 19.0);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let x = square(20_000, f, dt);
        let noise: Vec<f64> = (0..x.len()).map(|_| rng.random::<f64>() - 0.5).collect();
        let c = coherence_at(&x, &noise, dt, f, 1.0).unwrap();
        // About 1 / segments for independent signals.
        assert!(c.msc < 0.2, "{c:?}");
        let y: Vec<f64> = x.iter().zip(&noise).map(|(a, b)| a + 4.0 * b).collect();
        let d = coherence_at(&x, &y, dt, f, 1.0).unwrap();
        assert!(d.msc > c.msc && d.msc < 0.99, "{d:?}");
    }

    #[test]
    fn too_short_or_out_of_band_is_none() {
        let x = vec![0.0; 1000];
        assert!(coherence_at(&x, &x, 1e-3, 20.0, 1.0).is_none());
        assert!(coherence_at(&x, &x, 1e-3, 600.0, 0.01).is_none());
        assert!(coherence_at(&x, &x, 1e-3, 0.0, 0.01).is_none());
    }
}
