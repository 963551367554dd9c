//! Input-output delay by correlation analysis: prewhiten the reference with an AR model, filter the output
//! alike, and read the impulse response off the cross-correlation; the delay is where it first becomes
//! significant (99 % band), one sample being the ordinary lag of a sampled strictly proper system.

use super::fitting::roots_ascending;
use crate::error::{check_finite, invalid, Result};
use nalgebra::{DMatrix, DVector};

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
    check_finite("reference", u)?;
    check_finite("output", y)?;
    if u.len() != y.len() {
        return invalid(format!(
            "reference and output lengths differ ({} vs {})",
            u.len(),
            y.len()
        ));
    }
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
}
