//! H-infinity (L-infinity) norm of a state-space system by the Boyd-Balakrishnan / Bruinsma-Steinbuch
//! two-step algorithm: a lower bound from frequency evaluations, then the imaginary-axis eigenvalues of the
//! Hamiltonian at a level slightly above it give the frequency intervals where the largest singular value
//! exceeds that level; their midpoints raise the lower bound. Quadratic convergence, a handful of iterations.
//!
//! Discrete systems are mapped to continuous ones by the bilinear map z = (1 + s) / (1 - s), which keeps the
//! norm and maps the unit circle onto the imaginary axis (theta = 2 atan(omega)).

use nalgebra::DMatrix;

use crate::error::{invalid, QuadError, Result};
use crate::golden::golden_section;
use crate::linalg::{self, eigenvalues, C64};
use crate::lti::{FrequencyEvaluator, StateSpace, TimeBase};

/// The result of [`hinfnorm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HinfNorm {
    /// sup over frequency of the largest singular value (infinite for poles on the stability boundary).
    pub norm: f64,
    /// Frequency of the peak, rad/s (rad/s of physical time for discrete systems; `inf` when the peak is the
    /// feed-through at infinite frequency of a continuous system).
    pub omega: f64,
    /// All poles strictly inside the stability region (then `norm` is the H-inf norm, else the L-inf norm).
    pub stable: bool,
}

fn largest_singular_value(g: &DMatrix<C64>) -> Result<f64> {
    if g.len() == 1 {
        return Ok(g[(0, 0)].norm());
    }
    let svd =
        nalgebra::linalg::SVD::try_new_unordered(g.clone(), false, false, f64::EPSILON, 10_000)
            .ok_or_else(|| {
                QuadError::Numerical("SVD of the frequency response did not converge".into())
            })?;
    Ok(svd.singular_values.iter().cloned().fold(0.0, f64::max))
}

fn real_largest_singular_value(d: &DMatrix<f64>) -> Result<f64> {
    largest_singular_value(&linalg::complex(d))
}

/// The Hamiltonian whose imaginary eigenvalues j w are the frequencies where G(j w) has singular value gamma
/// (gamma > sigma_max(D)).
fn hamiltonian(sys: &StateSpace, gamma: f64) -> Result<DMatrix<f64>> {
    let (a, b, c, d) = (sys.a(), sys.b(), sys.c(), sys.d());
    let n = a.nrows();
    let g2 = gamma * gamma;
    let r = d.transpose() * d - DMatrix::identity(d.ncols(), d.ncols()) * g2;
    let s = d * d.transpose() - DMatrix::identity(d.nrows(), d.nrows()) * g2;
    let ri = r
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("D'D - gamma^2 I is singular".into()))?;
    let si = s
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("DD' - gamma^2 I is singular".into()))?;
    let bri = b * &ri;
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n))
        .copy_from(&(a - &bri * d.transpose() * c));
    h.view_mut((0, n), (n, n))
        .copy_from(&(&bri * b.transpose() * (-gamma)));
    h.view_mut((n, 0), (n, n))
        .copy_from(&(c.transpose() * &si * c * gamma));
    h.view_mut((n, n), (n, n))
        .copy_from(&(-a.transpose() + c.transpose() * d * ri * b.transpose()));
    Ok(h)
}

/// sigma_max of G(j omega) (rad/s).
fn sigma_max(fe: &FrequencyEvaluator, omega: f64) -> Result<f64> {
    let g = fe
        .eval(C64::new(0.0, omega))
        .ok_or_else(|| QuadError::Numerical(format!("s I - A is singular at s = j {omega}")))?;
    largest_singular_value(&g)
}

/// Golden-section search for the largest singular value on [lo, hi] (rad/s); returns (value, frequency).
fn golden_max(fe: &FrequencyEvaluator, lo: f64, hi: f64) -> Result<(f64, f64)> {
    let done = |a: f64, b: f64| (b - a) <= 1e-10 * b.abs().max(1e-300);
    let (w, v) = golden_section(|w| sigma_max(fe, w), lo, hi, 60, done, |f1, f2| f1 > f2)?;
    Ok((v, w))
}

/// Continuous-time L-inf norm: returns (norm, peak frequency) for a system without imaginary-axis poles.
fn linf_continuous(sys: &StateSpace, poles: &[C64], tol: f64) -> Result<(f64, f64)> {
    // Initial lower bound: infinite frequency, DC, the pole frequencies and a coarse log sweep between them.
    let fe = FrequencyEvaluator::new(sys);
    let mut lb = real_largest_singular_value(sys.d())?;
    let mut w_peak = f64::INFINITY;
    let zero = |m: &DMatrix<f64>| m.iter().all(|v| *v == 0.0);
    if zero(sys.b()) || zero(sys.c()) {
        // G = D at every frequency. No Hamiltonian to ask: its gamma^2 ~ D'D under- or overflows for an extreme D
        // (issue 13: |D| below ~1e-150), and C'C or B B' for an extreme C or B beside a zero B or C.
        return Ok((lb, w_peak));
    }
    let mut candidates = vec![0.0];
    let mags: Vec<f64> = poles
        .iter()
        .map(|p| p.norm())
        .filter(|m| *m > 0.0)
        .collect();
    candidates.extend(poles.iter().map(|p| p.im.abs()).filter(|w| *w > 0.0));
    candidates.extend(mags.iter().cloned());
    if let (Some(lo), Some(hi)) = (
        mags.iter().cloned().reduce(f64::min),
        mags.iter().cloned().reduce(f64::max),
    ) {
        let (lo, hi) = ((lo / 10.0).log10(), (hi * 10.0).log10());
        let k = 40;
        candidates.extend((0..=k).map(|i| 10f64.powf(lo + (hi - lo) * i as f64 / k as f64)));
    }
    candidates.sort_by(|x, y| x.total_cmp(y));
    candidates.dedup();
    let mut values = Vec::with_capacity(candidates.len());
    for &w in &candidates {
        values.push(sigma_max(&fe, w)?);
    }
    if let Some((i, &v)) = values.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
        if v > lb {
            lb = v;
            w_peak = candidates[i];
            // polish the best grid point between its neighbours: the Hamiltonian test then usually confirms
            // at once instead of taking a few midpoint rounds (each an eigenvalue problem of order 2n)
            let lo = if i > 0 { candidates[i - 1] } else { 0.0 };
            let hi = candidates
                .get(i + 1)
                .copied()
                .unwrap_or(2.0 * candidates[i]);
            let (v2, w2) = golden_max(&fe, lo, hi)?;
            if v2 > lb {
                lb = v2;
                w_peak = w2;
            }
        }
    }
    if lb == 0.0 {
        return Ok((0.0, 0.0));
    }
    for _ in 0..200 {
        let gamma = (1.0 + 2.0 * tol) * lb;
        let h = hamiltonian(sys, gamma)?;
        let scale = h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut ws: Vec<f64> = eigenvalues(&h)?
            .into_iter()
            .filter(|l| l.im > 0.0 && l.re.abs() <= 1e-6 * l.norm() + 1e-14 * scale)
            .map(|l| l.im)
            .collect();
        if ws.is_empty() {
            return Ok((lb, w_peak));
        }
        ws.push(0.0);
        ws.sort_by(|x, y| x.total_cmp(y));
        let mut improved = false;
        let mut best_pair = None;
        for pair in ws.windows(2) {
            let m = 0.5 * (pair[0] + pair[1]);
            let v = sigma_max(&fe, m)?;
            if v > lb * (1.0 + tol) {
                improved = true;
            }
            if v > lb {
                lb = v;
                w_peak = m;
                best_pair = Some((pair[0], pair[1]));
            }
        }
        if let Some((lo, hi)) = best_pair {
            let (v2, w2) = golden_max(&fe, lo, hi)?;
            if v2 > lb {
                lb = v2;
                w_peak = w2;
            }
        }
        // Eigenvalues flagged imaginary by the (deliberately loose) test but no interval above the level: the
        // lower bound is the peak. A loose test costs evaluations only; a tight one misses flat peaks.
        if !improved {
            return Ok((lb, w_peak));
        }
    }
    Err(QuadError::Numerical(
        "H-inf norm: the two-step iteration did not converge in 200 steps".into(),
    ))
}

/// H-inf norm of a continuous or discrete system (its time base says which), to relative accuracy `tol` (the true
/// norm lies in [norm, norm (1 + 2 tol)]).
pub fn hinfnorm(sys: &StateSpace, tol: f64) -> Result<HinfNorm> {
    if !(tol.is_finite() && tol > 0.0 && tol < 0.1) {
        return invalid(format!("tol must be in (0, 0.1), got {tol}"));
    }
    let poles = eigenvalues(sys.a())?;
    // eigenvalues carry an error of about eps times the norm of the balanced A (they are computed from it), which
    // is far below the norm of an extremely scaled realisation
    let amax = |m: &DMatrix<f64>| m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    let mut balanced = sys.a().clone();
    linalg::balance(&mut balanced);
    let scale = 1.0 + amax(sys.a()).min(amax(&balanced));
    match sys.time() {
        TimeBase::Continuous => {
            let on_axis = poles.iter().any(|p| p.re.abs() <= 1e-13 * scale);
            if on_axis {
                return Ok(HinfNorm {
                    norm: f64::INFINITY,
                    omega: poles
                        .iter()
                        .find(|p| p.re.abs() <= 1e-13 * scale)
                        .map_or(0.0, |p| p.im.abs()),
                    stable: false,
                });
            }
            let stable = poles.iter().all(|p| p.re < 0.0);
            let (norm, omega) = linf_rescaled(sys, poles, tol)?;
            Ok(HinfNorm {
                norm,
                omega,
                stable,
            })
        }
        TimeBase::Discrete(h) => {
            if let Some(p) = poles
                .iter()
                .find(|p| (p.norm() - 1.0).abs() <= 1e-13 * scale)
            {
                return Ok(HinfNorm {
                    norm: f64::INFINITY,
                    omega: p.arg().abs() / h,
                    stable: false,
                });
            }
            let stable = poles.iter().all(|p| p.norm() < 1.0);
            let cont = bilinear_to_continuous(sys)?;
            let cpoles = eigenvalues(cont.a())?;
            let (norm, wc) = linf_rescaled(&cont, cpoles, tol)?;
            Ok(HinfNorm {
                norm,
                omega: 2.0 * wc.atan() / h,
                stable,
            })
        }
    }
}

/// Entries beyond this magnitude (or non-zero below its inverse) make the Hamiltonian's products (C' C, B B' ~
/// entry^2) overflow (underflow): such models are rescaled first. Models inside it are used as given, so their results do not move by a rounding.
const EXTREME: f64 = 1.2676506002282294e30; // 2^100

/// [`linf_continuous`] of a model with extreme entries, through an equivalent one whose entries are moderate:
/// a state balancing D^-1 A D, a time scale s = k s' (A/k, B/k; frequencies scale by k), an input/output balance
/// (B beta, C / beta) and a common gain sigma (B, C by sigma^1/2, D by sigma; the norm scales by sigma), all by
/// powers of two, so the scaled transfer function is exact.
fn linf_rescaled(sys: &StateSpace, poles: Vec<C64>, tol: f64) -> Result<(f64, f64)> {
    let moderate = |m: &DMatrix<f64>| {
        m.iter()
            .all(|v| *v == 0.0 || (v.abs() <= EXTREME && v.abs() >= 1.0 / EXTREME))
    };
    if sys.order() == 0
        || [sys.a(), sys.b(), sys.c(), sys.d()]
            .iter()
            .all(|m| moderate(m))
    {
        return linf_continuous(sys, &poles, tol);
    }
    let amax = |m: &DMatrix<f64>| m.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    let log2 = |m: &DMatrix<f64>| {
        Some(amax(m))
            .filter(|x| *x > 0.0 && x.is_finite())
            .map(f64::log2)
    };
    let bal = sys.balanced()?;
    let (mut a, mut b, mut c, mut d) = (
        bal.a().clone(),
        bal.b().clone(),
        bal.c().clone(),
        bal.d().clone(),
    );
    let k = log2(&a).map_or(1.0, |e| 2f64.powi(e.round() as i32));
    a.unscale_mut(k);
    b.unscale_mut(k);
    let mut gain_exponent = 0;
    if let (Some(eb), Some(ec)) = (log2(&b), log2(&c)) {
        // exponents, not ratios, which may overflow
        let ed = log2(&d).unwrap_or(f64::NEG_INFINITY);
        let g = -(0.5 * (eb + ec).max(ed)).round() as i32;
        let half = (0.5 * (ec - eb)).round() as i32;
        b.scale_mut(2f64.powi(half + g));
        c.scale_mut(2f64.powi(g - half));
        d.scale_mut(2f64.powi(g) * 2f64.powi(g));
        gain_exponent = g;
    }
    let scaled = StateSpace::new(a, b, c, d, TimeBase::Continuous)?;
    let poles: Vec<C64> = poles.into_iter().map(|p| p / k).collect();
    let (norm, omega) = linf_continuous(&scaled, &poles, tol)?;
    let unscale = 2f64.powi(-gain_exponent);
    Ok((norm * unscale * unscale, omega * k))
}

/// The continuous system with G_c(s) = G_d((1 + s) / (1 - s)).
fn bilinear_to_continuous(sys: &StateSpace) -> Result<StateSpace> {
    let n = sys.order();
    let api = (sys.a() + DMatrix::identity(n, n))
        .try_inverse()
        .ok_or_else(|| QuadError::Numerical("A + I is singular (pole at z = -1)".into()))?;
    let r2 = std::f64::consts::SQRT_2;
    let a = &api * (sys.a() - DMatrix::identity(n, n));
    let b = &api * sys.b() * r2;
    let c = sys.c() * &api * r2;
    let d = sys.d() - sys.c() * &api * sys.b();
    StateSpace::new(a, b, c, d, TimeBase::Continuous)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ss(a: &[f64], b: &[f64], c: &[f64], d: f64) -> StateSpace {
        StateSpace::siso("sys", a, b, c, d, TimeBase::Continuous).unwrap()
    }

    fn ss_dt(a: &[f64], b: &[f64], c: &[f64], d: f64, dt: f64) -> StateSpace {
        StateSpace::siso("sys", a, b, c, d, TimeBase::Discrete(dt)).unwrap()
    }

    #[test]
    fn second_order_resonance_matches_closed_form() {
        // wn^2 / (s^2 + 2 zeta wn s + wn^2): peak 1 / (2 zeta sqrt(1 - zeta^2)) at wn sqrt(1 - 2 zeta^2).
        let (wn, z) = (10.0f64, 0.1f64);
        let sys = ss(
            &[0.0, 1.0, -wn * wn, -2.0 * z * wn],
            &[0.0, 1.0],
            &[wn * wn, 0.0],
            0.0,
        );
        let r = hinfnorm(&sys, 1e-10).unwrap();
        let exact = 1.0 / (2.0 * z * (1.0 - z * z).sqrt());
        assert!(
            (r.norm - exact).abs() < 1e-8 * exact,
            "{} vs {exact}",
            r.norm
        );
        assert!((r.omega - wn * (1.0 - 2.0 * z * z).sqrt()).abs() < 1e-3);
        assert!(r.stable);
    }

    #[test]
    fn first_order_peaks_at_dc_and_static_gain_at_infinity() {
        let lag = ss(&[-2.0], &[1.0], &[4.0], 0.0);
        let r = hinfnorm(&lag, 1e-10).unwrap();
        assert!((r.norm - 2.0).abs() < 1e-9 && r.omega == 0.0);
        // (s + 10) / (s + 1) has |G(0)| = 10 > |G(inf)| = 1; (s + 1) / (s + 10) peaks at infinity.
        let hp = ss(&[-10.0], &[1.0], &[-9.0], 1.0);
        let r = hinfnorm(&hp, 1e-10).unwrap();
        assert!((r.norm - 1.0).abs() < 1e-9 && r.omega.is_infinite());
    }

    #[test]
    fn unstable_and_marginal_systems() {
        let unstable = ss(&[1.0], &[1.0], &[1.0], 0.0);
        let r = hinfnorm(&unstable, 1e-10).unwrap();
        assert!(!r.stable && (r.norm - 1.0).abs() < 1e-9); // L-inf norm of 1/(s-1)
        let integrator = ss(&[0.0], &[1.0], &[1.0], 0.0);
        assert!(hinfnorm(&integrator, 1e-10).unwrap().norm.is_infinite());
    }

    #[test]
    fn discrete_resonance_matches_dense_sweep() {
        // z-domain second-order resonance: poles at 0.95 e^{+-j 0.3}.
        let (r0, th) = (0.95f64, 0.3f64);
        let dt = 0.01;
        let sys = ss_dt(
            &[2.0 * r0 * th.cos(), -r0 * r0, 1.0, 0.0],
            &[1.0, 0.0],
            &[0.0, 1.0],
            0.0,
            dt,
        );
        let res = hinfnorm(&sys, 1e-10).unwrap();
        let mut best = (0.0, 0.0);
        for i in 0..200_000 {
            let t = std::f64::consts::PI * i as f64 / 200_000.0;
            let z = C64::new(t.cos(), t.sin());
            let v = sys.eval(z).unwrap()[(0, 0)].norm();
            if v > best.0 {
                best = (v, t / dt);
            }
        }
        assert!(
            (res.norm - best.0).abs() < 1e-6 * best.0,
            "{} vs {}",
            res.norm,
            best.0
        );
        assert!((res.omega - best.1).abs() < 0.05);
        assert!(res.stable);
    }

    #[test]
    fn mimo_two_peaks() {
        // diag(1/(s^2 + 0.2 s + 1), 3/(s + 1)): peaks 5.025 at about 1 rad/s and 3 at DC.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, -1.0, -0.2, 0.0, 0.0, 0.0, -1.0]);
        let b = DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
        let c = DMatrix::from_row_slice(2, 3, &[1.0, 0.0, 0.0, 0.0, 0.0, 3.0]);
        let d = DMatrix::zeros(2, 2);
        let sys = StateSpace::new(a, b, c, d, TimeBase::Continuous).unwrap();
        let r = hinfnorm(&sys, 1e-10).unwrap();
        let exact = 1.0 / (2.0 * 0.1 * (1.0f64 - 0.01).sqrt());
        assert!((r.norm - exact).abs() < 1e-8 * exact);
    }

    #[test]
    fn bad_input_is_an_error() {
        let sys = ss(&[-1.0], &[1.0], &[1.0], 0.0);
        assert!(hinfnorm(&sys, 0.0).is_err());
        assert!(hinfnorm(&sys, 0.5).is_err());
    }

    #[test]
    fn extreme_magnitudes_finish_with_the_scale_free_answer() {
        // issue 13: 1e78 / (s + 1e78) and wn = 1e80 resonances looped forever in the balancing
        let r = hinfnorm(&ss(&[-1e78], &[1.0], &[1e78], 0.0), 1e-10).unwrap();
        assert!(
            (r.norm - 1.0).abs() < 1e-9 && r.omega == 0.0 && r.stable,
            "{r:?}"
        );
        // a gain so small that C' C underflows
        let r = hinfnorm(&ss(&[-1.0], &[1.0], &[1e-170], 0.0), 1e-10).unwrap();
        assert!(
            (r.norm / 1e-170 - 1.0).abs() < 1e-9 && r.omega == 0.0,
            "{r:?}"
        );
        // issue 13: a feed-through alone (B = C = 0) below ~1e-150 or above ~1e150 put gamma^2 out of range
        for d in [1e-300, 1e-200, 1e-160, 1e200, 1e300] {
            let r = hinfnorm(&ss(&[-1.0], &[0.0], &[0.0], d), 1e-10).unwrap();
            assert!((r.norm / d - 1.0).abs() < 1e-12 && r.stable, "{d}: {r:?}");
            let r = hinfnorm(&ss(&[], &[], &[], -d), 1e-10).unwrap();
            assert!((r.norm / d - 1.0).abs() < 1e-12, "static {d}: {r:?}");
        }
        let r = hinfnorm(&ss(&[-1.0], &[1e-200], &[1e-200], 1e-300), 1e-10).unwrap();
        assert!((r.norm / 1e-300 - 1.0).abs() < 1e-9, "{r:?}");
        for (b, c) in [(0.0, 1e150), (1e150, 0.0)] {
            let r = hinfnorm(&ss(&[-1.0], &[b], &[c], 1e-300), 1e-10).unwrap();
            assert!((r.norm / 1e-300 - 1.0).abs() < 1e-12, "{b} {c}: {r:?}");
        }
        let z = 0.1f64;
        let exact = 1.0 / (2.0 * z * (1.0 - z * z).sqrt());
        for wn in [1e80f64, 1e120] {
            // python-control's realisation of wn^2 / (s^2 + 2 zeta wn s + wn^2)
            let sys = ss(
                &[-2.0 * z * wn, -wn * wn, 1.0, 0.0],
                &[1.0, 0.0],
                &[0.0, wn * wn],
                0.0,
            );
            let r = hinfnorm(&sys, 1e-10).unwrap();
            assert!((r.norm - exact).abs() < 1e-7 * exact, "wn {wn}: {r:?}");
            let w_peak = wn * (1.0 - 2.0 * z * z).sqrt();
            assert!((r.omega / w_peak - 1.0).abs() < 1e-3, "wn {wn}: {r:?}");
        }
    }
}
