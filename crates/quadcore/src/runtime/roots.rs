//! Poles, zeros and gain of a SISO state-space model, the input of the second-order-section realisation.
//!
//! Poles are the eigenvalues of A; zeros the eigenvalues of A - B C / D (D != 0) or, for a strictly proper model,
//! of a Moebius-transformed model w = 1 / (z - alpha) that makes the feed-through non-zero. Everything stays in real
//! arithmetic so complex roots come out as exact conjugate pairs (2x2 blocks of the real Schur form).

use crate::error::{QuadError, Result};
use crate::linalg::{eigenvalues, C64};
use crate::lti::StateSpace;
use nalgebra::DMatrix;

/// Relative degree: index of the first Markov parameter (D, CB, CAB, ...) that is not negligible against the
/// scale |C| |A|^k |B|; n + 1 when the transfer function is zero.
fn relative_degree(sys: &StateSpace) -> usize {
    let n = sys.order();
    let (a, b, c, d) = (sys.a(), sys.b(), sys.c(), sys.feedthrough());
    let scale_c = c.norm();
    let scale_b = b.norm();
    let na = a.norm().max(1e-300);
    if d != 0.0 && d.abs() > 1e-13 * (d.abs() + scale_c * scale_b) {
        return 0;
    }
    let mut v = b.clone();
    let mut scale = scale_b;
    for k in 1..=n {
        let markov = (c * &v)[(0, 0)];
        if markov.abs() > 1e-12 * scale_c * scale {
            return k;
        }
        v = a * v;
        scale *= na;
    }
    n + 1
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
pub fn zpk(sys: &StateSpace) -> Result<Zpk> {
    let n = sys.order();
    if n == 0 {
        return Ok(Zpk {
            zeros: Vec::new(),
            poles: Vec::new(),
            gain: sys.feedthrough(),
        });
    }
    let poles = sys.poles()?;
    let r = relative_degree(sys);
    if r > n {
        // H = 0: no zeros, zero gain.
        return Ok(Zpk {
            zeros: Vec::new(),
            poles,
            gain: 0.0,
        });
    }
    let zeros = if r == 0 {
        let m = sys.a() - sys.b() * sys.c() / sys.feedthrough();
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
        let rm = (&eye * alpha - sys.a())
            .try_inverse()
            .ok_or_else(|| QuadError::Numerical("zeros: probe point is a pole".into()))?;
        let dt = sys.eval_real(alpha).unwrap_or(0.0);
        if dt == 0.0 {
            return Err(QuadError::Numerical(
                "zeros: the transfer function vanishes at the probe point".into(),
            ));
        }
        let ct = -(sys.c() * &rm * &rm);
        let m = -&rm - sys.b() * ct / dt;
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
    use crate::lti::TimeBase;

    fn siso(d: f64) -> StateSpace {
        let a = [1.3, -0.4, 1.0, 0.0];
        StateSpace::siso(
            "K",
            &a,
            &[1.0, 0.0],
            &[2.0, -0.6],
            d,
            TimeBase::Discrete(1e-3),
        )
        .unwrap()
    }

    #[test]
    fn zpk_of_strictly_proper_and_proper() {
        // H = 2 (z - 0.3) / ((z - 0.5)(z - 0.8)) in controllable form: den z^2 - 1.3 z + 0.4
        let sys = siso(0.0);
        let z = zpk(&sys).unwrap();
        assert_eq!(z.zeros.len(), 1);
        assert!((z.zeros[0] - C64::new(0.3, 0.0)).norm() < 1e-12);
        assert!((z.gain - 2.0).abs() < 1e-12);
        // + D = 1: H = (z^2 + 0.7 z - 0.2) / den
        let sys = siso(1.0);
        let z = zpk(&sys).unwrap();
        assert_eq!(z.zeros.len(), 2);
        assert!((z.gain - 1.0).abs() < 1e-12);
        let prod: C64 = z.zeros.iter().product();
        assert!((prod.re + 0.2).abs() < 1e-12);
    }
}
