//! A small FFT (iterative radix-2, Bluestein for other lengths): enough for Welch/period averaging without a
//! new crate dependency. Forward transform, `X[k] = sum_n x[n] exp(-2 pi i k n / N)`.

use nalgebra::Complex;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

type C = Complex<f64>;

/// A reusable plan for transforms of one length.
pub struct Fft {
    n: usize,
    kind: Kind,
}

enum Kind {
    Radix2 {
        twiddles: Vec<C>,
    },
    Bluestein {
        m: usize,
        chirp: Vec<C>,
        /// FFT of the conjugate chirp, zero-padded to `m`.
        kernel: Vec<C>,
        twiddles: Vec<C>,
    },
}

/// The roots of unity exp(-2 pi i k / m) for k < m. Only an eighth (or half, when 8 does not divide m) are
/// evaluated, the rest follow by exact symmetries: a table costs m / 8 sin-cos pairs, not m.
fn roots(m: usize) -> Vec<C> {
    let mut v = vec![C::new(1.0, 0.0); m];
    let direct = |k: usize| C::from_polar(1.0, -2.0 * PI * k as f64 / m as f64);
    if m >= 8 && m.is_multiple_of(8) {
        let e = m / 8;
        for k in 0..=e {
            let w = direct(k);
            v[k] = w;
            // exp(-i(pi/2 - a)) = -i conj(exp(-i a))
            v[2 * e - k] = C::new(-w.im, -w.re);
        }
        // Second quarter: w[k + m/4] = -i w[k]; second half: w[k + m/2] = -w[k].
        for k in 0..2 * e {
            let w = v[k];
            v[k + 2 * e] = C::new(w.im, -w.re);
        }
        for k in 0..4 * e {
            v[k + 4 * e] = -v[k];
        }
    } else {
        for (k, w) in v.iter_mut().enumerate().take(m / 2 + 1) {
            *w = direct(k);
        }
        for k in m / 2 + 1..m {
            v[k] = v[m - k].conj();
        }
    }
    v
}

/// The twiddle table exp(-2 pi i k / m) for k < m.
fn radix2_twiddles(m: usize) -> Vec<C> {
    roots(m)
}

/// In-place transform of a power-of-two length buffer: Stockham autosort (no bit reversal, every pass reads
/// and writes sequential streams), radix 4 with one radix-2 pass for odd powers of two. `twiddles` is the
/// table of [`radix2_twiddles`] for `buf.len()`, `scratch` any buffer of the same length.
fn radix2(buf: &mut [C], twiddles: &[C], scratch: &mut Vec<C>) {
    let big_n = buf.len();
    if big_n <= 1 {
        return;
    }
    scratch.clear();
    scratch.resize(big_n, C::new(0.0, 0.0));
    let mut in_buf = true;
    let (mut n, mut s) = (big_n, 1usize);
    while n >= 4 {
        let (x, y): (&[C], &mut [C]) = if in_buf {
            (&*buf, &mut scratch[..])
        } else {
            (&scratch[..], &mut *buf)
        };
        radix4_pass(x, y, n, s, twiddles);
        in_buf = !in_buf;
        n /= 4;
        s *= 4;
    }
    if n == 2 {
        let (x, y): (&[C], &mut [C]) = if in_buf {
            (&*buf, &mut scratch[..])
        } else {
            (&scratch[..], &mut *buf)
        };
        let (x0, x1) = x.split_at(s);
        let (y0, y1) = y.split_at_mut(s);
        for q in 0..s {
            let (a, b) = (x0[q], x1[q]);
            y0[q] = a + b;
            y1[q] = a - b;
        }
        in_buf = !in_buf;
    }
    if !in_buf {
        buf.copy_from_slice(scratch);
    }
}

/// One decimation-in-frequency radix-4 pass of sub-transform length `n` at stride `s` (n s = N).
#[inline]
fn radix4_pass(x: &[C], y: &mut [C], n: usize, s: usize, twiddles: &[C]) {
    let n1 = n / 4;
    let jx = |z: C| C::new(-z.im, z.re);
    for p in 0..n1 {
        let w1 = twiddles[s * p];
        let w2 = twiddles[2 * s * p];
        let w3 = twiddles[3 * s * p];
        let xa = &x[s * p..s * p + s];
        let xb = &x[s * (p + n1)..s * (p + n1) + s];
        let xc = &x[s * (p + 2 * n1)..s * (p + 2 * n1) + s];
        let xd = &x[s * (p + 3 * n1)..s * (p + 3 * n1) + s];
        let out = &mut y[4 * s * p..4 * s * (p + 1)];
        let (y0, rest) = out.split_at_mut(s);
        let (y1, rest) = rest.split_at_mut(s);
        let (y2, y3) = rest.split_at_mut(s);
        for q in 0..s {
            let (a, b, c, d) = (xa[q], xb[q], xc[q], xd[q]);
            let apc = a + c;
            let amc = a - c;
            let bpd = b + d;
            let jbmd = jx(b - d);
            y0[q] = apc + bpd;
            y1[q] = w1 * (amc - jbmd);
            y2[q] = w2 * (apc - bpd);
            y3[q] = w3 * (amc + jbmd);
        }
    }
}

impl Fft {
    /// Plans a transform of length `n >= 1`.
    pub fn new(n: usize) -> Self {
        let n = n.max(1);
        if n.is_power_of_two() {
            return Fft {
                n,
                kind: Kind::Radix2 {
                    twiddles: radix2_twiddles(n),
                },
            };
        }
        let m = (2 * n - 1).next_power_of_two();
        // chirp[k] = exp(-i pi k^2 / n); k^2 reduced mod 2n keeps the phase accurate for long transforms.
        let r2n = roots(2 * n);
        let chirp: Vec<C> = (0..n).map(|k| chirp_at(k, n, &r2n)).collect();
        let twiddles = radix2_twiddles(m);
        let mut kernel = vec![C::new(0.0, 0.0); m];
        kernel[0] = chirp[0].conj();
        for k in 1..n {
            kernel[k] = chirp[k].conj();
            kernel[m - k] = chirp[k].conj();
        }
        radix2(&mut kernel, &twiddles, &mut Vec::new());
        Fft {
            n,
            kind: Kind::Bluestein {
                m,
                chirp,
                kernel,
                twiddles,
            },
        }
    }

    /// Transforms real samples `x` (length `n`) and returns the bins `0..=n/2`.
    #[cfg(test)]
    pub fn real_forward(&self, x: &[f64]) -> Vec<C> {
        let mut buf: Vec<C> = x.iter().map(|&v| C::new(v, 0.0)).collect();
        self.forward(&mut buf);
        buf.truncate(self.n / 2 + 1);
        buf
    }

    /// Transforms two real signals of length `n` with one complex transform (x + i y), returning bins
    /// `0..=n/2` of each.
    pub fn real_pair(&self, x: &[f64], y: &[f64]) -> (Vec<C>, Vec<C>) {
        let n = self.n;
        let mut buf: Vec<C> = x.iter().zip(y).map(|(&a, &b)| C::new(a, b)).collect();
        self.forward(&mut buf);
        let nb = n / 2 + 1;
        let mut xf = Vec::with_capacity(nb);
        let mut yf = Vec::with_capacity(nb);
        for k in 0..nb {
            let z = buf[k];
            let zc = buf[(n - k) % n].conj();
            xf.push((z + zc) * 0.5);
            yf.push((z - zc) * C::new(0.0, -0.5));
        }
        (xf, yf)
    }

    /// In-place forward transform of `buf` (length `n`).
    pub fn forward(&self, buf: &mut [C]) {
        debug_assert_eq!(buf.len(), self.n);
        match &self.kind {
            Kind::Radix2 { twiddles } => radix2(buf, twiddles, &mut Vec::new()),
            Kind::Bluestein {
                m,
                chirp,
                kernel,
                twiddles,
            } => {
                let mut a = vec![C::new(0.0, 0.0); *m];
                for k in 0..self.n {
                    a[k] = buf[k] * chirp[k];
                }
                let mut scratch = Vec::new();
                radix2(&mut a, twiddles, &mut scratch);
                for (ak, kk) in a.iter_mut().zip(kernel) {
                    *ak *= kk;
                }
                // Inverse by conjugation: ifft(x) = conj(fft(conj(x))) / m.
                for v in a.iter_mut() {
                    *v = v.conj();
                }
                radix2(&mut a, twiddles, &mut scratch);
                let scale = 1.0 / *m as f64;
                for k in 0..self.n {
                    buf[k] = a[k].conj() * scale * chirp[k];
                }
            }
        }
    }
}

/// exp(-i pi t^2 / n) = roots2n[t^2 mod 2n], `roots2n` being [`roots`] of 2n: exact phase for long transforms.
fn chirp_at(t: usize, n: usize, roots2n: &[C]) -> C {
    roots2n[((t as u128 * t as u128) % (2 * n as u128)) as usize]
}

/// The low bins 0..=k of two real signals of length n, for lengths where a full transform needs Bluestein's
/// algorithm at size >= 2n - 1: the chirp-z transform of only the bins -k..=k needs a circular convolution of
/// size >= n + 2k, half the size (and work) when k is chosen as large as that size allows. It also returns how
/// much energy the bins above k hold (Parseval), so callers can prove they are not needed.
pub struct LowBins {
    n: usize,
    k: usize,
    kind: LowKind,
}

enum LowKind {
    /// Every bin (power-of-two lengths, or when the zoom would not save anything).
    Full(Fft),
    Zoom {
        m: usize,
        /// exp(-i pi t^2 / n) for t < n.
        chirp: Vec<C>,
        /// FFT of the conjugate chirp at offsets -(n - 1 + k)..=k, zero-padded to m.
        kernel: Vec<C>,
        twiddles: Vec<C>,
    },
}

/// What [`LowBins::real_pair`] returns: bins 0..=k of each signal and an upper bound on any single bin
/// |X_j|^2 of the first signal above k (zero when every bin was computed).
pub struct PairBins {
    pub x: Vec<C>,
    pub y: Vec<C>,
    pub x_tail: f64,
}

impl LowBins {
    /// Plans the low bins of length-`n` signals (`n >= 1`).
    pub fn new(n: usize) -> Self {
        let n = n.max(1);
        let full = |n: usize| LowBins {
            n,
            k: n / 2,
            kind: LowKind::Full(Fft::new(n)),
        };
        if n.is_power_of_two() || n < 64 {
            return full(n);
        }
        let m = (n + n / 8).next_power_of_two();
        let k = (m - n) / 2;
        if m >= 2 * n - 1 || k + 1 >= n.div_ceil(2) {
            return full(n);
        }
        let r2n = roots(2 * n);
        let chirp: Vec<C> = (0..n).map(|t| chirp_at(t, n, &r2n)).collect();
        let twiddles = radix2_twiddles(m);
        let mut kernel = vec![C::new(0.0, 0.0); m];
        let off = n - 1 + k;
        for (i, v) in kernel.iter_mut().enumerate().take(n + 2 * k) {
            *v = chirp_at(i.abs_diff(off), n, &r2n).conj();
        }
        radix2(&mut kernel, &twiddles, &mut Vec::new());
        LowBins {
            n,
            k,
            kind: LowKind::Zoom {
                m,
                chirp,
                kernel,
                twiddles,
            },
        }
    }

    /// The highest bin computed.
    #[cfg(test)]
    pub fn k(&self) -> usize {
        self.k
    }

    /// Bins 0..=k of the real signals `x` and `y` (length n each), with one complex transform of x + i y.
    pub fn real_pair(&self, x: &[f64], y: &[f64]) -> PairBins {
        let n = self.n;
        match &self.kind {
            LowKind::Full(f) => {
                let (xf, yf) = f.real_pair(x, y);
                PairBins {
                    x: xf,
                    y: yf,
                    x_tail: 0.0,
                }
            }
            LowKind::Zoom {
                m,
                chirp,
                kernel,
                twiddles,
            } => {
                let k = self.k;
                let mut a = vec![C::new(0.0, 0.0); *m];
                for j in 0..n {
                    a[j] = C::new(x[j], y[j]) * chirp[j];
                }
                let mut scratch = Vec::new();
                radix2(&mut a, twiddles, &mut scratch);
                for (ak, kk) in a.iter_mut().zip(kernel) {
                    *ak = (*ak * kk).conj();
                }
                // Inverse by conjugation: ifft(v) = conj(fft(conj(v))) / m.
                radix2(&mut a, twiddles, &mut scratch);
                let scale = 1.0 / *m as f64;
                // Z_j for j in -k..=k sits at index j + k + n - 1.
                let z = |j: isize| -> C {
                    let idx = (j + (k + n - 1) as isize) as usize;
                    a[idx].conj() * scale * chirp[j.unsigned_abs()]
                };
                let mut xf = Vec::with_capacity(k + 1);
                let mut yf = Vec::with_capacity(k + 1);
                for j in 0..=k as isize {
                    let zp = z(j);
                    let zm = z(-j).conj();
                    xf.push((zp + zm) * 0.5);
                    yf.push((zp - zm) * C::new(0.0, -0.5));
                }
                // Parseval: sum over all n bins of |X_j|^2 = n sum x^2; the computed ones cover 0 and +-1..=k.
                let tail = |sig: &[f64], bins: &[C]| -> f64 {
                    let total = n as f64 * sig.iter().map(|v| v * v).sum::<f64>();
                    let seen = bins[0].norm_sqr()
                        + 2.0 * bins[1..].iter().map(|v| v.norm_sqr()).sum::<f64>();
                    // Rounding of both sums is far below 1e-12 of the total.
                    (total - seen).max(0.0) + 1e-12 * total
                };
                PairBins {
                    x_tail: tail(x, &xf),
                    x: xf,
                    y: yf,
                }
            }
        }
    }
}

/// Plans kept for reuse: a campaign's flights share a few period lengths, and a plan (root tables, the
/// chirp-z kernel's transform) costs as much as a transform. Bounded by the sum of the cached lengths
/// (at most ~150 bytes per unit of length: under ~80 MB); the oldest plans go first.
struct PlanCache<T> {
    plans: Mutex<Vec<(usize, Arc<T>)>>,
}

const PLAN_BUDGET: usize = 1 << 19;

impl<T> PlanCache<T> {
    fn get(&self, n: usize, make: impl FnOnce(usize) -> T) -> Arc<T> {
        if let Ok(plans) = self.plans.lock() {
            if let Some((_, p)) = plans.iter().find(|(k, _)| *k == n) {
                return p.clone();
            }
        }
        // Built outside the lock: threads planning different lengths do not wait for each other.
        let plan = Arc::new(make(n));
        if n <= PLAN_BUDGET / 4 {
            if let Ok(mut plans) = self.plans.lock() {
                if !plans.iter().any(|(k, _)| *k == n) {
                    while !plans.is_empty()
                        && plans.iter().map(|p| p.0).sum::<usize>() + n > PLAN_BUDGET
                    {
                        plans.remove(0);
                    }
                    plans.push((n, plan.clone()));
                }
            }
        }
        plan
    }
}

impl Fft {
    /// A shared plan of length `n` (see [`PlanCache`]).
    pub fn shared(n: usize) -> Arc<Fft> {
        static CACHE: OnceLock<PlanCache<Fft>> = OnceLock::new();
        CACHE
            .get_or_init(|| PlanCache {
                plans: Mutex::new(Vec::new()),
            })
            .get(n, Fft::new)
    }
}

impl LowBins {
    /// A shared plan of length `n` (see [`PlanCache`]).
    pub fn shared(n: usize) -> Arc<LowBins> {
        static CACHE: OnceLock<PlanCache<LowBins>> = OnceLock::new();
        CACHE
            .get_or_init(|| PlanCache {
                plans: Mutex::new(Vec::new()),
            })
            .get(n, LowBins::new)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dft(x: &[f64]) -> Vec<C> {
        let n = x.len();
        (0..n)
            .map(|k| {
                x.iter()
                    .enumerate()
                    .map(|(j, &v)| C::from_polar(v, -2.0 * PI * (k * j) as f64 / n as f64))
                    .sum()
            })
            .collect()
    }

    #[test]
    fn matches_naive_dft_for_power_of_two_and_other_lengths() {
        for n in [1usize, 2, 8, 12, 17, 100, 128] {
            let x: Vec<f64> = (0..n)
                .map(|i| ((i * 7 + 3) % 11) as f64 - 5.0 + 0.1 * i as f64)
                .collect();
            let got = Fft::new(n).real_forward(&x);
            let want = dft(&x);
            for k in 0..=n / 2 {
                assert!(
                    (got[k] - want[k]).norm() < 1e-9 * (1.0 + want[k].norm()),
                    "n={n} k={k}"
                );
            }
        }
    }
}

#[cfg(test)]
mod low_bins_tests {
    use super::*;

    #[test]
    fn root_tables_match_direct_evaluation() {
        for m in [1usize, 2, 6, 8, 12, 40, 1024, 2 * 4419] {
            let r = roots(m);
            for (k, w) in r.iter().enumerate() {
                let want = C::from_polar(1.0, -2.0 * PI * k as f64 / m as f64);
                assert!(
                    (w - want).norm() < 4e-15,
                    "m={m} k={k}: {:e}",
                    (w - want).norm()
                );
            }
        }
    }

    #[test]
    fn low_bins_match_the_full_transform_and_bound_the_rest() {
        for n in [100usize, 1473, 4419, 9769] {
            let x: Vec<f64> = (0..n)
                .map(|i| ((i * 7 + 3) % 11) as f64 - 5.0 + (0.01 * i as f64).sin())
                .collect();
            let y: Vec<f64> = (0..n).map(|i| ((i * 13) % 5) as f64 + 0.3).collect();
            let lb = LowBins::new(n);
            assert!(lb.k() >= n / 16 && lb.k() < n / 2, "n={n} k={}", lb.k());
            let got = lb.real_pair(&x, &y);
            let (fx, fy) = Fft::new(n).real_pair(&x, &y);
            for j in 0..=lb.k() {
                assert!(
                    (got.x[j] - fx[j]).norm() < 1e-8 * (1.0 + fx[j].norm()),
                    "n={n} j={j}"
                );
                assert!(
                    (got.y[j] - fy[j]).norm() < 1e-8 * (1.0 + fy[j].norm()),
                    "n={n} j={j}"
                );
            }
            let top_x = fx[lb.k() + 1..]
                .iter()
                .map(|v| v.norm_sqr())
                .fold(0.0, f64::max);
            assert!(top_x <= got.x_tail);
        }
    }
}

#[cfg(test)]
mod timing {
    #[test]
    #[ignore]
    fn fft_timing() {
        for n in [16384usize, 20000, 65536] {
            let f = super::Fft::new(n);
            let x: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
            let t = std::time::Instant::now();
            for _ in 0..20 {
                std::hint::black_box(f.real_pair(&x, &x));
            }
            eprintln!("n={n}: {:?} per pair", t.elapsed() / 20);
        }
        for n in [4419usize, 17676, 20000] {
            let f = super::LowBins::new(n);
            let x: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
            let t = std::time::Instant::now();
            for _ in 0..20 {
                std::hint::black_box(f.real_pair(&x, &x));
            }
            eprintln!(
                "low bins n={n} (k={}): {:?} per pair",
                f.k(),
                t.elapsed() / 20
            );
        }
        let u: Vec<f64> = (0..60000)
            .map(|i| ((i % 20000) as f64 * 0.001).sin())
            .collect();
        let t = std::time::Instant::now();
        let p = crate::ident::frf::detect_period(&u);
        eprintln!("detect {:?} {:?}", p, t.elapsed());
    }
}
