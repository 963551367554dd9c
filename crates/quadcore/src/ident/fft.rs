//! A small FFT (iterative radix-2, Bluestein for other lengths): enough for Welch/period averaging without a
//! new crate dependency. Forward transform, `X[k] = sum_n x[n] exp(-2 pi i k n / N)`.

use nalgebra::Complex;
use std::f64::consts::PI;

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

/// Twiddles of every stage, contiguous per stage: for half-length h the h factors exp(-i pi k / h) start at
/// index h - 1 (total m - 1), so each butterfly pass reads them sequentially.
fn radix2_twiddles(m: usize) -> Vec<C> {
    let mut v = Vec::with_capacity(m.max(1));
    let mut h = 1;
    while h < m {
        for k in 0..h {
            v.push(C::from_polar(1.0, -PI * k as f64 / h as f64));
        }
        h *= 2;
    }
    v
}

/// In-place radix-2 transform of a power-of-two length buffer.
fn radix2(buf: &mut [C], twiddles: &[C]) {
    let n = buf.len();
    if n <= 1 {
        return;
    }
    let bits = n.trailing_zeros();
    for i in 0..n {
        let j = i.reverse_bits() >> (usize::BITS - bits);
        if j > i {
            buf.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let half = len / 2;
        let tw = &twiddles[half - 1..len - 1];
        for chunk in buf.chunks_exact_mut(len) {
            let (a, b) = chunk.split_at_mut(half);
            for ((x, y), w) in a.iter_mut().zip(b.iter_mut()).zip(tw) {
                let t = *y * *w;
                *y = *x - t;
                *x += t;
            }
        }
        len *= 2;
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
        let chirp: Vec<C> = (0..n)
            .map(|k| {
                let k2 = ((k as u128 * k as u128) % (2 * n as u128)) as f64;
                C::from_polar(1.0, -PI * k2 / n as f64)
            })
            .collect();
        let twiddles = radix2_twiddles(m);
        let mut kernel = vec![C::new(0.0, 0.0); m];
        kernel[0] = chirp[0].conj();
        for k in 1..n {
            kernel[k] = chirp[k].conj();
            kernel[m - k] = chirp[k].conj();
        }
        radix2(&mut kernel, &twiddles);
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
            Kind::Radix2 { twiddles } => radix2(buf, twiddles),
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
                radix2(&mut a, twiddles);
                for (ak, kk) in a.iter_mut().zip(kernel) {
                    *ak *= kk;
                }
                // Inverse by conjugation: ifft(x) = conj(fft(conj(x))) / m.
                for v in a.iter_mut() {
                    *v = v.conj();
                }
                radix2(&mut a, twiddles);
                let scale = 1.0 / *m as f64;
                for k in 0..self.n {
                    buf[k] = a[k].conj() * scale * chirp[k];
                }
            }
        }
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
        let u: Vec<f64> = (0..60000)
            .map(|i| ((i % 20000) as f64 * 0.001).sin())
            .collect();
        let t = std::time::Instant::now();
        let p = crate::ident::frf::detect_period(&u);
        eprintln!("detect {:?} {:?}", p, t.elapsed());
    }
}
