//! Time-domain (output-error) refinement of a fitted transfer function: Levenberg-Marquardt on the simulation
//! error y - y_hat (initial state estimated by least squares, as the fit percent does), in the same stable
//! parametrisation as the frequency-domain fit. It is what MATLAB's `tfest` minimises on time-domain data
//! and what the fit percent measures; it matters for short, aperiodic records (stick inputs) whose frequency
//! response is coarse.

use super::fitting::{Params, TfFit};
use super::simulate::{delayed, discretize, initial_state, SimOptions};
use crate::error::{check_finite, invalid, QuadError, Result};
use nalgebra::{DMatrix, DVector};

/// Largest delay (s) the refinement may estimate.
pub const MAX_DELAY: f64 = 0.5;

fn residual(
    p: &Params,
    omega0: f64,
    u: &[f64],
    y: &[f64],
    dt: f64,
    delay: f64,
    sim: &SimOptions,
) -> Option<Vec<f64>> {
    let (num, den, _, _) = p.physical(omega0);
    let m = discretize(&num, &den, dt, sim.hold).ok()?;
    let yf = m.run(&delayed(u, dt, delay));
    let mut e: Vec<f64> = y.iter().zip(&yf).map(|(a, b)| a - b).collect();
    if sim.estimate_initial && m.n > 0 {
        let x0 = initial_state(&m, &e)?;
        for (ek, fk) in e.iter_mut().zip(m.free(&x0, y.len())) {
            *ek -= fk;
        }
    }
    e.iter().all(|v| v.is_finite()).then_some(e)
}

/// Refines `fit` on the record `u` -> `y` (sample time `dt`, s) for at most `max_iter` iterations; returns
/// the refined fit (its `reason` prefixed "time-domain: ...") or the input fit unchanged when no step lowers
/// the simulation error. With `fit_delay` the input delay is estimated too (kept within 0..=`MAX_DELAY` s).
pub fn refine_output_error(
    fit: &TfFit,
    u: &[f64],
    y: &[f64],
    dt: f64,
    sim: &SimOptions,
    max_iter: usize,
    fit_delay: bool,
) -> Result<TfFit> {
    check_finite("u", u)?;
    check_finite("y", y)?;
    if u.len() != y.len() {
        return invalid(format!(
            "u and y lengths differ ({} vs {})",
            u.len(),
            y.len()
        ));
    }
    let omega0 = {
        let logs: Vec<f64> = fit.poles.iter().map(|p| p.norm().max(1e-9).ln()).collect();
        if logs.is_empty() {
            1.0
        } else {
            (logs.iter().sum::<f64>() / logs.len() as f64).exp()
        }
    };
    let mut p = Params::from_fit(fit, omega0).ok_or_else(|| {
        QuadError::Numerical("time-domain refinement: cannot parametrise the fit".into())
    })?;
    // The delay rides along as the last parameter, in samples so its steps are of order one.
    let split = |v: &[f64]| -> (Vec<f64>, f64) {
        if fit_delay {
            (
                v[..v.len() - 1].to_vec(),
                (v[v.len() - 1] * dt).clamp(0.0, MAX_DELAY),
            )
        } else {
            (v.to_vec(), fit.delay)
        }
    };
    let mut delay = fit.delay;
    let mut r = residual(&p, omega0, u, y, dt, delay, sim).ok_or_else(|| {
        QuadError::Numerical("time-domain refinement: initial simulation failed".into())
    })?;
    let mut cost: f64 = r.iter().map(|v| v * v).sum();
    let start_cost = cost;
    let mut theta = p.to_vec();
    if fit_delay {
        theta.push(delay / dt);
    }
    let np = theta.len();
    let mut mu = 1e-3;
    let mut iterations = 0;
    let mut reason = format!("not converged: {max_iter} iterations reached");
    let mut converged = false;
    'outer: for it in 1..=max_iter {
        iterations = it;
        // Forward-difference Jacobian of the residual.
        let mut jac = DMatrix::<f64>::zeros(r.len(), np);
        for i in 0..np {
            let h = 1e-6 * theta[i].abs().max(1.0);
            let mut tp = theta.clone();
            tp[i] += h;
            let (tq, dq) = split(&tp);
            let mut q = p.clone();
            q.set_from(&tq);
            let ri = match residual(&q, omega0, u, y, dt, dq, sim) {
                Some(v) => v,
                None => {
                    reason = "Jacobian simulation failed".into();
                    break 'outer;
                }
            };
            for (k, (a, b)) in ri.iter().zip(&r).enumerate() {
                jac[(k, i)] = (a - b) / h;
            }
        }
        let rv = DVector::from_column_slice(&r);
        if fit_delay {
            // Projected LM: a delay at a bound whose descent direction points out of [0, MAX_DELAY] is held
            // there for this iteration; its clamped step would otherwise stall every step of the others.
            let k = np - 1;
            let (d, gk) = (theta[k] * dt, jac.column(k).dot(&rv));
            if (d <= 0.0 && gk > 0.0) || (d >= MAX_DELAY && gk < 0.0) {
                jac.column_mut(k).fill(0.0);
            }
        }
        let a = jac.tr_mul(&jac);
        let g = jac.tr_mul(&rv);
        loop {
            let mut lhs = a.clone();
            for i in 0..np {
                lhs[(i, i)] += mu * a[(i, i)].max(1e-12);
            }
            let h = match lhs.cholesky() {
                Some(c) => c.solve(&(-&g)),
                None => {
                    mu *= 10.0;
                    if mu > 1e12 {
                        reason = "no further decrease possible".into();
                        converged = true;
                        break 'outer;
                    }
                    continue;
                }
            };
            let cand: Vec<f64> = theta.iter().zip(h.iter()).map(|(t, d)| t + d).collect();
            let (tq, dq) = split(&cand);
            let mut q = p.clone();
            q.set_from(&tq);
            if let Some(rn) = residual(&q, omega0, u, y, dt, dq, sim) {
                {
                    let cn: f64 = rn.iter().map(|v| v * v).sum();
                    if cn < cost {
                        let dec = (cost - cn) / cost;
                        p = q;
                        delay = dq;
                        theta = p.to_vec();
                        if fit_delay {
                            theta.push(delay / dt);
                        }
                        r = rn;
                        cost = cn;
                        mu = (mu / 3.0).max(1e-9);
                        if dec < 1e-8 {
                            reason = "cost decrease below tolerance".into();
                            converged = true;
                            break 'outer;
                        }
                        break;
                    }
                }
            }
            mu *= 4.0;
            if mu > 1e12 {
                reason = "no further decrease possible (local minimum)".into();
                converged = true;
                break 'outer;
            }
        }
    }
    if cost >= start_cost {
        return Ok(fit.clone());
    }
    let (num, den, poles, zeros) = p.physical(omega0);
    Ok(TfFit {
        num,
        den,
        poles,
        zeros,
        delay,
        lm_iterations: fit.lm_iterations + iterations,
        converged: fit.converged && converged,
        reason: if fit.converged && converged {
            format!("time-domain: {reason}")
        } else if !fit.converged {
            fit.reason.clone()
        } else {
            format!("time-domain: {reason}")
        },
        ..fit.clone()
    })
}
