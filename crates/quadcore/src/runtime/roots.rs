//! Poles, zeros and gain of a SISO state-space model, the input of the second-order-section realisation.
//!
//! Poles are the eigenvalues of A; zeros the eigenvalues of A - B C / D (D != 0) or, for a strictly proper model,
//! of a Moebius-transformed model w = 1 / (z - alpha) that makes the feed-through non-zero. Everything stays in real
//! arithmetic so complex roots come out as exact conjugate pairs (2x2 blocks of the real Schur form).

use crate::error::{invalid, QuadError, Result};
use nalgebra::{Complex, DMatrix, Schur};

/// A complex number in f64.
pub type C64 = Complex<f64>;

/// Diagonal similarity balancing by powers of two (Parlett-Reinsch, as LAPACK `gebal`): exact in floating point and
/// makes the eigenvalues of badly scaled realisations (companion forms) much more accurate.
fn balance(m: &mut DMatrix<f64>) {
    let n = m.nrows();
    const RADIX: f64 = 2.0;
    for _ in 0..100 {
        let mut done = true;
        for i in 0..n {
            let (mut c, mut r) = (0.0, 0.0);
            for j in 0..n {
                if j != i {
                    c += m[(j, i)].abs();
                    r += m[(i, j)].abs();
                }
            }
            if c == 0.0 || r == 0.0 {
                continue;
            }
            let s = c + r;
            let mut f = 1.0;
            let mut g = r / RADIX;
            while c < g {
                f *= RADIX;
                c *= RADIX * RADIX;
            }
            g = r * RADIX;
            while c > g {
                f /= RADIX;
                c /= RADIX * RADIX;
            }
            if (c + r) / f < 0.95 * s {
                done = false;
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
}

/// Eigenvalues of a real square matrix (balanced real Schur form); complex ones in exact conjugate pairs.
pub fn eigenvalues(m: &DMatrix<f64>) -> Result<Vec<C64>> {
    if m.nrows() == 0 {
        return Ok(Vec::new());
    }
    let mut mb = m.clone();
    balance(&mut mb);
    let schur = Schur::try_new(mb, f64::EPSILON, 100_000).ok_or_else(|| {
        QuadError::Numerical("eigenvalues: the Schur iteration did not converge".into())
    })?;
    Ok(schur.complex_eigenvalues().iter().copied().collect())
}

/// A SISO state-space model (A n x n, B n x 1, C 1 x n, D) in nalgebra form, validated.
pub struct Siso {
    pub a: DMatrix<f64>,
    pub b: DMatrix<f64>,
    pub c: DMatrix<f64>,
    pub d: f64,
}

impl Siso {
    /// Builds from row-major A (n*n), B (n), C (n), D; checks sizes and finiteness.
    pub fn new(a: &[f64], b: &[f64], c: &[f64], d: f64) -> Result<Self> {
        let n = b.len();
        if a.len() != n * n {
            return invalid(format!(
                "a must have n*n = {} entries for n = {n} states (len(b)), got {}",
                n * n,
                a.len()
            ));
        }
        if c.len() != n {
            return invalid(format!("c must have {n} entries (len(b)), got {}", c.len()));
        }
        crate::error::check_finite("a", a)?;
        crate::error::check_finite("b", b)?;
        crate::error::check_finite("c", c)?;
        if !d.is_finite() {
            return invalid(format!("d must be finite, got {d}"));
        }
        Ok(Self {
            a: DMatrix::from_row_slice(n, n, a),
            b: DMatrix::from_column_slice(n, 1, b),
            c: DMatrix::from_row_slice(1, n, c),
            d,
        })
    }

    pub fn order(&self) -> usize {
        self.b.nrows()
    }

    /// G(z) at a real point z (None when z is a pole to working precision).
    pub fn eval_real(&self, z: f64) -> Option<f64> {
        let n = self.order();
        if n == 0 {
            return Some(self.d);
        }
        let m = DMatrix::<f64>::identity(n, n) * z - &self.a;
        let x = m.lu().solve(&self.b)?;
        let g = self.d + (&self.c * x)[(0, 0)];
        g.is_finite().then_some(g)
    }

    /// Relative degree: index of the first Markov parameter (D, CB, CAB, ...) that is not negligible against the
    /// scale |C| |A|^k |B|; n + 1 when the transfer function is zero.
    fn relative_degree(&self) -> usize {
        let n = self.order();
        let scale_c = self.c.norm();
        let scale_b = self.b.norm();
        let na = self.a.norm().max(1e-300);
        if self.d != 0.0 && self.d.abs() > 1e-13 * (self.d.abs() + scale_c * scale_b) {
            return 0;
        }
        let mut v = self.b.clone();
        let mut scale = scale_b;
        for k in 1..=n {
            let markov = (&self.c * &v)[(0, 0)];
            if markov.abs() > 1e-12 * scale_c * scale {
                return k;
            }
            v = &self.a * v;
            scale *= na;
        }
        n + 1
    }
}

/// Zeros, poles and gain k of H(z) = k prod(z - z_i) / prod(z - p_j).
pub struct Zpk {
    pub zeros: Vec<C64>,
    pub poles: Vec<C64>,
    pub gain: f64,
}

/// Real points tried as the Moebius shift and as the gain-matching point: away from the unit circle where a
/// controller's roots live.
const PROBES: [f64; 8] = [2.0, -2.0, 1.5, -1.5, 3.0, -3.0, 5.0, -5.0];

fn min_dist(x: f64, roots: &[C64]) -> f64 {
    roots
        .iter()
        .map(|r| (C64::new(x, 0.0) - r).norm())
        .fold(f64::INFINITY, f64::min)
}

/// Zeros / poles / gain of a SISO model (the gain matched at a real probe point away from all roots).
pub fn zpk(sys: &Siso) -> Result<Zpk> {
    let n = sys.order();
    if n == 0 {
        return Ok(Zpk {
            zeros: Vec::new(),
            poles: Vec::new(),
            gain: sys.d,
        });
    }
    let poles = eigenvalues(&sys.a)?;
    let r = sys.relative_degree();
    if r > n {
        // H = 0: no zeros, zero gain.
        return Ok(Zpk {
            zeros: Vec::new(),
            poles,
            gain: 0.0,
        });
    }
    let zeros = if r == 0 {
        let m = &sys.a - &sys.b * &sys.c / sys.d;
        eigenvalues(&m)?
    } else {
        // w = 1 / (z - alpha):  H~(w) = H(alpha + 1/w) has A~ = -R, B~ = B, C~ = -C R^2, D~ = H(alpha) with
        // R = (alpha I - A)^-1; the zeros at infinity of H map to w = 0 and are dropped (the r smallest |w|).
        let alpha = PROBES
            .iter()
            .copied()
            .filter_map(|x| {
                sys.eval_real(x)
                    .map(|g| (x, g.abs() * min_dist(x, &poles).min(1.0)))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(x, _)| x)
            .ok_or_else(|| QuadError::Numerical("zeros: no usable probe point".into()))?;
        let eye = DMatrix::<f64>::identity(n, n);
        let rm = (&eye * alpha - &sys.a)
            .try_inverse()
            .ok_or_else(|| QuadError::Numerical("zeros: probe point is a pole".into()))?;
        let dt = sys.eval_real(alpha).unwrap_or(0.0);
        if dt == 0.0 {
            return Err(QuadError::Numerical(
                "zeros: the transfer function vanishes at the probe point".into(),
            ));
        }
        let ct = -(&sys.c * &rm * &rm);
        let m = -&rm - &sys.b * ct / dt;
        let mut w = eigenvalues(&m)?;
        w.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
        w.iter()
            .skip(r)
            .map(|wi| C64::new(alpha, 0.0) + wi.inv())
            .collect()
    };
    // Gain from H at the probe point farthest from every root (real, so the ratio is real).
    let roots: Vec<C64> = zeros.iter().chain(poles.iter()).copied().collect();
    let z0 = PROBES
        .iter()
        .copied()
        .max_by(|a, b| min_dist(*a, &roots).total_cmp(&min_dist(*b, &roots)))
        .unwrap_or(2.0);
    let h0 = sys
        .eval_real(z0)
        .ok_or_else(|| QuadError::Numerical("gain: probe point is a pole".into()))?;
    let zc = C64::new(z0, 0.0);
    let num: C64 = zeros.iter().map(|z| zc - z).product();
    let den: C64 = poles.iter().map(|p| zc - p).product();
    let ratio = num / den;
    let gain = h0 / ratio.re;
    if !gain.is_finite() {
        return Err(QuadError::Numerical(
            "gain: could not match the gain of the factored model".into(),
        ));
    }
    Ok(Zpk { zeros, poles, gain })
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
    fn zpk_of_strictly_proper_and_proper() {
        // H = 2 (z - 0.3) / ((z - 0.5)(z - 0.8)) in controllable form: den z^2 - 1.3 z + 0.4
        let sys = Siso::new(&[1.3, -0.4, 1.0, 0.0], &[1.0, 0.0], &[2.0, -0.6], 0.0).unwrap();
        let z = zpk(&sys).unwrap();
        assert_eq!(z.zeros.len(), 1);
        assert!((z.zeros[0] - C64::new(0.3, 0.0)).norm() < 1e-12);
        assert!((z.gain - 2.0).abs() < 1e-12);
        // + D = 1: H = (z^2 + 0.7 z - 0.2) / den
        let sys = Siso::new(&[1.3, -0.4, 1.0, 0.0], &[1.0, 0.0], &[2.0, -0.6], 1.0).unwrap();
        let z = zpk(&sys).unwrap();
        assert_eq!(z.zeros.len(), 2);
        assert!((z.gain - 1.0).abs() < 1e-12);
        let prod: C64 = z.zeros.iter().product();
        assert!((prod.re + 0.2).abs() < 1e-12);
    }
}
