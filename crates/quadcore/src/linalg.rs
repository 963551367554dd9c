//! The dense linear algebra every module shares: the complex alias, diagonal balancing, the eigenvalues of real
//! matrices (EISPACK `hqr`), the matrix exponential, and the one place that picks the SIMD (AVX2) kernel.
//!
//! Every iteration here has a cap, and the balancing works on sums of magnitudes (no squares to overflow) and
//! skips rows it cannot scale in floating point, so no input makes these routines loop forever.

use nalgebra::{Complex, DMatrix, DVector};

use crate::error::{invalid, QuadError, Result};

/// A complex number in f64.
pub type C64 = Complex<f64>;

/// A real matrix as a complex one.
pub fn complex(m: &DMatrix<f64>) -> DMatrix<C64> {
    m.map(|v| C64::new(v, 0.0))
}

/// `x I - A` for a square real `A` at a complex point `x` (s or z): the matrix of a frequency response's solve.
pub fn shifted(x: C64, a: &DMatrix<f64>) -> DMatrix<C64> {
    let mut m = a.map(|v| C64::new(-v, 0.0));
    for i in 0..a.nrows() {
        m[(i, i)] += x;
    }
    m
}

/// `num / den`, or 0 where `den` is not positive: the power iterations' normalisations, where a zero block norm
/// means the block carries nothing (a ratio of zero, not a NaN).
pub fn ratio_or_zero(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        num / den
    } else {
        0.0
    }
}

/// Sweeps of [`balance`] at most (it converges in a handful; the cap only bounds pathological inputs).
const BALANCE_SWEEPS: usize = 200;
/// The diagonal of [`balance`] stays within 2^-LIMIT..2^LIMIT, so it never overflows or underflows.
const BALANCE_EXPONENT_LIMIT: i32 = 500;

/// Diagonal similarity balancing `A <- D^-1 A D` by powers of two (Parlett-Reinsch, LAPACK `gebal` without
/// permutations): exact in floating point, it makes row and column norms comparable, which makes the eigenvalues
/// and frequency responses of badly scaled realisations (companion forms, H-inf controllers) accurate.
/// Returns the diagonal of `D`; transform `B <- D^-1 B`, `C <- C D` to keep the transfer function.
pub fn balance(m: &mut DMatrix<f64>) -> DVector<f64> {
    const RADIX: f64 = 2.0;
    let n = m.nrows();
    let mut scale = DVector::from_element(n, 1.0);
    let mut exponent = vec![0i32; n];
    for _ in 0..BALANCE_SWEEPS {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            // a zero or overflowing norm cannot be equalised by scaling
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let s = c + r;
            // the exponent of D[i] stays within the limit over all sweeps
            let (mut f, mut e) = (1.0, exponent[i]);
            while c < r / RADIX && e < BALANCE_EXPONENT_LIMIT {
                f *= RADIX;
                c *= RADIX * RADIX;
                e += 1;
            }
            while c > r * RADIX && e > -BALANCE_EXPONENT_LIMIT {
                f /= RADIX;
                c /= RADIX * RADIX;
                e -= 1;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
                exponent[i] = e;
                scale[i] *= f;
                for j in 0..n {
                    m[(i, j)] /= f;
                    m[(j, i)] *= f;
                }
            }
        }
        if done {
            break;
        }
    }
    scale
}

/// Eigenvalues of a real square matrix: balancing, Hessenberg reduction, then the Francis double-shift QR
/// iteration with exceptional shifts (EISPACK `hqr`); complex ones come in exact conjugate pairs. nalgebra's Schur
/// iteration can stall on matrices with many exact zeros and repeated eigenvalues, which closed loops of weights
/// and controllers often are: it is only the fallback when `hqr` does not converge.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<C64>> {
    let n = m.nrows();
    if n == 0 {
        return Ok(Vec::new());
    }
    if m.ncols() != n {
        return invalid(format!(
            "eigenvalues need a square matrix, got {}x{}",
            n,
            m.ncols()
        ));
    }
    if m.iter().any(|v| !v.is_finite()) {
        return Err(QuadError::Numerical(
            "eigenvalues: the matrix has a non-finite entry".into(),
        ));
    }
    let mut bal = m.clone();
    balance(&mut bal);
    let mut h = bal.clone().hessenberg().h();
    for j in 0..n {
        for i in (j + 2)..n {
            h[(i, j)] = 0.0;
        }
    }
    match hqr(&mut h) {
        Some(ev) => Ok(ev),
        None => nalgebra::linalg::Schur::try_new(bal, f64::EPSILON, 20_000)
            .map(|s| s.complex_eigenvalues().iter().cloned().collect())
            .ok_or_else(|| {
                QuadError::Numerical("the eigenvalue iteration did not converge".into())
            }),
    }
}

fn sign(a: f64, b: f64) -> f64 {
    if b >= 0.0 {
        a.abs()
    } else {
        -a.abs()
    }
}

/// QR iterations per eigenvalue before `hqr` gives up.
const HQR_ITERATIONS: usize = 200;

/// Eigenvalues of an upper Hessenberg matrix (destroyed), None if the iteration does not converge.
fn hqr(a: &mut DMatrix<f64>) -> Option<Vec<C64>> {
    let n = a.nrows();
    let mut wr = vec![0.0; n];
    let mut wi = vec![0.0; n];
    let mut anorm = 0.0;
    for i in 0..n {
        for j in i.saturating_sub(1)..n {
            anorm += a[(i, j)].abs();
        }
    }
    let mut nn = n as isize - 1;
    let mut t = 0.0;
    while nn >= 0 {
        let nu = nn as usize;
        let mut its = 0;
        loop {
            let (mut p, mut q, mut r): (f64, f64, f64);
            // a single small subdiagonal element splits the matrix
            let mut l = nu;
            while l >= 1 {
                let mut s = a[(l - 1, l - 1)].abs() + a[(l, l)].abs();
                if s == 0.0 {
                    s = anorm;
                }
                if a[(l, l - 1)].abs() + s == s {
                    a[(l, l - 1)] = 0.0;
                    break;
                }
                l -= 1;
            }
            let mut x = a[(nu, nu)];
            if l == nu {
                wr[nu] = x + t;
                wi[nu] = 0.0;
                nn -= 1;
                break;
            }
            let mut y = a[(nu - 1, nu - 1)];
            let mut w = a[(nu, nu - 1)] * a[(nu - 1, nu)];
            if l == nu - 1 {
                p = 0.5 * (y - x);
                q = p * p + w;
                let mut z = q.abs().sqrt();
                x += t;
                if q >= 0.0 {
                    z = p + sign(z, p);
                    wr[nu - 1] = x + z;
                    wr[nu] = x + z;
                    if z != 0.0 {
                        wr[nu] = x - w / z;
                    }
                    wi[nu - 1] = 0.0;
                    wi[nu] = 0.0;
                } else {
                    wr[nu - 1] = x + p;
                    wr[nu] = x + p;
                    wi[nu - 1] = -z;
                    wi[nu] = z;
                }
                nn -= 2;
                break;
            }
            if its >= HQR_ITERATIONS {
                return None;
            }
            if its > 0 && its % 10 == 0 {
                // exceptional shift breaks cycles of the standard one
                t += x;
                for i in 0..=nu {
                    a[(i, i)] -= x;
                }
                let s = a[(nu, nu - 1)].abs() + a[(nu - 1, nu - 2)].abs();
                x = 0.75 * s;
                y = x;
                w = -0.4375 * s * s;
            }
            its += 1;
            // form the shift and look for two consecutive small subdiagonal elements
            let mut m = nu - 2;
            loop {
                let z = a[(m, m)];
                let rr = x - z;
                let ss = y - z;
                p = (rr * ss - w) / a[(m + 1, m)] + a[(m, m + 1)];
                q = a[(m + 1, m + 1)] - z - rr - ss;
                r = a[(m + 2, m + 1)];
                let s = p.abs() + q.abs() + r.abs();
                p /= s;
                q /= s;
                r /= s;
                if m == l {
                    break;
                }
                let u = a[(m, m - 1)].abs() * (q.abs() + r.abs());
                let v = p.abs() * (a[(m - 1, m - 1)].abs() + z.abs() + a[(m + 1, m + 1)].abs());
                if u + v == v {
                    break;
                }
                m -= 1;
            }
            for i in (m + 2)..=nu {
                a[(i, i - 2)] = 0.0;
                if i != m + 2 {
                    a[(i, i - 3)] = 0.0;
                }
            }
            // double QR step on rows l..nn and columns m..nn
            let mut k = m;
            while k < nu {
                if k != m {
                    p = a[(k, k - 1)];
                    q = a[(k + 1, k - 1)];
                    r = 0.0;
                    if k != nu - 1 {
                        r = a[(k + 2, k - 1)];
                    }
                    x = p.abs() + q.abs() + r.abs();
                    if x != 0.0 {
                        p /= x;
                        q /= x;
                        r /= x;
                    }
                }
                let s = sign((p * p + q * q + r * r).sqrt(), p);
                if s != 0.0 {
                    if k == m {
                        if l != m {
                            a[(k, k - 1)] = -a[(k, k - 1)];
                        }
                    } else {
                        a[(k, k - 1)] = -s * x;
                    }
                    p += s;
                    x = p / s;
                    y = q / s;
                    let z = r / s;
                    q /= p;
                    r /= p;
                    for j in k..=nu {
                        let mut pp = a[(k, j)] + q * a[(k + 1, j)];
                        if k != nu - 1 {
                            pp += r * a[(k + 2, j)];
                            a[(k + 2, j)] -= pp * z;
                        }
                        a[(k + 1, j)] -= pp * y;
                        a[(k, j)] -= pp * x;
                    }
                    let mmin = if nu < k + 3 { nu } else { k + 3 };
                    for i in l..=mmin {
                        let mut pp = x * a[(i, k)] + y * a[(i, k + 1)];
                        if k != nu - 1 {
                            pp += z * a[(i, k + 2)];
                            a[(i, k + 2)] -= pp * r;
                        }
                        a[(i, k + 1)] -= pp * q;
                        a[(i, k)] -= pp;
                    }
                }
                k += 1;
            }
        }
    }
    Some(
        wr.into_iter()
            .zip(wi)
            .map(|(re, im)| C64::new(re, im))
            .collect(),
    )
}

/// Matrix exponential by scaling and squaring with the degree-13 Pade approximant (Higham 2005): accurate to a
/// few ulps of the norm for the small, possibly stiff matrices of a plant over one sample. An error (not a panic,
/// as nalgebra's `exp`) on a non-finite matrix or a singular Pade denominator.
pub fn expm(a: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    if a.ncols() != n {
        return invalid("expm needs a square matrix");
    }
    if n == 0 {
        return Ok(a.clone());
    }
    const B: [f64; 14] = [
        64764752532480000.0,
        32382376266240000.0,
        7771770303897600.0,
        1187353796428800.0,
        129060195264000.0,
        10559470521600.0,
        670442572800.0,
        33522128640.0,
        1323241920.0,
        40840800.0,
        960960.0,
        16380.0,
        182.0,
        1.0,
    ];
    const THETA13: f64 = 5.371920351148152;
    let norm1 = (0..n)
        .map(|j| a.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    if !norm1.is_finite() {
        return Err(QuadError::Numerical("expm: non-finite matrix".into()));
    }
    let s = if norm1 > THETA13 {
        (norm1 / THETA13).log2().ceil() as i32
    } else {
        0
    };
    let a = a * 2f64.powi(-s);
    let eye = DMatrix::<f64>::identity(n, n);
    let a2 = &a * &a;
    let a4 = &a2 * &a2;
    let a6 = &a4 * &a2;
    let u_inner = &a6 * (&a6 * B[13] + &a4 * B[11] + &a2 * B[9])
        + &a6 * B[7]
        + &a4 * B[5]
        + &a2 * B[3]
        + &eye * B[1];
    let u = &a * u_inner;
    let v = &a6 * (&a6 * B[12] + &a4 * B[10] + &a2 * B[8])
        + &a6 * B[6]
        + &a4 * B[4]
        + &a2 * B[2]
        + &eye * B[0];
    let mut r = (&v - &u)
        .lu()
        .solve(&(&v + &u))
        .ok_or_else(|| QuadError::Numerical("expm: singular Pade denominator".into()))?;
    for _ in 0..s {
        r = &r * &r;
    }
    Ok(r)
}

/// Dot product in four interleaved partial sums (a fixed order: the same data give the same bits on every
/// machine and thread count; four independent chains fill the vector unit).
#[inline(always)]
#[allow(clippy::needless_range_loop)]
pub fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut s = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            s[l] += x[l] * y[l];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x * y;
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}

/// Runs `kernel` compiled for AVX2 when the CPU has it, else as compiled for the baseline target: the one place
/// that picks the SIMD variant. `kernel` should be an `#[inline(always)]` closure over an `#[inline(always)]`
/// function, so that its body is inlined into (and vectorised for) the AVX2-enabled frame: left to the inliner, a
/// large closure stays out of line, compiled for the baseline, and the AVX2 frame only calls it (the Monte-Carlo
/// lanes ran at half speed that way).
#[inline(always)]
pub fn vectorised<R>(kernel: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<R>(kernel: impl FnOnce() -> R) -> R {
            kernel()
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { avx2(kernel) };
        }
    }
    kernel()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvalues_of_companion() {
        // z^2 - 1.6 z + 0.68: roots 0.8 +- 0.2j
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -0.68, 1.6]);
        let mut e = eigenvalues(&a).unwrap();
        e.sort_by(|a, b| a.im.total_cmp(&b.im));
        assert!((e[0] - C64::new(0.8, -0.2)).norm() < 1e-14);
        assert!((e[1] - C64::new(0.8, 0.2)).norm() < 1e-14);
    }

    #[test]
    fn eigenvalues_of_a_hard_closed_loop_matrix() {
        // companion matrix of (s + 1)^3 (s^2 + 4) (s + 1000)^2: a triple root, an imaginary pair, a wide range
        let mut poly = vec![1.0f64];
        for f in [
            vec![1.0, 3.0, 3.0, 1.0],
            vec![1.0, 0.0, 4.0],
            vec![1.0, 2000.0, 1e6],
        ] {
            let mut out = vec![0.0; poly.len() + f.len() - 1];
            for (i, a) in poly.iter().enumerate() {
                for (j, b) in f.iter().enumerate() {
                    out[i + j] += a * b;
                }
            }
            poly = out;
        }
        let n = poly.len() - 1;
        let mut m = DMatrix::zeros(n, n);
        for j in 0..n {
            m[(0, j)] = -poly[j + 1];
        }
        for i in 1..n {
            m[(i, i - 1)] = 1.0;
        }
        let mut ev = eigenvalues(&m).unwrap();
        ev.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
        assert!((ev[0].re + 1000.0).abs() < 1e-3 && (ev[1].re + 1000.0).abs() < 1e-3);
        assert!(ev[2..5]
            .iter()
            .all(|e| (e - C64::new(-1.0, 0.0)).norm() < 1e-3));
        assert!(
            (ev[5] - C64::new(0.0, -2.0)).norm() < 1e-8
                && (ev[6] - C64::new(0.0, 2.0)).norm() < 1e-8
        );
        // exact zeros and a repeated block: the pattern that stalls nalgebra's Schur iteration
        let mut z = DMatrix::zeros(6, 6);
        z[(0, 1)] = 1.0;
        for i in 2..6 {
            z[(i, i)] = -1000.0;
        }
        z[(5, 1)] = -1000.0;
        let ev = eigenvalues(&z).unwrap();
        assert_eq!(ev.iter().filter(|e| e.norm() < 1e-9).count(), 2);
        assert_eq!(
            ev.iter().filter(|e| (e.re + 1000.0).abs() < 1e-9).count(),
            4
        );
    }

    #[test]
    fn balance_terminates_on_extreme_and_overflowing_entries() {
        // row and column sums that overflow, or span the whole exponent range, used to loop forever
        for (a01, a10) in [
            (1e-300, 1e300),
            (f64::MAX, f64::MAX),
            (1e308, 1e-308),
            (1.0, 0.0),
        ] {
            let mut m =
                DMatrix::from_row_slice(3, 3, &[-1e78, a01, 0.0, a10, 1e78, a01, 0.0, a10, 0.0]);
            let orig = m.clone();
            let d = balance(&mut m);
            assert!(d.iter().all(|v| v.is_finite() && *v > 0.0));
            // D^-1 A D is the balanced matrix (to rounding of subnormal intermediates)
            for i in 0..3 {
                for j in 0..3 {
                    let back = orig[(i, j)] / d[i] * d[j];
                    let err = (back - m[(i, j)]).abs();
                    assert!(
                        err <= 1e-12 * back.abs() || !back.is_normal(),
                        "{back} {}",
                        m[(i, j)]
                    );
                }
            }
        }
        // a Hamiltonian-like 2x2 from the 1e78 system of issue 13
        let m = DMatrix::from_row_slice(2, 2, &[-1e78, -1.0, 1e156, 1e78]);
        assert_eq!(eigenvalues(&m).unwrap().len(), 2);
        let mut bad = DMatrix::from_element(1, 1, f64::NAN);
        balance(&mut bad);
        assert!(eigenvalues(&bad).is_err());
    }

    #[test]
    fn expm_of_rotation_and_stiff_diagonal() {
        let w = 3.0;
        let m = DMatrix::from_row_slice(2, 2, &[0.0, w, -w, 0.0]);
        let e = expm(&m).unwrap();
        assert!((e[(0, 0)] - w.cos()).abs() < 1e-14 && (e[(0, 1)] - w.sin()).abs() < 1e-14);
        let m = DMatrix::from_row_slice(2, 2, &[-24.77, 0.0, 0.0, -1e-6]);
        let e = expm(&m).unwrap();
        assert!((e[(0, 0)] / (-24.77f64).exp() - 1.0).abs() < 1e-12);
        assert!((e[(1, 1)] - (-1e-6f64).exp()).abs() < 1e-15);
        assert!(expm(&DMatrix::from_element(1, 1, f64::INFINITY)).is_err());
    }

    #[test]
    fn vectorised_runs_the_kernel_once() {
        let mut calls = 0;
        let r = vectorised(|| {
            calls += 1;
            (0..8).map(|i| i as f64).sum::<f64>()
        });
        assert_eq!((r, calls), (28.0, 1));
    }
}
