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

fn radix2_twiddles(m: usize) -> Vec<C> {
    (0..m / 2)
        .map(|k| C::from_polar(1.0, -2.0 * PI * k as f64 / m as f64))
        .collect()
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
        let step = n / len;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let w = twiddles[k * step];
                let a = buf[start + k];
                let b = buf[start + k + len / 2] * w;
                buf[start + k] = a + b;
                buf[start + k + len / 2] = a - b;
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
    pub fn real_forward(&self, x: &[f64]) -> Vec<C> {
        let mut buf: Vec<C> = x.iter().map(|&v| C::new(v, 0.0)).collect();
        self.forward(&mut buf);
        buf.truncate(self.n / 2 + 1);
        buf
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
