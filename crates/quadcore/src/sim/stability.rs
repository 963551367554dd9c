//! Schur stability (spectral radius < 1) of a discrete-time closed loop, decided cheaply where it can be.
//!
//! For any induced norm rho(M)^k = rho(M^k) <= ||M^k||, so ||M^(2^j)||_inf < 1/2 for some j proves rho(M) < 1.
//! Repeated squaring reaches M^2048 in 11 small matrix products, several times cheaper than a real Schur
//! decomposition, and decides the well-damped loops of a Monte-Carlo campaign. When the powers do not decide
//! (a pole at or near the unit circle, large transient growth, or a non-finite entry) the exact eigenvalues do.

use crate::error::Result;
use crate::linalg::eigenvalues;
use nalgebra::DMatrix;

/// Squarings tried before falling back to the eigenvalues (M^65536: decides poles with 1 - |z| >~ 1e-4).
const MAX_SQUARINGS: usize = 16;
/// The certificate threshold on ||M^k||_inf (any value < 1 proves stability; 1/2 leaves room for rounding).
const CERTIFY_BELOW: f64 = 0.5;
/// Powers growing past this are left to the eigenvalues: rounding in the products would no longer be negligible.
const GROWTH_LIMIT: f64 = 1e8;

/// Whether the n x n row-major matrix `m` has spectral radius < 1 (false for a non-finite entry).
pub fn is_schur_stable(m: &[f64], n: usize) -> Result<bool> {
    debug_assert_eq!(m.len(), n * n);
    if m.iter().any(|v| !v.is_finite()) {
        return Ok(false);
    }
    if let Some(certified) = power_certificate(m, n) {
        return Ok(certified);
    }
    let dm = DMatrix::from_row_slice(n, n, m);
    Ok(spectral_radius(&dm)? < 1.0)
}

/// Spectral radius from the exact eigenvalues (NaN if one is not finite).
pub fn spectral_radius(m: &DMatrix<f64>) -> Result<f64> {
    Ok(eigenvalues(m)?
        .iter()
        .map(|z| z.norm())
        .fold(0.0, |a, b| if b.is_nan() || b > a { b } else { a }))
}

/// `Some(true)` when a power of `m` certifies rho < 1; `None` when the powers do not decide.
fn power_certificate(m: &[f64], n: usize) -> Option<bool> {
    crate::linalg::vectorised(
        #[inline(always)]
        || power_certificate_kernel(m, n),
    )
}

#[inline(always)]
fn power_certificate_kernel(m: &[f64], n: usize) -> Option<bool> {
    macro_rules! fixed {
        ($($k:literal)*) => {
            match n {
                $($k => return certify_fixed::<$k>(m),)*
                _ => {}
            }
        };
    }
    fixed!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32);
    certify_dyn(m, n)
}

/// The squarings with the size known at compile time (unrolled, vectorised rows), for the usual loop orders.
#[inline(always)]
fn certify_fixed<const M: usize>(m: &[f64]) -> Option<bool> {
    let mut p = [[0.0; M]; M];
    for (row, src) in p.iter_mut().zip(m.chunks_exact(M)) {
        row.copy_from_slice(src);
    }
    for _ in 0..=MAX_SQUARINGS {
        let norm = inf_norm(p.iter().map(|r| &r[..]));
        if let Some(verdict) = judge(norm) {
            return verdict;
        }
        let mut q = [[0.0; M]; M];
        for (qi, pi) in q.iter_mut().zip(p.iter()) {
            for (&a, pk) in pi.iter().zip(p.iter()) {
                for (o, &b) in qi.iter_mut().zip(pk.iter()) {
                    *o += a * b;
                }
            }
        }
        p = q;
    }
    None
}

/// The same for any size (heap rows).
fn certify_dyn(m: &[f64], n: usize) -> Option<bool> {
    let mut p = m.to_vec();
    let mut q = vec![0.0; n * n];
    for _ in 0..=MAX_SQUARINGS {
        if let Some(verdict) = judge(inf_norm(p.chunks_exact(n))) {
            return verdict;
        }
        q.fill(0.0);
        for (qi, pi) in q.chunks_exact_mut(n).zip(p.chunks_exact(n)) {
            for (&a, pk) in pi.iter().zip(p.chunks_exact(n)) {
                for (o, &b) in qi.iter_mut().zip(pk) {
                    *o += a * b;
                }
            }
        }
        std::mem::swap(&mut p, &mut q);
    }
    None
}

/// `Some(Some(true))`: certified; `Some(None)`: the powers will not decide; `None`: square again.
#[inline(always)]
fn judge(norm: f64) -> Option<Option<bool>> {
    if norm < CERTIFY_BELOW {
        Some(Some(true))
    } else if norm.is_nan() || norm > GROWTH_LIMIT {
        Some(None)
    } else {
        None
    }
}

/// Max absolute row sum (NaN propagates as NaN).
#[inline(always)]
fn inf_norm<'a>(rows: impl Iterator<Item = &'a [f64]>) -> f64 {
    let mut worst = 0.0f64;
    for row in rows {
        let s: f64 = row.iter().map(|v| v.abs()).sum();
        if s.is_nan() || s > worst {
            worst = s;
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Block-diagonal rotation-scalings r (cos t, sin t; -sin t, cos t) with the given radii, mixed by a
    /// non-orthogonal similarity so that the powers show transient growth.
    fn mixed(radii: &[f64]) -> Vec<f64> {
        let n = 2 * radii.len();
        let mut d = DMatrix::<f64>::zeros(n, n);
        for (b, &r) in radii.iter().enumerate() {
            let t = 0.3 + 0.2 * b as f64;
            let (c, s) = (t.cos(), t.sin());
            d[(2 * b, 2 * b)] = r * c;
            d[(2 * b, 2 * b + 1)] = r * s;
            d[(2 * b + 1, 2 * b)] = -r * s;
            d[(2 * b + 1, 2 * b + 1)] = r * c;
        }
        let t = DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                1.0
            } else {
                0.7 / (1.0 + (i + 2 * j) as f64)
            }
        });
        let m = &t * d * t.try_inverse().unwrap();
        m.transpose().as_slice().to_vec()
    }

    #[test]
    fn decides_as_the_eigenvalues_do() {
        for radii in [
            vec![0.5, 0.9],
            vec![0.995, 0.3, 0.99],
            vec![0.9999, 0.2],
            vec![1.0001, 0.5],
            vec![1.2, 0.1, 0.1],
            vec![0.999_999, 0.5],
        ] {
            let m = mixed(&radii);
            let n = 2 * radii.len();
            let exact = spectral_radius(&DMatrix::from_row_slice(n, n, &m)).unwrap() < 1.0;
            assert_eq!(is_schur_stable(&m, n).unwrap(), exact, "radii {radii:?}");
            let expect = radii.iter().all(|&r| r < 1.0);
            assert_eq!(exact, expect, "radii {radii:?}");
        }
    }

    #[test]
    fn certificate_only_claims_stability() {
        // Unstable or marginal matrices are never certified (left to the eigenvalues).
        assert_eq!(power_certificate(&mixed(&[1.0001, 0.5]), 4), None);
        assert_eq!(power_certificate(&[1.0], 1), None);
        assert_eq!(power_certificate(&[f64::NAN], 1), None);
        assert_eq!(power_certificate(&mixed(&[0.99, 0.5]), 4), Some(true));
        assert!(!is_schur_stable(&[f64::NAN], 1).unwrap_or(false));
    }
}
