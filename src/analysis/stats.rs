//! Small statistics and actuator figures: mean, rms, standard deviation, duty cycle, the momentum
//! coefficient C_mu from a mass-flow record, and the actuation spectrum (rustfft) with its
//! dominant frequency. Slices in, numbers out; allocation is fine here (figures, once per run),
//! but nothing in this file is meant for the per-tick path.

use rustfft::{FftPlanner, num_complex::Complex};
use serde::{Deserialize, Serialize};

/// Arithmetic mean (NaN for an empty slice).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Switch-ons per second of an on/off command: its rises through 0.5 (NaN for an empty slice).
/// Next to the dominant frequency it says how cleanly a law switches: a square wave rises once
/// per period, a relay on a noisy sensor chatters several times.
pub fn switch_rate(command: &[f64], dt: f64) -> f64 {
    if command.is_empty() {
        return f64::NAN;
    }
    let rises = command
        .windows(2)
        .filter(|w| w[0] <= 0.5 && w[1] > 0.5)
        .count();
    rises as f64 / (command.len() as f64 * dt)
}

/// Root mean square `sqrt(<x^2>)` (NaN for an empty slice).
pub fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// Population standard deviation `sqrt(<(x - <x>)^2>)` (NaN for an empty slice).
pub fn std_dev(x: &[f64]) -> f64 {
    let m = mean(x);
    if x.is_empty() {
        return f64::NAN;
    }
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64).sqrt()
}

/// Share of time on: fraction of commands `> 0.5` (on/off commands are 0 or 1). NaN if empty.
pub fn duty_cycle(commands: &[f64]) -> f64 {
    if commands.is_empty() {
        return f64::NAN;
    }
    commands.iter().filter(|&&c| c > 0.5).count() as f64 / commands.len() as f64
}

/// Momentum coefficient as docs/plant.md §1 defines it for the rig, `C_mu = <mdot> / (rho theta l_z U1)`,
/// from a record of the jets' total mass flow (kg/s), the density (kg/m^3), the trailing-edge
/// momentum thickness theta (m), the span l_z (m) and the high-speed velocity U1 (m/s).
pub fn c_mu(mass_flow: &[f64], rho: f64, theta: f64, span: f64, u1: f64) -> f64 {
    mean(mass_flow) / (rho * theta * span * u1)
}

/// One-sided power spectrum of a signal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Spectrum {
    /// Bin frequencies (Hz), `k / (n dt)` for `k = 0..=n/2`.
    pub freq: Vec<f64>,
    /// Power per bin (mean removed, Hann window; arbitrary but consistent units).
    pub power: Vec<f64>,
}

/// Per thread: one FFT planner (it keeps the plan of every length it has planned) and the Hann
/// window of the last length, so a worker evaluating one law after another plans its FFT and
/// computes its window once instead of per evaluation.
struct SpectrumCache {
    planner: FftPlanner<f64>,
    window: Vec<f64>,
}

thread_local! {
    static SPECTRUM_CACHE: std::cell::RefCell<SpectrumCache> =
        std::cell::RefCell::new(SpectrumCache {
            planner: FftPlanner::new(),
            window: Vec::new(),
        });
}

/// Hann window of length `n` (n >= 2).
fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos())
        .collect()
}

/// Power spectrum of `signal` sampled every `dt` seconds (mean removed, Hann-windowed FFT).
pub fn spectrum(signal: &[f64], dt: f64) -> Spectrum {
    let n = signal.len();
    if n < 2 {
        return Spectrum {
            freq: vec![0.0; n],
            power: vec![0.0; n],
        };
    }
    let m = mean(signal);
    let mut buf = SPECTRUM_CACHE.with_borrow_mut(|c| {
        if c.window.len() != n {
            c.window = hann(n);
        }
        let mut buf: Vec<Complex<f64>> = signal
            .iter()
            .zip(&c.window)
            .map(|(&v, &w)| Complex::new((v - m) * w, 0.0))
            .collect();
        c.planner.plan_fft_forward(n).process(&mut buf);
        buf
    });
    power_spectrum(&mut buf, dt)
}

/// One-sided power of a transformed signal of length `buf.len()`.
fn power_spectrum(buf: &mut [Complex<f64>], dt: f64) -> Spectrum {
    let n = buf.len();
    let half = n / 2 + 1;
    let norm = 1.0 / n as f64;
    let freq = (0..half).map(|k| k as f64 / (n as f64 * dt)).collect();
    let power = buf[..half]
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let p = c.norm_sqr() * norm;
            // Fold the negative frequencies into the one-sided spectrum.
            if k == 0 || (n.is_multiple_of(2) && k == n / 2) {
                p
            } else {
                2.0 * p
            }
        })
        .collect();
    Spectrum { freq, power }
}

/// Frequency (Hz) of the strongest non-zero bin of `signal`'s spectrum, refined by a parabola
/// through the peak and its neighbours; `None` for a constant or too-short signal.
///
/// The refinement needs two neighbours that are spectrum proper: at bin 1 the lower neighbour
/// is the DC bin (the mean is removed, what is left there is window leakage, often larger than
/// the peak, which sent the vertex below zero), and the Nyquist bin has no upper neighbour, so
/// both edges keep the bin frequency. Elsewhere the vertex is kept within half a bin of the peak.
pub fn dominant_frequency(signal: &[f64], dt: f64) -> Option<f64> {
    let s = spectrum(signal, dt);
    let (k, &p) = s
        .power
        .iter()
        .enumerate()
        .skip(1)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if p.is_nan() || p <= 0.0 {
        return None;
    }
    let df = s.freq.get(1).copied()?;
    let mut f = s.freq[k];
    if k >= 2 && k + 1 < s.power.len() {
        let (a, c) = (s.power[k - 1], s.power[k + 1]);
        let den = a - 2.0 * p + c;
        if den < 0.0 {
            f += (0.5 * (a - c) / den).clamp(-0.5, 0.5) * df;
        }
    }
    Some(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square wave rises once a period; a chattering command counts every rise.
    #[test]
    fn switch_rate_counts_rises_per_second() {
        let dt = 1e-3;
        // 10 Hz, 50 %, over 2 s: starts on, so the first period's rise is before the window.
        let square: Vec<f64> = (0..2000)
            .map(|k| f64::from(u8::from(k % 100 < 50)))
            .collect();
        assert!((switch_rate(&square, dt) - 9.5).abs() < 1e-12);
        // The same wave with one extra off-on flicker inside every on phase.
        let chatter: Vec<f64> = (0..2000)
            .map(|k| f64::from(u8::from(k % 100 < 50 && k % 100 != 20)))
            .collect();
        assert!((switch_rate(&chatter, dt) - 19.5).abs() < 1e-12);
        assert_eq!(switch_rate(&[1.0; 100], dt), 0.0);
        assert!(switch_rate(&[], dt).is_nan());
    }

    /// The cached planner and window give the bits of a fresh planner and window (the
    /// uncached form this replaced), for several lengths in any order.
    #[test]
    fn cached_spectrum_matches_a_fresh_plan() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for &n in &[1000usize, 997, 1024, 1000, 2, 3, 10_000, 997] {
            let x: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let m = mean(&x);
            let mut buf: Vec<Complex<f64>> = x
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let w =
                        0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / (n - 1) as f64).cos();
                    Complex::new((v - m) * w, 0.0)
                })
                .collect();
            FftPlanner::new().plan_fft_forward(n).process(&mut buf);
            let fresh = power_spectrum(&mut buf, 1e-3);
            let cached = spectrum(&x, 1e-3);
            let bits = |v: &[f64]| v.iter().map(|p| p.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fresh.power), bits(&cached.power), "n = {n}");
            assert_eq!(bits(&fresh.freq), bits(&cached.freq), "n = {n}");
        }
    }

    #[test]
    fn moments() {
        assert_eq!(mean(&[1.0, 2.0, 3.0]), 2.0);
        assert!((rms(&[3.0, -4.0]) - (12.5f64).sqrt()).abs() < 1e-15);
        assert!((std_dev(&[1.0, 3.0]) - 1.0).abs() < 1e-15);
        assert!(mean(&[]).is_nan());
        assert_eq!(duty_cycle(&[1.0, 0.0, 0.0, 1.0, 1.0]), 0.6);
    }

    #[test]
    fn c_mu_definition() {
        // 1.2 kg/m^3, theta 1 mm, span 0.5 m, U1 5 m/s: reference flux 3e-3 kg/s.
        let c = c_mu(&[3e-3, 0.0, 6e-3], 1.2, 1e-3, 0.5, 5.0);
        assert!((c - 1.0).abs() < 1e-12);
    }

    #[test]
    fn dominant_frequency_at_the_lowest_bin_is_never_negative() {
        // Jets on for the first 60 ms of a 1 s record, then off (a law that gives up): after
        // the mean is removed, the Hann window leaves more power at DC than at bin 1, the
        // strongest non-DC bin; the parabola through DC, bin 1 and bin 2 put the peak at -2.5 Hz.
        let dt = 1e-3;
        let n = 1000;
        let x: Vec<f64> = (0..n).map(|i| if i < 60 { 1.0 } else { 0.0 }).collect();
        let s = spectrum(&x, dt);
        let k = (1..s.power.len())
            .max_by(|&a, &b| s.power[a].total_cmp(&s.power[b]))
            .unwrap();
        assert_eq!(k, 1, "the test needs its peak at bin 1");
        assert!(
            s.power[0] > s.power[1],
            "and more power at DC than at the peak"
        );
        let f = dominant_frequency(&x, dt).unwrap();
        assert_eq!(f, s.freq[1], "{f}");
        // a peak away from the edges is still refined, within half a bin
        let y: Vec<f64> = (0..n)
            .map(|i| (2.0 * std::f64::consts::PI * 123.4 * i as f64 * dt).sin())
            .collect();
        let f = dominant_frequency(&y, dt).unwrap();
        assert!((f - 123.4).abs() < 0.2, "{f}");
        assert!(f != 123.0, "refined");
    }

    #[test]
    fn dominant_frequency_of_square_wave() {
        // 1 kHz sampling, 37 Hz on/off at 30 %: the fundamental dominates.
        let dt = 1e-3;
        let x: Vec<f64> = (0..4000)
            .map(|i| {
                if (i as f64 * dt * 37.0).fract() < 0.3 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let f = dominant_frequency(&x, dt).unwrap();
        assert!((f - 37.0).abs() < 0.3, "{f}");
        assert_eq!(dominant_frequency(&[2.0; 100], dt), None);
        let s = spectrum(&x, dt);
        assert_eq!(s.freq.len(), 2001);
        assert!((s.freq[2000] - 500.0).abs() < 1e-9);
    }
}
