//! Input-output delay.
//!
//! [`estimate_delay_frf`] (the estimate to use): the phase excess over minimum-phase models. A pure delay
//! adds phase lag without changing the gain, which no stable minimum-phase rational model can do (its phase
//! follows from its gain), so the delay is the one that lets the simplest adequate stable, minimum-phase
//! rational model explain the frequency response: every candidate structure is fitted on a grid of delays,
//! the structure is chosen by parsimony among those within a tie margin of the best cost, and its delay is
//! refined on a finer grid and by a parabola. Unlike the first significant lag of a correlation estimate, it
//! is not biased by the plant's relative degree (a slow start of the impulse response is not dead time).
//!
//! [`estimate_delay`]: the correlation analysis (prewhitened cross-correlation impulse response). Its first
//! significant lag is reported for reference; with band-limited excitation (chirps up to a few Hz) the
//! impulse response is smeared over ~1 / (2 f_max) and its onset overestimates the delay by the plant's
//! rise, so it is not used as the delay.

use super::fitting::{roots_ascending, FitData, FitOptions, TfFit};
use crate::error::{check_record, invalid, QuadError, Result};
use nalgebra::{Complex, DMatrix, DVector};
use rayon::prelude::*;

type C = Complex<f64>;

/// Result of [`estimate_delay`].
#[derive(Debug, Clone)]
pub struct DelayEstimate {
    /// Estimated dead time (s).
    pub delay: f64,
    /// First significant lag (samples of the decimated data).
    pub lag: usize,
    /// Sample time of the decimated data the impulse response is on (s).
    pub dt: f64,
    /// Impulse-response coefficients g_0..g_max_lag (decimated samples).
    pub impulse: Vec<f64>,
    /// 99 % significance level for |g_k|.
    pub threshold: f64,
}

fn block_mean(x: &[f64], m: usize) -> Vec<f64> {
    x.chunks_exact(m)
        .map(|c| c.iter().sum::<f64>() / m as f64)
        .collect()
}

/// Correlation-analysis delay estimate from reference `u` to output `y` (sample time `dt`, s); the data are
/// block-averaged by `decimate` first, the prewhitening AR model has order `ar_order`.
pub fn estimate_delay(
    u: &[f64],
    y: &[f64],
    dt: f64,
    decimate: usize,
    max_lag: usize,
    ar_order: usize,
) -> Result<DelayEstimate> {
    check_record(("reference", "output"), u, y)?;
    if !(dt.is_finite() && dt > 0.0) {
        return invalid(format!("dt must be positive and finite, got {dt}"));
    }
    let m = decimate.max(1);
    let um = u.iter().sum::<f64>() / u.len() as f64;
    let ym = y.iter().sum::<f64>() / y.len() as f64;
    let ud: Vec<f64> = block_mean(&u.iter().map(|v| v - um).collect::<Vec<_>>(), m);
    let yd: Vec<f64> = block_mean(&y.iter().map(|v| v - ym).collect::<Vec<_>>(), m);
    let n = ud.len();
    let p = ar_order;
    if n < 4 * (p + max_lag + 1) {
        return invalid(format!(
            "too little data for the delay estimate: {n} samples after decimation by {m} for AR order {p} and \
             {max_lag} lags"
        ));
    }
    if ud.iter().all(|v| v.abs() < 1e-300) {
        return invalid("reference is flat: no delay can be estimated");
    }
    // AR(p) prewhitening filter by least squares: u_t + a_1 u_{t-1} + ... + a_p u_{t-p} = e_t.
    let mut a = vec![0.0; p];
    if p > 0 {
        let rows = n - p;
        let mut h = DMatrix::<f64>::zeros(rows, p);
        let mut rhs = DVector::<f64>::zeros(rows);
        for t in p..n {
            for i in 0..p {
                h[(t - p, i)] = -ud[t - i - 1];
            }
            rhs[t - p] = ud[t];
        }
        if let Ok(x) = h.svd(true, true).solve(&rhs, 1e-10) {
            a = x.iter().cloned().collect();
            // Keep the whitening filter stable-invertible: fall back to none if its roots leave the unit circle.
            let mut poly: Vec<f64> = a.iter().rev().cloned().collect();
            poly.push(1.0);
            if roots_ascending(&poly).iter().any(|r| r.norm() >= 1.0) {
                a = vec![0.0; p];
            }
        }
    }
    let filt = |x: &[f64]| -> Vec<f64> {
        (p..n)
            .map(|t| x[t] + (0..p).map(|i| a[i] * x[t - i - 1]).sum::<f64>())
            .collect()
    };
    let e = filt(&ud);
    let yf = filt(&yd);
    let ne = e.len();
    let ee: f64 = e.iter().map(|v| v * v).sum();
    let yy: f64 = yf.iter().map(|v| v * v).sum();
    if ee <= 0.0 {
        return invalid("reference is flat after prewhitening");
    }
    let impulse: Vec<f64> = (0..=max_lag)
        .map(|k| (0..ne - k).map(|t| e[t] * yf[t + k]).sum::<f64>() / ee)
        .collect();
    let threshold = 2.58 * (yy / ee / ne as f64).sqrt();
    let lag = impulse
        .iter()
        .position(|g| g.abs() > threshold)
        .unwrap_or(0);
    let dtd = dt * m as f64;
    Ok(DelayEstimate {
        delay: lag.saturating_sub(1) as f64 * dtd,
        lag,
        dt: dtd,
        impulse,
        threshold,
    })
}

/// Result of [`estimate_delay_frf`].
#[derive(Debug, Clone)]
pub struct PhaseDelay {
    /// Estimated delay (s).
    pub delay: f64,
    /// The structure that explains the response with that delay.
    pub n_poles: usize,
    pub n_zeros: usize,
    /// Its weighted cost at the delay.
    pub cost: f64,
    /// The coarse delay grid (s) and the chosen structure's cost on it (NaN where its fit failed or had
    /// right-half-plane zeros).
    pub grid: Vec<f64>,
    pub profile: Vec<f64>,
}

/// The candidate structures of [`estimate_delay_frf`]: 1..=4 poles with no zero or one zero.
pub const DELAY_STRUCTURES: [(usize, usize); 7] =
    [(1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (4, 0), (4, 1)];

/// Fits of `structs` to the data with delay `tau`, in order of increasing size with neighbours as warm starts
/// (plus `warm[i]` for structure i when given); None where a fit fails or is not minimum phase.
fn min_phase_fits(
    omega: &[f64],
    response: &[C],
    weights: &[f64],
    tau: f64,
    structs: &[(usize, usize)],
    opts: &FitOptions,
    warm: Option<&[&TfFit]>,
) -> Vec<Option<TfFit>> {
    let mut data = match FitData::new(omega, response, weights, tau) {
        Ok(d) => d,
        Err(_) => return vec![None; structs.len()],
    };
    let mut fits: Vec<Option<TfFit>> = vec![None; structs.len()];
    let mut order: Vec<usize> = (0..structs.len()).collect();
    order.sort_by_key(|&i| (structs[i].0 + structs[i].1, structs[i].0));
    for &i in &order {
        let (np, nz) = structs[i];
        let mut starts: Vec<&TfFit> = structs
            .iter()
            .zip(&fits)
            .filter(|((p, z), _)| (*p + 1 == np && *z == nz) || (*p == np && *z + 1 == nz))
            .filter_map(|(_, f)| f.as_ref())
            .collect();
        if let Some(w) = warm {
            starts.push(w[i]);
        }
        fits[i] = data.fit(np, nz, opts, &starts).ok();
    }
    fits.into_iter()
        .map(|f| f.filter(|f| f.zeros.iter().all(|z| z.re < 0.0) && f.cost.is_finite()))
        .collect()
}

fn cost_of(f: &Option<TfFit>) -> f64 {
    f.as_ref().map(|f| f.cost).unwrap_or(f64::NAN)
}

/// Delay (s) of the frequency response `response` at `omega` (rad/s) with residual `weights`, as the phase
/// excess over stable minimum-phase models (see the module docs): every structure of `structs` (n_poles,
/// n_zeros) on delays 0..=`max_delay` every `step` s; each structure is refined around its best delay (step / 4
/// apart within one step, then a parabola), and the simplest one within (1 + `tie`) of the best refined cost
/// gives the delay.
pub fn estimate_delay_frf(
    omega: &[f64],
    response: &[C],
    weights: &[f64],
    max_delay: f64,
    step: f64,
    structs: &[(usize, usize)],
    tie: f64,
) -> Result<PhaseDelay> {
    if !(max_delay.is_finite() && max_delay >= 0.0) {
        return invalid(format!(
            "max_delay must be non-negative and finite, got {max_delay}"
        ));
    }
    if !(step.is_finite() && step > 0.0) {
        return invalid(format!("step must be positive and finite, got {step}"));
    }
    if !(tie.is_finite() && tie >= 0.0) {
        return invalid(format!("tie must be non-negative, got {tie}"));
    }
    if structs.is_empty() {
        return invalid("structures is empty");
    }
    // Validates the data once (lengths, finiteness, signs) and that the smallest structure fits in it.
    let points = FitData::new(omega, response, weights, 0.0)?.n_points();
    let need = structs.iter().map(|&(p, z)| p + z + 2).min().unwrap_or(0);
    if points < need {
        return invalid(format!(
            "too little data for the delay estimate: {points} weighted frequency points (need at least {need})"
        ));
    }
    let n_grid = (max_delay / step).ceil() as usize + 1;
    let grid: Vec<f64> = (0..n_grid)
        .map(|i| (i as f64 * step).min(max_delay))
        .collect();
    let opts = FitOptions::default();
    let coarse: Vec<Vec<Option<TfFit>>> = grid
        .par_iter()
        .map(|&tau| min_phase_fits(omega, response, weights, tau, structs, &opts, None))
        .collect();
    // Best cost of each structure over the grid, and where.
    let best: Vec<(f64, usize)> = (0..structs.len())
        .map(|j| {
            (0..n_grid)
                .map(|i| (cost_of(&coarse[i][j]), i))
                .filter(|c| c.0.is_finite())
                .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
        })
        .collect();
    let overall = best.iter().map(|b| b.0).fold(f64::INFINITY, f64::min);
    if !overall.is_finite() {
        return Err(QuadError::Numerical(
            "delay: no stable minimum-phase fit at any delay".into(),
        ));
    }
    // A sharp cost minimum (the right structure) between grid points can be a hundred times lower than its
    // grid values: refine every structure, each warm-started from its grid fit (no pole relocation needed).
    let fine_opts = FitOptions {
        vf_iterations: 0,
        ..opts.clone()
    };
    let candidates: Vec<usize> = (0..structs.len())
        .filter(|&j| best[j].0.is_finite())
        .collect();
    let refined: Vec<(usize, f64, f64)> = candidates
        .par_iter()
        .map(|&j| {
            let (c_best, i_best) = best[j];
            let Some(start) = coarse[i_best][j].as_ref() else {
                return (j, f64::NAN, f64::NAN);
            };
            let one = [structs[j]];
            let cost_at = |tau: f64| {
                cost_of(
                    &min_phase_fits(
                        omega,
                        response,
                        weights,
                        tau,
                        &one,
                        &fine_opts,
                        Some(&[start]),
                    )[0],
                )
            };
            let centre = grid[i_best];
            let fine = step / 4.0;
            let mut pts: Vec<(f64, f64)> = (-4i32..=4)
                .map(|k| centre + k as f64 * fine)
                .filter(|&t| (0.0..=max_delay).contains(&t))
                .map(|t| (t, if t == centre { c_best } else { cost_at(t) }))
                .filter(|p| p.1.is_finite())
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let ib = (0..pts.len())
                .min_by(|&a, &b| pts[a].1.total_cmp(&pts[b].1))
                .unwrap_or(0);
            let (mut tau, mut cost) = pts[ib];
            if ib > 0 && ib + 1 < pts.len() {
                let ((t0, c0), (t1, c1), (t2, c2)) = (pts[ib - 1], pts[ib], pts[ib + 1]);
                // Vertex of the parabola through the three points (it opens upwards at a minimum).
                let num = (t1 - t0).powi(2) * (c1 - c2) - (t1 - t2).powi(2) * (c1 - c0);
                let den = (t1 - t0) * (c1 - c2) - (t1 - t2) * (c1 - c0);
                if den != 0.0 {
                    let tv = (t1 - 0.5 * num / den).clamp(t0, t2);
                    let cv = cost_at(tv);
                    if cv.is_finite() && cv < cost {
                        tau = tv;
                        cost = cv;
                    }
                }
            }
            (j, tau, cost)
        })
        .collect();
    let top = refined.iter().map(|r| r.2).fold(f64::INFINITY, f64::min);
    // Costs below 1e-6 of the data's weighted energy (0.1 % RMS relative error) are all practically exact:
    // far below the noise of measured data, and what tells noise-free data apart from rounding.
    let floor = 1e-6
        * response
            .iter()
            .zip(weights)
            .map(|(h, w)| (w * h.norm()).powi(2))
            .sum::<f64>();
    let &(chosen, delay, cost) = refined
        .iter()
        .filter(|r| r.2.is_finite() && r.2 <= (1.0 + tie) * top + floor)
        .min_by_key(|r| (structs[r.0].0 + structs[r.0].1, structs[r.0].0))
        .ok_or_else(|| QuadError::Numerical("delay: refinement failed".into()))?;
    Ok(PhaseDelay {
        delay,
        n_poles: structs[chosen].0,
        n_zeros: structs[chosen].1,
        cost,
        profile: coarse.iter().map(|c| cost_of(&c[chosen])).collect(),
        grid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_a_pure_delay_of_white_noise() {
        let mut s = 7u64;
        let u: Vec<f64> = (0..4000)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let mut y = vec![0.0; u.len()];
        for k in 7..u.len() {
            y[k] = 0.8 * u[k - 6] + 0.3 * u[k - 7];
        }
        let d = estimate_delay(&u, &y, 0.01, 1, 20, 4).unwrap();
        assert_eq!(d.lag, 6);
        assert!((d.delay - 0.05).abs() < 1e-12);
    }

    #[test]
    fn phase_excess_finds_the_delay_of_a_second_order_plant_and_none_without() {
        // 380 / (s^2 + 18 s + 400) over 0.2..30 rad/s, exact response, with and without 20 ms of delay.
        let w: Vec<f64> = (0..150)
            .map(|i| 0.2 * 150f64.powf(i as f64 / 149.0))
            .collect();
        for tau in [0.0, 0.02] {
            let h: Vec<C> = w
                .iter()
                .map(|&w| {
                    let s = C::new(0.0, w);
                    C::new(380.0, 0.0) / (s * s + s * 18.0 + 400.0) * C::from_polar(1.0, -w * tau)
                })
                .collect();
            let wt: Vec<f64> = h.iter().map(|v| 1.0 / v.norm()).collect();
            let d =
                estimate_delay_frf(&w, &h, &wt, 0.1, 0.5 / 30.0, &DELAY_STRUCTURES, 0.1).unwrap();
            assert!((d.delay - tau).abs() < 5e-4, "tau {tau}: got {}", d.delay);
            assert_eq!((d.n_poles, d.n_zeros), (2, 0));
            assert_eq!(d.grid.len(), d.profile.len());
        }
        let h = vec![C::new(1.0, 0.0); 3];
        assert!(
            estimate_delay_frf(&w[..3], &h, &[1.0; 3], -1.0, 0.01, &DELAY_STRUCTURES, 0.1).is_err()
        );
    }
}
