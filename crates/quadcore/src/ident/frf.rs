//! Frequency-response estimation from one flight: H1 = S_uy / S_uu with averaging over chirp periods (when the
//! reference is periodic) or Welch segments, the coherence, and the band where the excitation has energy.

use super::fft::{Fft, LowBins};
use crate::error::{check_record, invalid, Result};
use nalgebra::Complex;
use std::f64::consts::PI;

type C = Complex<f64>;

/// How the spectra were averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Averaging {
    /// Whole periods of a periodic reference, rectangular window (no leakage).
    Periods,
    /// Hann-windowed, linearly detrended, 50 % overlapping segments.
    Welch,
}

/// Options of [`estimate_frf`].
#[derive(Debug, Clone)]
pub struct FrfOptions {
    /// Lower band edge (Hz); `None` chooses it from the reference spectrum and the coherence.
    pub fmin_hz: Option<f64>,
    /// Upper band edge (Hz); `None` chooses it automatically.
    pub fmax_hz: Option<f64>,
    /// Welch segment length (samples); `None`: a quarter of the record (or 4 / fmin when given).
    pub segment: Option<usize>,
    /// Use period averaging when the reference is detected periodic (autocorrelation >= 0.95 at the period).
    pub detect_period: bool,
    /// Squared coherence a bin needs to count as coherent (automatic band).
    pub coherence_min: f64,
    /// Reference power a bin needs, relative to the strongest bin, to count as excited (automatic band).
    pub excitation_rel: f64,
}

impl Default for FrfOptions {
    fn default() -> Self {
        FrfOptions {
            fmin_hz: None,
            fmax_hz: None,
            segment: None,
            detect_period: true,
            coherence_min: 0.5,
            excitation_rel: 1e-3,
        }
    }
}

/// An estimated frequency response restricted to its band.
#[derive(Debug, Clone)]
pub struct Frf {
    /// Frequencies (rad/s), increasing.
    pub omega: Vec<f64>,
    /// H1 estimate at `omega`.
    pub response: Vec<C>,
    /// Squared coherence at `omega`, in [0, 1].
    pub coherence: Vec<f64>,
    /// Reference auto-spectrum at `omega` (rad^2 s, one-sided, averaged).
    pub ref_power: Vec<f64>,
    /// Band edges (Hz) the estimate was restricted to.
    pub band_hz: (f64, f64),
    pub averaging: Averaging,
    /// Number of averaged periods or segments.
    pub n_averages: usize,
    /// Period or segment length (samples).
    pub segment: usize,
}

impl Frf {
    /// Residual weights for the fitter: inverse standard deviation of the H1 estimate relative to |H|,
    /// sqrt(gamma^2 / (1 - gamma^2)) / |H| (coherence clipped to 0.999 so perfect bins do not dominate).
    pub fn fit_weights(&self) -> Vec<f64> {
        coherence_weights(&self.response, &self.coherence)
    }
}

/// See [`Frf::fit_weights`].
pub fn coherence_weights(response: &[C], coherence: &[f64]) -> Vec<f64> {
    response
        .iter()
        .zip(coherence)
        .map(|(h, &g)| {
            let g = g.clamp(0.0, 0.999);
            let mag = h.norm();
            if mag > 0.0 && mag.is_finite() {
                (g / (1.0 - g)).sqrt() / mag
            } else {
                0.0
            }
        })
        .collect()
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Removes the least-squares line from `x`.
fn detrend_linear(x: &[f64]) -> Vec<f64> {
    let n = x.len() as f64;
    let tm = (n - 1.0) / 2.0;
    let xm = mean(x);
    let (mut sxt, mut stt) = (0.0, 0.0);
    for (i, &v) in x.iter().enumerate() {
        let t = i as f64 - tm;
        sxt += t * (v - xm);
        stt += t * t;
    }
    let slope = if stt > 0.0 { sxt / stt } else { 0.0 };
    x.iter()
        .enumerate()
        .map(|(i, &v)| v - xm - slope * (i as f64 - tm))
        .collect()
}

/// Normalised autocorrelation of `x` at every lag (FFT of the zero-padded power spectrum), unbiased by
/// the overlap n / (n - lag).
fn autocorrelation(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let m = (2 * n).next_power_of_two();
    let fft = Fft::shared(m);
    let mut buf: Vec<C> = x.iter().map(|&v| C::new(v, 0.0)).collect();
    buf.resize(m, C::new(0.0, 0.0));
    fft.forward(&mut buf);
    for v in buf.iter_mut() {
        *v = C::new(v.norm_sqr(), 0.0);
    }
    fft.forward(&mut buf); // real symmetric spectrum: forward = m * inverse
    let r0 = buf[0].re.max(1e-300);
    (0..n)
        .map(|lag| buf[lag].re / r0 * n as f64 / (n - lag) as f64)
        .collect()
}

/// The period (samples) of `u` when its autocorrelation shows at least two repetitions at >= 0.95.
/// Searched on block averages (a period is long compared with a sample), then refined at the full rate.
pub fn detect_period(u: &[f64]) -> Option<usize> {
    let n = u.len();
    if n < 256 {
        return None;
    }
    let x = detrend_linear(u);
    let dec = (n / 8192).max(1);
    let xd: Vec<f64> = x
        .chunks_exact(dec)
        .map(|c| c.iter().sum::<f64>() / dec as f64)
        .collect();
    let nd = xd.len();
    let rho = autocorrelation(&xd);
    let lo = (nd / 20).max(8);
    let hi = nd / 2;
    let mut lag = lo;
    // Skip the main lobe around zero lag.
    while lag < hi && rho[lag] > 0.5 {
        lag += 1;
    }
    let mut coarse = None;
    while lag <= hi && lag + 1 < nd {
        let r = rho[lag];
        if r >= 0.95 && r >= rho[lag - 1] && r >= rho[lag + 1] {
            coarse = Some(lag);
            break;
        }
        lag += 1;
    }
    let c = coarse?;
    // Refine: direct correlation around dec * c at the full rate.
    let e0: f64 = x.iter().map(|v| v * v).sum();
    let corr = |l: usize| -> f64 {
        if l == 0 || l >= n {
            return f64::NEG_INFINITY;
        }
        let s: f64 = x[..n - l].iter().zip(&x[l..]).map(|(a, b)| a * b).sum();
        s / e0 * n as f64 / (n - l) as f64
    };
    let centre = c * dec;
    let (a, b) = (centre.saturating_sub(dec), (centre + dec).min(n / 2 + 1));
    let (best, rbest) = (a..=b)
        .map(|l| (l, corr(l)))
        .fold(
            (0, f64::NEG_INFINITY),
            |acc, v| if v.1 > acc.1 { v } else { acc },
        );
    (rbest >= 0.95 && 2 * best <= n).then_some(best)
}

/// A run of qualifying bins: (first, last, count).
type Run = (usize, usize, usize);

struct Spectra {
    suu: Vec<f64>,
    syy: Vec<f64>,
    suy: Vec<C>,
    df_hz: f64,
    count: usize,
    segment: usize,
    /// Sample time of the (possibly block-averaged) blocks (s).
    dt: f64,
    /// Block length in samples of the original record.
    raw_segment: usize,
    averaging: Averaging,
    /// Upper bound on suu at every bin above the computed ones (0 when all bins 0..=segment/2 were computed):
    /// only the low bins are computed when that is cheaper, see [`LowBins`].
    tail_uu: f64,
}

impl Spectra {
    /// Whether every bin was computed.
    fn is_full(&self) -> bool {
        self.suu.len() == self.segment / 2 + 1
    }
}

/// Averaged spectra of the blocks; `full` asks for every bin, otherwise only the low bins may be computed
/// (with a bound on the rest).
fn accumulate(
    blocks: &[(Vec<f64>, Vec<f64>)],
    seg: usize,
    dt: f64,
    averaging: Averaging,
    full: bool,
) -> Spectra {
    let mut s = Spectra {
        suu: Vec::new(),
        syy: Vec::new(),
        suy: Vec::new(),
        df_hz: 1.0 / (seg as f64 * dt),
        count: blocks.len(),
        segment: seg,
        dt,
        raw_segment: seg,
        averaging,
        tail_uu: 0.0,
    };
    let mut add = |uf: &[C], yf: &[C]| {
        let nb = uf.len();
        if s.suu.is_empty() {
            s.suu = vec![0.0; nb];
            s.syy = vec![0.0; nb];
            s.suy = vec![C::new(0.0, 0.0); nb];
        }
        for k in 0..nb {
            s.suu[k] += uf[k].norm_sqr();
            s.syy[k] += yf[k].norm_sqr();
            s.suy[k] += uf[k].conj() * yf[k];
        }
    };
    if full {
        let fft = Fft::shared(seg);
        for (ub, yb) in blocks {
            let (uf, yf) = fft.real_pair(ub, yb);
            add(&uf, &yf);
        }
    } else {
        let low = LowBins::shared(seg);
        let mut tail = 0.0;
        for (ub, yb) in blocks {
            let p = low.real_pair(ub, yb);
            add(&p.x, &p.y);
            tail += p.x_tail;
        }
        s.tail_uu = tail;
    }
    s
}

fn period_spectra(u: &[f64], y: &[f64], period: usize, dt: f64, full: bool) -> Option<Spectra> {
    let m = u.len() / period;
    if m < 2 {
        return None;
    }
    // Keep whole periods at the end of the record (transients sit at the start); drop the first when >= 3.
    let used = if m >= 3 { m - 1 } else { m };
    let start = u.len() - used * period;
    let um = mean(&u[start..]);
    let ym = mean(&y[start..]);
    // A heavily oversampled period is block-averaged by a divisor of its length first: the same filter on u
    // and y cancels in H1, and the check below makes sure nothing of the reference would alias.
    let max_dec = (period / 4096).max(1);
    let dec = (1..=max_dec)
        .rev()
        .find(|d| period.is_multiple_of(*d))
        .unwrap_or(1);
    let blocks_for = |d: usize| -> Vec<(Vec<f64>, Vec<f64>)> {
        (0..used)
            .map(|p| {
                let a = start + p * period;
                let avg = |x: &[f64], mu: f64| -> Vec<f64> {
                    x[a..a + period]
                        .chunks_exact(d)
                        .map(|c| c.iter().sum::<f64>() / d as f64 - mu)
                        .collect()
                };
                (avg(u, um), avg(y, ym))
            })
            .collect()
    };
    if dec > 1 {
        let mut s = accumulate(
            &blocks_for(dec),
            period / dec,
            dt * dec as f64,
            Averaging::Periods,
            full,
        );
        s.raw_segment = period;
        // Reference energy in the upper half of the decimated band (bounded above for bins not computed).
        let nb = period / dec / 2 + 1;
        let total: f64 = s.suu.iter().sum();
        let top: f64 = s.suu.iter().skip(nb / 2).sum::<f64>() + s.tail_uu;
        if top <= 1e-8 * total {
            return Some(s);
        }
    }
    Some(accumulate(
        &blocks_for(1),
        period,
        dt,
        Averaging::Periods,
        full,
    ))
}

fn welch_spectra(u: &[f64], y: &[f64], seg: usize, dt: f64, full: bool) -> Spectra {
    let n = u.len();
    let seg = seg.clamp(8, n);
    let hop = (seg / 2).max(1);
    let window: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos())
        .collect();
    let mut blocks = Vec::new();
    let mut a = 0;
    while a + seg <= n {
        let ub = detrend_linear(&u[a..a + seg]);
        let yb = detrend_linear(&y[a..a + seg]);
        blocks.push((
            ub.iter().zip(&window).map(|(v, w)| v * w).collect(),
            yb.iter().zip(&window).map(|(v, w)| v * w).collect(),
        ));
        a += hop;
    }
    accumulate(&blocks, seg, dt, Averaging::Welch, full)
}

/// Estimates the frequency response from reference `u` to output `y` sampled every `dt` seconds.
pub fn estimate_frf(u: &[f64], y: &[f64], dt: f64, opts: &FrfOptions) -> Result<Frf> {
    check_record(("reference", "output"), u, y)?;
    if u.len() < 64 {
        return invalid(format!("need at least 64 samples, got {}", u.len()));
    }
    if !(dt.is_finite() && dt > 0.0) {
        return invalid(format!("dt must be positive and finite, got {dt}"));
    }
    let nyq = 0.5 / dt;
    for (name, v) in [("fmin_hz", opts.fmin_hz), ("fmax_hz", opts.fmax_hz)] {
        if let Some(f) = v {
            if !(f.is_finite() && f > 0.0) {
                return invalid(format!("{name} must be positive and finite, got {f}"));
            }
            if f > nyq {
                return invalid(format!(
                    "{name} = {f} Hz is above the Nyquist frequency {nyq} Hz"
                ));
            }
        }
    }
    if let (Some(a), Some(b)) = (opts.fmin_hz, opts.fmax_hz) {
        if a >= b {
            return invalid(format!("fmin_hz ({a}) must be less than fmax_hz ({b})"));
        }
    }
    let ud = detrend_linear(u);
    let uvar = ud.iter().map(|v| v * v).sum::<f64>() / ud.len() as f64;
    let scale = u.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if uvar.sqrt() <= 1e-9 * (scale + 1e-12) || uvar == 0.0 {
        return invalid("reference is flat: it carries no excitation to identify from");
    }

    let periodic = if opts.detect_period && opts.segment.is_none() {
        detect_period(u)
    } else {
        None
    };
    let seg = match (opts.segment, opts.fmin_hz) {
        (Some(s), _) => s,
        (None, Some(f)) => ((4.0 / (f * dt)).ceil() as usize).min(u.len()),
        (None, None) => u.len() / 4,
    };
    let spectra_of = |full: bool| -> Result<Spectra> {
        match periodic.and_then(|p| period_spectra(u, y, p, dt, full)) {
            Some(s) => Ok(s),
            None => {
                if seg < 8 {
                    return invalid(format!("segment must be at least 8 samples, got {seg}"));
                }
                Ok(welch_spectra(u, y, seg, dt, full))
            }
        }
    };
    let mut spectra = spectra_of(false)?;
    if !spectra.is_full() {
        // The low bins suffice when no bin above them could count as excited (their reference power is
        // bounded by Parseval below the excitation threshold) and an explicit upper edge lies within them.
        let pmax = spectra.suu[1..].iter().cloned().fold(0.0, f64::max);
        let top_bin = spectra.suu.len() - 1;
        let fmax_ok = opts
            .fmax_hz
            .is_none_or(|f| ((f / spectra.df_hz).floor() as usize) <= top_bin);
        if !(fmax_ok && spectra.tail_uu < opts.excitation_rel * pmax) {
            spectra = spectra_of(true)?;
        }
    }

    let nb = spectra.suu.len();
    let coh: Vec<f64> = (0..nb)
        .map(|k| {
            let d = spectra.suu[k] * spectra.syy[k];
            if d > 0.0 {
                (spectra.suy[k].norm_sqr() / d).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect();
    let freq = |k: usize| k as f64 * spectra.df_hz;
    let pmax = spectra.suu[1..].iter().cloned().fold(0.0, f64::max);
    let lo_req = opts.fmin_hz.unwrap_or(0.0);
    let hi_req = opts.fmax_hz.unwrap_or(f64::INFINITY);
    // Coherence from a single average is identically one: it says nothing, so only excitation counts then.
    let coherence_informative = spectra.count >= 2;
    let qualifies = |k: usize| {
        let f = freq(k);
        f >= lo_req * (1.0 - 1e-9)
            && f <= hi_req * (1.0 + 1e-9)
            && spectra.suu[k] >= opts.excitation_rel * pmax
            && (!coherence_informative || coh[k] >= opts.coherence_min)
    };
    // Largest run of qualifying bins, bridging gaps of up to 3 bins (isolated dips of coherence).
    let mut best: Run = (0, 0, 0);
    let mut cur: Option<Run> = None;
    let mut gap = 0;
    for k in 1..nb {
        if qualifies(k) {
            cur = Some(match cur {
                Some((a, _, c)) => (a, k, c + 1),
                None => (k, k, 1),
            });
            gap = 0;
        } else if let Some(c) = cur {
            gap += 1;
            if gap > 3 {
                if c.2 > best.2 {
                    best = c;
                }
                cur = None;
                gap = 0;
            }
        }
    }
    if let Some(c) = cur {
        if c.2 > best.2 {
            best = c;
        }
    }
    if best.2 < 3 {
        return invalid(format!(
            "no coherent band: fewer than 3 frequency bins between {:.4} and {:.4} Hz have both excitation \
             (reference power >= {:.0e} of its peak) and squared coherence >= {} (bin spacing {:.4} Hz, \
             {} averages)",
            lo_req.max(spectra.df_hz),
            hi_req.min(nyq),
            opts.excitation_rel,
            opts.coherence_min,
            spectra.df_hz,
            spectra.count
        ));
    }
    let (k0, k1) = if opts.fmin_hz.is_some() && opts.fmax_hz.is_some() {
        // Explicit band: keep every bin in it (the weights take care of the weak ones).
        let k0 = ((lo_req / spectra.df_hz).ceil() as usize).max(1);
        let k1 = ((hi_req / spectra.df_hz).floor() as usize).min(nb - 1);
        (k0, k1)
    } else {
        let k0 = match opts.fmin_hz {
            Some(f) => ((f / spectra.df_hz).ceil() as usize).max(1),
            None => best.0,
        };
        let k1 = match opts.fmax_hz {
            Some(f) => ((f / spectra.df_hz).floor() as usize).min(nb - 1),
            None => best.1,
        };
        (k0, k1)
    };
    let norm = 2.0 * spectra.dt / (spectra.count as f64 * spectra.segment as f64);
    let idx: Vec<usize> = (k0..=k1).collect();
    Ok(Frf {
        omega: idx.iter().map(|&k| 2.0 * PI * freq(k)).collect(),
        response: idx
            .iter()
            .map(|&k| {
                if spectra.suu[k] > 0.0 {
                    spectra.suy[k] / spectra.suu[k]
                } else {
                    C::new(0.0, 0.0)
                }
            })
            .collect(),
        coherence: idx.iter().map(|&k| coh[k]).collect(),
        ref_power: idx.iter().map(|&k| spectra.suu[k] * norm).collect(),
        band_hz: (freq(k0), freq(k1)),
        averaging: spectra.averaging,
        n_averages: spectra.count,
        segment: spectra.raw_segment,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// n samples of xorshift64 white noise, uniform in [-0.5, 0.5).
    fn white(n: usize, seed: u64) -> Vec<f64> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect()
    }

    /// First-order lag 1/(tau s + 1) by exact discretisation, for a quick known response.
    fn lag(u: &[f64], dt: f64, tau: f64) -> Vec<f64> {
        let a = (-dt / tau).exp();
        let mut x = 0.0;
        u.iter()
            .map(|&v| {
                let y = x;
                x = a * x + (1.0 - a) * v;
                y
            })
            .collect()
    }

    fn periodic_chirp(n_periods: usize, period_s: f64, dt: f64) -> Vec<f64> {
        let np = (period_s / dt).round() as usize;
        let (f0, f1) = (0.05f64, 5.0f64);
        let k = (f1 / f0).ln() / period_s;
        (0..n_periods * np)
            .map(|i| {
                let t = (i % np) as f64 * dt;
                (2.0 * PI * f0 * ((k * t).exp() - 1.0) / k).sin()
            })
            .collect()
    }

    #[test]
    fn periodic_chirp_gives_period_averaging_and_the_true_response() {
        let dt = 0.002;
        let u = periodic_chirp(3, 40.0, dt);
        let y = lag(&u, dt, 0.1);
        let frf = estimate_frf(&u, &y, dt, &FrfOptions::default()).unwrap();
        assert_eq!(frf.averaging, Averaging::Periods);
        assert_eq!(frf.segment, 20000);
        assert!(
            frf.band_hz.0 <= 0.06 && frf.band_hz.1 >= 4.5,
            "{:?}",
            frf.band_hz
        );
        for (w, h) in frf.omega.iter().zip(&frf.response) {
            // Exact response of the discretised lag with one-sample delay.
            let z = C::from_polar(1.0, w * dt);
            let a = (-dt / 0.1f64).exp();
            let want = C::new(1.0 - a, 0.0) / (z - a);
            assert!(
                (h - want).norm() < 1e-3 * want.norm(),
                "w={w} got {h} want {want}"
            );
        }
    }

    #[test]
    fn welch_is_used_for_aperiodic_references_and_flat_reference_is_rejected() {
        let dt = 0.01;
        let u = white(8000, 12345);
        let y = lag(&u, dt, 0.05);
        let frf = estimate_frf(&u, &y, dt, &FrfOptions::default()).unwrap();
        assert_eq!(frf.averaging, Averaging::Welch);
        assert!(frf.coherence.iter().all(|&g| g > 0.9));
        let flat = vec![1.0; 1000];
        let e = estimate_frf(&flat, &flat, dt, &FrfOptions::default()).unwrap_err();
        assert!(e.to_string().contains("flat"));
        let mut bad = u.clone();
        bad[5] = f64::NAN;
        assert!(estimate_frf(&bad, &y, dt, &FrfOptions::default()).is_err());
    }

    #[test]
    fn low_bin_spectra_agree_with_every_bin_and_fall_back_when_the_tail_may_matter() {
        let dt = 0.002;
        // A chirp of period 4419 samples (a Bluestein length): the low bins suffice, their bound proves it.
        let n = 4419;
        let k = (100.0f64).ln() / (n as f64 * dt);
        let u: Vec<f64> = (0..3 * n)
            .map(|i| {
                let t = (i % n) as f64 * dt;
                (2.0 * PI * 0.1 * ((k * t).exp() - 1.0) / k).sin()
            })
            .collect();
        let y = lag(&u, dt, 0.05);
        let low = period_spectra(&u, &y, n, dt, false).unwrap();
        let full = period_spectra(&u, &y, n, dt, true).unwrap();
        assert!(!low.is_full() && full.is_full());
        let pmax = low.suu[1..].iter().cloned().fold(0.0, f64::max);
        assert!(low.tail_uu < 1e-3 * pmax);
        assert!(full.suu[low.suu.len()..].iter().all(|&v| v <= low.tail_uu));
        for j in 0..low.suu.len() {
            assert!((low.suu[j] - full.suu[j]).abs() <= 1e-9 * full.suu[j].max(pmax * 1e-6));
            assert!(
                (low.suy[j] - full.suy[j]).norm() <= 1e-9 * full.suy[j].norm().max(1e-6 * pmax)
            );
        }
        let frf = estimate_frf(&u, &y, dt, &FrfOptions::default()).unwrap();
        assert!(frf.band_hz.1 >= 9.0, "{:?}", frf.band_hz);
        // White noise excites every bin: the bound cannot exclude the upper bins, so all are computed.
        let w = white(12000, 99);
        let yw = lag(&w, dt, 0.01);
        let low = welch_spectra(&w, &yw, 3000, dt, false);
        let pmax = low.suu[1..].iter().cloned().fold(0.0, f64::max);
        assert!(!low.is_full() && low.tail_uu >= 1e-3 * pmax);
        let opts = FrfOptions {
            segment: Some(3000),
            ..FrfOptions::default()
        };
        let frf = estimate_frf(&w, &yw, dt, &opts).unwrap();
        assert!(frf.band_hz.1 > 200.0, "{:?}", frf.band_hz);
    }
}
