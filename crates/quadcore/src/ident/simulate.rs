//! Time-domain simulation of a continuous transfer function on a sampled input, by exact discretisation
//! (zero- or first-order hold, matrix exponential), and the NRMSE fit percent of MATLAB's `compare`.

// Index loops mirror the matrix formulas (and unroll for the fixed sizes).
#![allow(clippy::needless_range_loop)]

use crate::error::{check_delay, check_finite, check_record, invalid, QuadError, Result};
use crate::lti::{StateSpace, TimeBase};
use nalgebra::{DMatrix, DVector};
use std::borrow::Cow;

/// Inter-sample behaviour of the input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// Piecewise constant (MATLAB's default `InterSample = 'zoh'`).
    Zoh,
    /// Piecewise linear: exact for a smooth reference sampled fast (chirps, interpolated setpoints).
    Foh,
}

/// Options of [`fit_percent`].
#[derive(Debug, Clone, Copy)]
pub struct SimOptions {
    pub hold: Hold,
    /// Estimate the initial state by least squares (as `compare` does by default) instead of starting at rest.
    pub estimate_initial: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            hold: Hold::Foh,
            estimate_initial: true,
        }
    }
}

/// Exact discretisation (hold `hold`, step `dt`) of x' = A x + B u (A m x m row-major, B m):
/// x+ = phi x + ga u_k + gb u_{k+1} (gb = 0 for the zero-order hold), from one matrix exponential of the
/// system augmented with the hold's input ramp. An error when |A dt| is too large (a model too fast for `dt`)
/// or the exponential overflows.
pub(crate) fn discretize_matrices(
    a: &[f64],
    bvec: &[f64],
    dt: f64,
    hold: Hold,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let m = bvec.len();
    let mut big = DMatrix::<f64>::zeros(m + 2, m + 2);
    for i in 0..m {
        for j in 0..m {
            big[(i, j)] = a[i * m + j] * dt;
        }
        big[(i, m)] = bvec[i] * dt;
    }
    big[(m, m + 1)] = 1.0;
    if !big.iter().all(|v| v.is_finite()) || big.amax() > 1e6 {
        return Err(crate::error::QuadError::Numerical(format!(
            "model too fast or non-finite for dt = {dt} s (|A dt| = {:.3e})",
            big.amax()
        )));
    }
    // the core's own expm returns an error where nalgebra's `exp` would panic on a singular Pade denominator
    let e = crate::linalg::expm(&big)?;
    if e.iter().any(|v| !v.is_finite()) {
        return Err(crate::error::QuadError::Numerical(
            "matrix exponential overflowed (model too fast for dt?)".into(),
        ));
    }
    let mut phi = vec![0.0; m * m];
    for i in 0..m {
        for j in 0..m {
            phi[i * m + j] = e[(i, j)];
        }
    }
    let g1: Vec<f64> = (0..m).map(|i| e[(i, m)]).collect();
    let g2: Vec<f64> = (0..m).map(|i| e[(i, m + 1)]).collect();
    Ok(match hold {
        Hold::Zoh => (phi, g1, vec![0.0; m]),
        Hold::Foh => (phi, g1.iter().zip(&g2).map(|(x, y)| x - y).collect(), g2),
    })
}

/// A continuous SISO model sampled with a hold, as the one discrete state space of the core.
///
/// The exact discretisation is x+ = phi x + ga u_k + gb u_{k+1} (gb = 0 for the zero-order hold),
/// y = c x + d u_k. In the shifted state x~ = x - gb u_k it is the standard form (MATLAB's `c2d(.., 'foh')`):
/// x~+ = phi x~ + (ga + phi gb) u_k, y = c x~ + (d + c gb) u_k, so `ss` holds A = phi, B = ga + phi gb,
/// C = c, D = d + c gb with `TimeBase::Discrete(dt)`, one input term per step. Only the initial state remembers
/// the shift: the physical state x_0 before input u_0 is x~_0 = x_0 - gb u_0 (rest, x_0 = 0, is -gb u_0), and
/// the free response C A^k x~ is the same in both coordinates, so an initial state estimated from the free
/// response is the physical x_0 whichever coordinates the simulation ran in.
#[derive(Debug, Clone)]
pub struct Sampled {
    pub ss: StateSpace,
    /// The hold's state offset gb (zeros for the zero-order hold): x~ = x - gb u_k.
    pub gb: Vec<f64>,
}

impl Sampled {
    /// Number of states.
    pub fn order(&self) -> usize {
        self.ss.order()
    }

    /// The state x~_0 = x_0 - gb u_0 of [`Sampled::ss`] for the physical state `x0` before input `u0`.
    pub fn state(&self, x0: &[f64], u0: f64) -> Vec<f64> {
        x0.iter().zip(&self.gb).map(|(x, g)| x - g * u0).collect()
    }
}

/// Discretises num/den (descending powers of s, proper) with sample time `dt` (s).
pub fn discretize(num: &[f64], den: &[f64], dt: f64, hold: Hold) -> Result<Sampled> {
    check_finite("num", num)?;
    check_finite("den", den)?;
    let time = TimeBase::new(Some(dt))?;
    let first = den.iter().position(|v| *v != 0.0);
    let den = match first {
        Some(i) => &den[i..],
        None => return invalid("den is identically zero"),
    };
    let nfirst = num
        .iter()
        .position(|v| *v != 0.0)
        .unwrap_or(num.len().saturating_sub(1));
    let num = if num.is_empty() {
        &[0.0][..]
    } else {
        &num[nfirst..]
    };
    let n = den.len() - 1;
    if num.len() > den.len() {
        return invalid(format!(
            "transfer function is improper (numerator degree {} > denominator degree {n})",
            num.len() - 1
        ));
    }
    let lead = den[0];
    // Ascending monic denominator a_0..a_{n-1} and padded numerator b_0..b_n.
    let a: Vec<f64> = (0..n).map(|i| den[n - i] / lead).collect();
    let mut b = vec![0.0; n + 1];
    for (j, v) in num.iter().rev().enumerate() {
        b[j] = v / lead;
    }
    let d = b[n];
    if n == 0 {
        return Ok(Sampled {
            ss: StateSpace::gain(d, time)?,
            gb: vec![],
        });
    }
    // Time scaling by the largest root bound keeps the companion matrix balanced.
    let omega = (0..n)
        .map(|i| a[i].abs().powf(1.0 / (n - i) as f64))
        .fold(0.0f64, f64::max)
        .max(1e-6);
    let asc: Vec<f64> = (0..n).map(|i| a[i] / omega.powi((n - i) as i32)).collect();
    let c: Vec<f64> = (0..n)
        .map(|i| (b[i] - d * a[i]) * omega.powi(i as i32 - n as i32))
        .collect();
    // The companion form in the scaled time omega t: x' = omega (C(asc) x + e_n u).
    let mut ac = vec![0.0; n * n];
    for i in 0..n - 1 {
        ac[i * n + i + 1] = omega;
    }
    for j in 0..n {
        ac[(n - 1) * n + j] = -asc[j] * omega;
    }
    let mut bv = vec![0.0; n];
    bv[n - 1] = omega;
    let (phi, ga, gb) = discretize_matrices(&ac, &bv, dt, hold)?;
    // B = ga + phi gb and D = d + c gb, each summed in index order
    let b_std: Vec<f64> = (0..n)
        .map(|i| {
            let mut bi = ga[i];
            for j in 0..n {
                bi += phi[i * n + j] * gb[j];
            }
            bi
        })
        .collect();
    let mut d_std = d;
    for i in 0..n {
        d_std += c[i] * gb[i];
    }
    let ss = StateSpace::siso("model", &phi, &b_std, &c, d_std, time).map_err(|e| {
        QuadError::Numerical(format!(
            "discretisation is not finite (model too fast for dt?): {e}"
        ))
    })?;
    Ok(Sampled { ss, gb })
}

/// The state space of a [`Sampled`] model of order N on stack arrays: z+ = phi z + g u, y = c z + dz u, in
/// the shifted state z = x - gb u.
#[derive(Clone, Copy)]
struct Fixed<const N: usize> {
    phi: [[f64; N]; N],
    g: [f64; N],
    gb: [f64; N],
    c: [f64; N],
    dz: f64,
}

impl<const N: usize> Fixed<N> {
    fn new(m: &Sampled) -> Self {
        let (a, b, cm) = (m.ss.a(), m.ss.b(), m.ss.c());
        let mut phi = [[0.0; N]; N];
        let (mut g, mut gb, mut c) = ([0.0; N], [0.0; N], [0.0; N]);
        for i in 0..N {
            for j in 0..N {
                phi[i][j] = a[(i, j)];
            }
            g[i] = b[(i, 0)];
            gb[i] = m.gb[i];
            c[i] = cm[(0, i)];
        }
        let dz = m.ss.feedthrough();
        Fixed { phi, g, gb, c, dz }
    }

    /// The state at rest (x = 0) before input `u0`.
    fn rest(&self, u0: f64) -> [f64; N] {
        let mut z = [0.0; N];
        for i in 0..N {
            z[i] = -self.gb[i] * u0;
        }
        z
    }

    #[inline(always)]
    fn output(&self, z: &[f64; N], u: f64) -> f64 {
        let mut y = self.dz * u;
        for i in 0..N {
            y += self.c[i] * z[i];
        }
        y
    }

    /// One step; the row sums are reduced pairwise, which shortens the dependency chain from one sample to
    /// the next (the simulation is latency-bound, not throughput-bound).
    #[inline(always)]
    fn step(&self, z: &[f64; N], u: f64) -> [f64; N] {
        let mut zn = [0.0; N];
        for i in 0..N {
            let mut s0 = self.g[i] * u;
            let mut s1 = 0.0;
            let mut j = 0;
            while j + 1 < N {
                s0 += self.phi[i][j] * z[j];
                s1 += self.phi[i][j + 1] * z[j + 1];
                j += 2;
            }
            if j < N {
                s1 += self.phi[i][j] * z[j];
            }
            zn[i] = s0 + s1;
        }
        zn
    }
}

fn run_fixed<const N: usize>(m: &Sampled, u: &[f64], out: &mut [f64]) {
    let f = Fixed::<N>::new(m);
    let mut z = f.rest(u.first().copied().unwrap_or(0.0));
    for (o, &uk) in out.iter_mut().zip(u) {
        *o = f.output(&z, uk);
        z = f.step(&z, uk);
    }
}

/// Squared simulation error of a model of order N from rest, and the normal equations of the initial state
/// (rows o_k = c phi^k of the free response, accumulated until they decay below 1e-10 of o_0) in the same
/// pass: (sum e^2, O^T O row-major, O^T e). With `whole` false the pass ends where the free response has
/// decayed (the normal equations are complete there; the sum of squares is then the prefix's).
fn sse_fixed<const N: usize>(
    m: &Sampled,
    u: &[f64],
    y: &[f64],
    initial: bool,
    whole: bool,
) -> (f64, Vec<f64>, Vec<f64>) {
    let f = Fixed::<N>::new(m);
    let mut z = f.rest(u.first().copied().unwrap_or(0.0));
    let mut ee = 0.0;
    let mut ata = [[0.0; N]; N];
    let mut atb = [0.0; N];
    let len = u.len();
    let mut k = 0;
    if initial {
        let mut o = f.c;
        let o0: f64 = o.iter().map(|v| v * v).sum::<f64>().max(1e-300);
        while k < len {
            let e = y[k] - f.output(&z, u[k]);
            ee += e * e;
            free_row(&mut o, &f.phi, e, &mut ata, &mut atb);
            z = f.step(&z, u[k]);
            k += 1;
            if k % 16 == 0 && o.iter().map(|v| v * v).sum::<f64>() < 1e-20 * o0 {
                break;
            }
        }
    }
    while whole && k < len {
        let e = y[k] - f.output(&z, u[k]);
        ee += e * e;
        z = f.step(&z, u[k]);
        k += 1;
    }
    let mut full = vec![0.0; N * N];
    for i in 0..N {
        for j in i..N {
            full[i * N + j] = ata[i][j];
            full[j * N + i] = ata[i][j];
        }
    }
    (ee, full, atb.to_vec())
}

/// Models of order N simulated side by side, L at a time (lane l = one model, stack arrays laid out so each
/// update is a vector operation over the lanes): independent recurrences hide each other's latency.
struct Lanes<const N: usize, const L: usize> {
    phi: [[[f64; L]; N]; N],
    g: [[f64; L]; N],
    c: [[f64; L]; N],
    dz: [f64; L],
    z: [[f64; L]; N],
}

impl<const N: usize, const L: usize> Lanes<N, L> {
    /// The models (at most L; missing lanes are zero models) at rest before input `u0`.
    fn new(ms: &[&Sampled], u0: f64) -> Self {
        let mut l = Lanes {
            phi: [[[0.0; L]; N]; N],
            g: [[0.0; L]; N],
            c: [[0.0; L]; N],
            dz: [0.0; L],
            z: [[0.0; L]; N],
        };
        for (k, m) in ms.iter().enumerate().take(L) {
            let f = Fixed::<N>::new(m);
            let z0 = f.rest(u0);
            for i in 0..N {
                for j in 0..N {
                    l.phi[i][j][k] = f.phi[i][j];
                }
                l.g[i][k] = f.g[i];
                l.c[i][k] = f.c[i];
                l.z[i][k] = z0[i];
            }
            l.dz[k] = f.dz;
        }
        l
    }

    #[inline(always)]
    fn error(&self, u: f64, y: f64) -> [f64; L] {
        let mut e = [0.0; L];
        for l in 0..L {
            e[l] = y - self.dz[l] * u;
        }
        for i in 0..N {
            for l in 0..L {
                e[l] -= self.c[i][l] * self.z[i][l];
            }
        }
        e
    }

    #[inline(always)]
    fn step(&mut self, u: f64) {
        let mut zn = [[0.0; L]; N];
        for i in 0..N {
            for l in 0..L {
                zn[i][l] = self.g[i][l] * u;
            }
            for j in 0..N {
                for l in 0..L {
                    zn[i][l] += self.phi[i][j][l] * self.z[j][l];
                }
            }
        }
        self.z = zn;
    }
}

/// [`sse_fixed`] for up to L models of order N at once: per model (sum e^2, O^T O, O^T e).
#[inline(always)]
fn sse_lanes<const N: usize, const L: usize>(
    ms: &[&Sampled],
    u: &[f64],
    y: &[f64],
    initial: bool,
) -> Vec<(f64, Vec<f64>, Vec<f64>)> {
    let mut lanes = Lanes::<N, L>::new(ms, u.first().copied().unwrap_or(0.0));
    let mut ee = [0.0; L];
    let mut ata = [[[0.0; L]; N]; N];
    let mut atb = [[0.0; L]; N];
    let len = u.len();
    let mut k = 0;
    if initial {
        let mut o = lanes.c;
        let mut o0 = [0.0; L];
        for i in 0..N {
            for l in 0..L {
                o0[l] += o[i][l] * o[i][l];
            }
        }
        while k < len {
            let e = lanes.error(u[k], y[k]);
            for l in 0..L {
                ee[l] += e[l] * e[l];
            }
            for i in 0..N {
                for l in 0..L {
                    atb[i][l] += o[i][l] * e[l];
                }
                for j in i..N {
                    for l in 0..L {
                        ata[i][j][l] += o[i][l] * o[j][l];
                    }
                }
            }
            let mut on = [[0.0; L]; N];
            for i in 0..N {
                for j in 0..N {
                    for l in 0..L {
                        on[j][l] += o[i][l] * lanes.phi[i][j][l];
                    }
                }
            }
            o = on;
            lanes.step(u[k]);
            k += 1;
            if k % 16 == 0 {
                // A decayed lane's rows are set to exact zeros: left to shrink they would turn subnormal
                // (and slow every operation) while the slowest lane is still decaying.
                let mut all = true;
                for l in 0..L {
                    if (0..N).map(|i| o[i][l] * o[i][l]).sum::<f64>() < 1e-20 * o0[l].max(1e-300) {
                        for row in o.iter_mut() {
                            row[l] = 0.0;
                        }
                    } else {
                        all = false;
                    }
                }
                if all {
                    break;
                }
            }
        }
    }
    while k < len {
        let e = lanes.error(u[k], y[k]);
        for l in 0..L {
            ee[l] += e[l] * e[l];
        }
        lanes.step(u[k]);
        k += 1;
    }
    (0..ms.len().min(L))
        .map(|l| {
            let mut full = vec![0.0; N * N];
            for i in 0..N {
                for j in i..N {
                    full[i * N + j] = ata[i][j][l];
                    full[j * N + i] = ata[i][j][l];
                }
            }
            (ee[l], full, (0..N).map(|i| atb[i][l]).collect())
        })
        .collect()
}

/// Lane count of the side-by-side simulation.
const LANES: usize = 4;

/// The kernel below, compiled for AVX2 where the CPU has it (four lanes fill one vector register).
fn sse_group(n: usize, ms: &[&Sampled], u: &[f64], y: &[f64], initial: bool) -> Vec<f64> {
    crate::linalg::vectorised(
        #[inline(always)]
        || sse_group_kernel(n, ms, u, y, initial),
    )
}

#[inline(always)]
fn sse_group_kernel(n: usize, ms: &[&Sampled], u: &[f64], y: &[f64], initial: bool) -> Vec<f64> {
    let raw = match n {
        1 => sse_lanes::<1, LANES>(ms, u, y, initial),
        2 => sse_lanes::<2, LANES>(ms, u, y, initial),
        3 => sse_lanes::<3, LANES>(ms, u, y, initial),
        4 => sse_lanes::<4, LANES>(ms, u, y, initial),
        5 => sse_lanes::<5, LANES>(ms, u, y, initial),
        6 => sse_lanes::<6, LANES>(ms, u, y, initial),
        _ => unreachable!("orders 1..=6 only"),
    };
    raw.into_iter()
        .map(|r| sse_with_initial(n, r, initial))
        .collect()
}

/// Fit percents (see [`fit_percent`]) of several models `(num, den, delay)` on one record `u` -> `y`: the
/// record's statistics are computed once and models of equal order and delay (orders 1..=6) are simulated
/// four at a time, side by side.
pub fn fit_percents(
    models: &[(&[f64], &[f64], f64)],
    u: &[f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
) -> Vec<Result<f64>> {
    let fail = |e: crate::error::QuadError| vec![Err(e); models.len()];
    if let Err(e) = check_record(("u", "y"), u, y) {
        return fail(e);
    }
    if u.len() < 2 {
        return fail(crate::error::QuadError::InvalidInput(
            "need at least 2 samples".into(),
        ));
    }
    let den_norm = match output_variation(y) {
        Ok(v) => v,
        Err(e) => return fail(e),
    };
    let mut out: Vec<Option<Result<f64>>> = vec![None; models.len()];
    let mut discrete: Vec<Option<Sampled>> = Vec::with_capacity(models.len());
    for (k, (num, den, delay)) in models.iter().enumerate() {
        let m = check_delay(*delay).and_then(|_| discretize(num, den, dt, opts.hold));
        match m {
            Ok(m) if (1..=6).contains(&m.order()) => discrete.push(Some(m)),
            Ok(_) => {
                // Orders outside the lane kernels take the one-model path.
                out[k] = Some(fit_percent(num, den, *delay, u, y, dt, opts));
                discrete.push(None);
            }
            Err(e) => {
                out[k] = Some(Err(e));
                discrete.push(None);
            }
        }
    }
    let score = |err2: f64| percent_of(err2, den_norm);
    let mut todo: Vec<usize> = (0..models.len())
        .filter(|&k| discrete[k].is_some())
        .collect();
    while let Some(&first) = todo.first() {
        let key = |k: usize| {
            (
                discrete[k].as_ref().map(|m| m.order()),
                models[k].2.to_bits(),
            )
        };
        let group: Vec<usize> = todo
            .iter()
            .copied()
            .filter(|&k| key(k) == key(first))
            .take(LANES)
            .collect();
        todo.retain(|k| !group.contains(k));
        let ms: Vec<&Sampled> = group.iter().filter_map(|&k| discrete[k].as_ref()).collect();
        let n = ms[0].order();
        let ud = delayed_cow(u, dt, models[first].2);
        let initial = opts.estimate_initial;
        for (&k, e2) in group.iter().zip(sse_group(n, &ms, &ud, y, initial)) {
            out[k] = Some(score(e2));
        }
    }
    out.into_iter()
        .map(|r| r.unwrap_or_else(|| invalid("model was not simulated")))
        .collect()
}

/// The output's variation about its mean, sum (y - mean(y))^2: what a fit percent scores the error against
/// (an error when it is zero).
pub fn output_variation(y: &[f64]) -> Result<f64> {
    let ym = y.iter().sum::<f64>() / y.len() as f64;
    let den_norm: f64 = y.iter().map(|v| (v - ym).powi(2)).sum();
    if den_norm > 0.0 {
        Ok(den_norm)
    } else {
        invalid("y is constant: the fit percent is undefined")
    }
}

/// The fit percent 100 (1 - sqrt(err2 / den_norm)) of an error with sum of squares `err2` on an output of
/// variation `den_norm` ([`output_variation`]).
pub fn percent_of(err2: f64, den_norm: f64) -> Result<f64> {
    if !err2.is_finite() {
        return diverged();
    }
    Ok(100.0 * (1.0 - err2.max(0.0).sqrt() / den_norm.sqrt()))
}

/// The error of a simulation whose output is not finite.
fn diverged<T>() -> Result<T> {
    Err(QuadError::Numerical(
        "simulation diverged (non-finite output)".into(),
    ))
}

/// Least-squares solution of the initial-state normal equations (pseudo-inverse; None when it breaks down).
fn solve_initial(n: usize, ata: &[f64], atb: &[f64]) -> Option<Vec<f64>> {
    if !(ata.iter().all(|v| v.is_finite()) && atb.iter().all(|v| v.is_finite())) {
        return None;
    }
    // Jacobi scaling first: with widely spread poles the state coordinates differ in scale by many orders and
    // the truncation below would drop the slow modes' directions instead of the unobservable ones.
    let sc: Vec<f64> = (0..n)
        .map(|i| match ata[i * n + i] {
            d if d > 0.0 => 1.0 / d.sqrt(),
            _ => 1.0,
        })
        .collect();
    let a = DMatrix::from_fn(n, n, |i, j| ata[i * n + j] * sc[i] * sc[j]);
    let b = DVector::from_fn(n, |i, _| atb[i] * sc[i]);
    let tol = 1e-12 * a.amax().max(1e-300);
    let x = a.svd(true, true).solve(&b, tol).ok()?;
    let x: Vec<f64> = (0..n).map(|i| x[i] * sc[i]).collect();
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Any order from rest, on the heap (the orders past the fixed-size kernels).
fn run_dyn(m: &Sampled, u: &[f64], out: &mut [f64]) {
    let n = m.order();
    let (a, b, c, d) = (
        m.ss.a_row_major(),
        m.ss.b_column(),
        m.ss.c_row(),
        m.ss.feedthrough(),
    );
    let mut x = m.state(&vec![0.0; n], u.first().copied().unwrap_or(0.0));
    let mut xn = vec![0.0; n];
    for (o, &uk) in out.iter_mut().zip(u) {
        *o = d * uk + c.iter().zip(&x).map(|(p, q)| p * q).sum::<f64>();
        for i in 0..n {
            let row = &a[i * n..(i + 1) * n];
            xn[i] = b[i] * uk + row.iter().zip(&x).map(|(p, q)| p * q).sum::<f64>();
        }
        std::mem::swap(&mut x, &mut xn);
    }
}

impl Sampled {
    /// Response to `u` from rest (physical state x_0 = 0).
    pub fn run(&self, u: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; u.len()];
        match self.order() {
            0 => {
                let d = self.ss.feedthrough();
                out.iter_mut().zip(u).for_each(|(o, v)| *o = d * v)
            }
            1 => run_fixed::<1>(self, u, &mut out),
            2 => run_fixed::<2>(self, u, &mut out),
            3 => run_fixed::<3>(self, u, &mut out),
            4 => run_fixed::<4>(self, u, &mut out),
            5 => run_fixed::<5>(self, u, &mut out),
            6 => run_fixed::<6>(self, u, &mut out),
            _ => run_dyn(self, u, &mut out),
        }
        out
    }
}

/// One free-response row into the normal equations of the initial state: O^T O (upper triangle) and O^T e
/// take o_k and the error e_k, then o_k becomes o_{k+1} = o_k phi.
#[inline(always)]
fn free_row<const N: usize>(
    o: &mut [f64; N],
    phi: &[[f64; N]; N],
    e: f64,
    ata: &mut [[f64; N]; N],
    atb: &mut [f64; N],
) {
    for i in 0..N {
        atb[i] += o[i] * e;
        for j in i..N {
            ata[i][j] += o[i] * o[j];
        }
    }
    let mut on = [0.0; N];
    for j in 0..N {
        for i in 0..N {
            on[j] += o[i] * phi[i][j];
        }
    }
    *o = on;
}

/// O^T O and O^T e for the free-response rows o_k = C phi^k (until they decay below 1e-10 of o_0).
fn free_normal<const N: usize>(m: &Sampled, e: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let f = Fixed::<N>::new(m);
    let (phi, mut o) = (f.phi, f.c);
    let o0: f64 = o.iter().map(|v| v * v).sum::<f64>().max(1e-300);
    let mut ata = [[0.0; N]; N];
    let mut atb = [0.0; N];
    for (k, ek) in e.iter().enumerate() {
        free_row(&mut o, &phi, *ek, &mut ata, &mut atb);
        if k % 16 == 0 && o.iter().map(|v| v * v).sum::<f64>() < 1e-20 * o0 {
            break;
        }
    }
    let mut full = vec![0.0; N * N];
    for i in 0..N {
        for j in i..N {
            full[i * N + j] = ata[i][j];
            full[j * N + i] = ata[i][j];
        }
    }
    (full, atb.to_vec())
}

fn free_normal_dyn(m: &Sampled, e: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let n = m.order();
    let a = m.ss.a_row_major();
    let mut ata = vec![0.0; n * n];
    let mut atb = vec![0.0; n];
    let mut o = m.ss.c_row();
    let o0: f64 = o.iter().map(|v| v * v).sum::<f64>().max(1e-300);
    let mut on = vec![0.0; n];
    for ek in e {
        for i in 0..n {
            atb[i] += o[i] * ek;
            for j in 0..n {
                ata[i * n + j] += o[i] * o[j];
            }
        }
        for j in 0..n {
            on[j] = (0..n).map(|i| o[i] * a[i * n + j]).sum();
        }
        std::mem::swap(&mut o, &mut on);
        if o.iter().map(|v| v * v).sum::<f64>() < 1e-20 * o0 {
            break;
        }
    }
    (ata, atb)
}

/// Least-squares initial state explaining the error `e` by the free response (None when it breaks down).
pub(crate) fn initial_state(m: &Sampled, e: &[f64]) -> Option<Vec<f64>> {
    let n = m.order();
    let (ata_v, atb_v) = match n {
        1 => free_normal::<1>(m, e),
        2 => free_normal::<2>(m, e),
        3 => free_normal::<3>(m, e),
        4 => free_normal::<4>(m, e),
        5 => free_normal::<5>(m, e),
        6 => free_normal::<6>(m, e),
        _ => free_normal_dyn(m, e),
    };
    solve_initial(n, &ata_v, &atb_v)
}

impl Sampled {
    /// Free response C A^k x0 from state `x0` over `len` samples (zero once it has decayed below 1e-12 of its
    /// start); the same for a physical and a shifted state (see [`Sampled`]).
    pub fn free(&self, x0: &[f64], len: usize) -> Vec<f64> {
        let n = self.order();
        let (a, c) = (self.ss.a_row_major(), self.ss.c_row());
        let mut out = vec![0.0; len];
        let mut x = x0.to_vec();
        let mut xn = vec![0.0; n];
        let x00: f64 = x.iter().map(|v| v * v).sum::<f64>().max(1e-300);
        for (k, o) in out.iter_mut().enumerate() {
            *o = c.iter().zip(&x).map(|(p, q)| p * q).sum();
            for i in 0..n {
                xn[i] = a[i * n..(i + 1) * n]
                    .iter()
                    .zip(&x)
                    .map(|(p, q)| p * q)
                    .sum();
            }
            std::mem::swap(&mut x, &mut xn);
            if k % 16 == 0 && x.iter().map(|v| v * v).sum::<f64>() < 1e-24 * x00 {
                break;
            }
        }
        out
    }
}

/// `u` delayed by `delay` seconds (linear interpolation; held at `u[0]` before the record starts).
pub fn delayed(u: &[f64], dt: f64, delay: f64) -> Vec<f64> {
    delayed_cow(u, dt, delay).into_owned()
}

/// d [`delayed`]`(u, dt, delay)[k]` / d(delay in samples): the interpolation is linear in the fractional
/// part, so the derivative is the difference of the two samples it blends (the right derivative at a whole
/// number of samples). The exact sensitivity of what the fits simulate; the derivative of a continuous delay,
/// -dt du/dt, is half a sample off from it, which at a few samples per excited period is enough to stop a
/// fit short of its optimum.
pub fn delayed_derivative(u: &[f64], dt: f64, delay: f64) -> Vec<f64> {
    let v = DelayedView::new(u, dt, delay);
    (0..u.len()).map(|k| v.derivative_at(k)).collect()
}

/// [`delayed`], borrowing `u` when there is no delay.
fn delayed_cow(u: &[f64], dt: f64, delay: f64) -> Cow<'_, [f64]> {
    if delay <= 0.0 {
        return Cow::Borrowed(u);
    }
    let v = DelayedView::new(u, dt, delay);
    (0..u.len()).map(|k| v.at(k)).collect::<Vec<f64>>().into()
}

/// [`delayed`] and [`delayed_derivative`] one sample at a time, for the passes that read the delayed input
/// once per sample (no copy of the record per delay).
#[derive(Debug, Clone, Copy)]
pub struct DelayedView<'a> {
    u: &'a [f64],
    whole: usize,
    frac: f64,
    shifted: bool,
}

impl<'a> DelayedView<'a> {
    pub fn new(u: &'a [f64], dt: f64, delay: f64) -> Self {
        let shift = delay.max(0.0) / dt;
        let whole = shift.floor() as usize;
        DelayedView {
            u,
            whole,
            frac: shift - whole as f64,
            shifted: delay > 0.0,
        }
    }

    pub fn n_samples(&self) -> usize {
        self.u.len()
    }

    /// Sample k of the delayed input (held at u[0] before the record starts).
    #[inline(always)]
    pub fn at(&self, k: usize) -> f64 {
        let (u, w, f) = (self.u, self.whole, self.frac);
        if !self.shifted {
            u[k]
        } else if k > w {
            u[k - w] * (1.0 - f) + u[k - w - 1] * f
        } else if k < w {
            u[0]
        } else {
            u[0] * f + u[k - w] * (1.0 - f)
        }
    }

    /// Sample k of its derivative with respect to the delay in samples.
    #[inline(always)]
    pub fn derivative_at(&self, k: usize) -> f64 {
        let w = self.whole;
        if k > w {
            self.u[k - w - 1] - self.u[k - w]
        } else {
            0.0
        }
    }
}

/// Simulates num/den (descending powers of s) with an input delay (s) on `u` sampled every `dt` s, from rest.
pub fn simulate_tf(
    num: &[f64],
    den: &[f64],
    delay: f64,
    u: &[f64],
    dt: f64,
    hold: Hold,
) -> Result<Vec<f64>> {
    check_finite("u", u)?;
    check_delay(delay)?;
    let m = discretize(num, den, dt, hold)?;
    Ok(m.run(&delayed(u, dt, delay)))
}

/// The squared error left after the least-squares initial state: |e|^2 - 2 x0' O'e + x0' O'O x0 at
/// x0 = (O'O)^+ O'e (the plain |e|^2 when that does not lower it or `initial` is off).
fn sse_with_initial(n: usize, (ee, ata, atb): (f64, Vec<f64>, Vec<f64>), initial: bool) -> f64 {
    if !(initial && ee.is_finite()) {
        return ee;
    }
    let Some(x0) = solve_initial(n, &ata, &atb) else {
        return ee;
    };
    let (lin, quad) = initial_terms(&x0, &ata, &atb);
    let e2 = ee - 2.0 * lin + quad;
    if e2.is_finite() && e2 < ee {
        e2.max(0.0)
    } else {
        ee
    }
}

/// y - y_hat of `m` simulated on `u` (the heap path, any order), minus the free response of the least-squares
/// initial state when `initial` and that lowers the sum of squares (an error whose sum of squares is not
/// finite is returned as simulated: the callers report it as a diverged simulation).
fn simulation_error(m: &Sampled, u: &[f64], y: &[f64], initial: bool) -> Vec<f64> {
    let yf = m.run(u);
    let e: Vec<f64> = y.iter().zip(&yf).map(|(a, b)| a - b).collect();
    let sse: f64 = e.iter().map(|v| v * v).sum();
    if initial && sse.is_finite() {
        if let Some(x0) = initial_state(m, &e) {
            let e2: Vec<f64> = e
                .iter()
                .zip(m.free(&x0, e.len()))
                .map(|(a, b)| a - b)
                .collect();
            if e2.iter().map(|v| v * v).sum::<f64>() < sse {
                return e2;
            }
        }
    }
    e
}

/// The record checked and the model (num, den with `delay` s) discretised for it, with the delayed input.
fn checked_model<'a>(
    num: &[f64],
    den: &[f64],
    delay: f64,
    u: &'a [f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
) -> Result<(Sampled, Cow<'a, [f64]>)> {
    check_record(("u", "y"), u, y)?;
    check_delay(delay)?;
    let m = discretize(num, den, dt, opts.hold)?;
    Ok((m, delayed_cow(u, dt, delay)))
}

/// The simulation error y - y_hat of the model on `u` against `y`, with the initial state estimated by least
/// squares when `opts.estimate_initial` (the residual whose norm the fit percent scores).
pub fn residual(
    num: &[f64],
    den: &[f64],
    delay: f64,
    u: &[f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
) -> Result<Vec<f64>> {
    let (m, ud) = checked_model(num, den, delay, u, y, dt, opts)?;
    let e = simulation_error(&m, &ud, y, opts.estimate_initial && m.order() > 0);
    if e.iter().any(|v| !v.is_finite()) {
        return diverged();
    }
    Ok(e)
}

/// The whitened residual sum of squares of every model (num, den, delay) on the record: its simulation error
/// ([`residual`]) filtered by the FIR `filt` over the samples with a full filter history (numpy's
/// `convolve(e, filt, "valid")`; a one-tap `filt` leaves the error as it is), and that sample count. Models in
/// parallel, each on its own, so the result does not depend on the thread count.
pub fn whitened_sse(
    models: &[(&[f64], &[f64], f64)],
    u: &[f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
    filt: &[f64],
) -> Result<Vec<Result<(f64, usize)>>> {
    use rayon::prelude::*;
    check_record(("u", "y"), u, y)?;
    check_finite("filt", filt)?;
    if filt.is_empty() {
        return invalid("filt must hold at least one coefficient");
    }
    if filt.len() > y.len() {
        return invalid(format!(
            "filt has {} coefficients, more than the record's {} samples",
            filt.len(),
            y.len()
        ));
    }
    Ok(models
        .par_iter()
        .with_max_len(1)
        .map(|(num, den, delay)| {
            lags_sse(
                &residual_lags_of(num, den, *delay, u, y, dt, opts, filt.len() - 1)?,
                filt,
            )
        })
        .collect())
}

/// What the whitened sum of squares of a residual needs for every FIR filter of up to `lags` + 1 taps: its lag
/// products and its first and last `lags` samples (a batch keeps these instead of the residual).
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualLags {
    /// sum_m e_m e_{m+l}, l = 0..=lags.
    pub sums: Vec<f64>,
    pub head: Vec<f64>,
    pub tail: Vec<f64>,
    /// Samples of the residual.
    pub n: usize,
}

/// The [`ResidualLags`] of `e` up to lag `lags` (at most its length - 1).
pub fn residual_lags(e: &[f64], lags: usize) -> ResidualLags {
    let mut acc = LagSums::new(lags, e.len());
    for &v in e {
        acc.push(v);
    }
    acc.finish()
}

/// [`ResidualLags`] accumulated one sample at a time (the error need not be kept): the samples gather in a
/// block behind the previous block's last `lags`, and each full block adds its lag products as dot products
/// (vectorised, from cache).
struct LagSums {
    lags: usize,
    buf: Vec<f64>,
    sums: Vec<f64>,
    k: usize,
    head: Vec<f64>,
}

/// Samples per block of [`LagSums`].
const LAG_BLOCK: usize = 512;

impl LagSums {
    /// For a residual of `n` samples (lags beyond n - 1 are dropped, as [`residual_lags`] documents).
    fn new(lags: usize, n: usize) -> Self {
        let lags = lags.min(n.saturating_sub(1));
        let mut buf = Vec::with_capacity(lags + LAG_BLOCK);
        buf.resize(lags, 0.0);
        LagSums {
            lags,
            buf,
            sums: vec![0.0; lags + 1],
            k: 0,
            head: Vec::with_capacity(lags),
        }
    }

    #[inline(always)]
    fn push(&mut self, e: f64) {
        if self.k < self.lags {
            self.head.push(e);
        }
        self.k += 1;
        self.buf.push(e);
        if self.buf.len() == self.lags + LAG_BLOCK {
            self.flush();
        }
    }

    /// Adds the lag products of the block's samples (zeros stand before the record's start) and keeps its last
    /// `lags` samples as the next block's history.
    #[inline(always)]
    fn flush(&mut self) {
        let (p, len) = (self.lags, self.buf.len() - self.lags);
        let cur = &self.buf[p..];
        for (l, s) in self.sums.iter_mut().enumerate() {
            *s += crate::linalg::dot4(cur, &self.buf[p - l..p - l + len]);
        }
        self.buf.copy_within(len.., 0);
        self.buf.truncate(p);
    }

    fn finish(mut self) -> ResidualLags {
        self.flush();
        ResidualLags {
            sums: self.sums,
            head: self.head,
            tail: self.buf,
            n: self.k,
        }
    }
}

/// The [`ResidualLags`] up to lag `lags` of the model's [`residual`] on the record (the same error, with the
/// initial state estimated when `opts.estimate_initial`), without keeping the error: for orders 1-6 one pass
/// for the initial state and one for the error and its lag products.
#[allow(clippy::too_many_arguments)]
pub fn residual_lags_of(
    num: &[f64],
    den: &[f64],
    delay: f64,
    u: &[f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
    lags: usize,
) -> Result<ResidualLags> {
    let (m, ud) = checked_model(num, den, delay, u, y, dt, opts)?;
    let initial = opts.estimate_initial;
    // The dot products of the lag sums vectorise in the SIMD frame; the simulation is latency-bound anyway.
    let r = crate::linalg::vectorised(
        #[inline(always)]
        || match m.order() {
            1 => lags_fixed::<1>(&m, &ud, y, initial, lags),
            2 => lags_fixed::<2>(&m, &ud, y, initial, lags),
            3 => lags_fixed::<3>(&m, &ud, y, initial, lags),
            4 => lags_fixed::<4>(&m, &ud, y, initial, lags),
            5 => lags_fixed::<5>(&m, &ud, y, initial, lags),
            6 => lags_fixed::<6>(&m, &ud, y, initial, lags),
            _ => residual_lags(
                &simulation_error(&m, &ud, y, initial && m.order() > 0),
                lags,
            ),
        },
    );
    if !r.sums[0].is_finite() {
        return diverged();
    }
    Ok(r)
}

/// The lag sums of y - y_hat - (free response from `x0`) of the model `f` (taken by value: a local the
/// buffer's stores cannot alias, so its matrices stay in registers).
#[inline(always)]
fn error_lags<const N: usize>(
    f: Fixed<N>,
    u: &[f64],
    y: &[f64],
    x0: Option<&[f64]>,
    lags: usize,
) -> ResidualLags {
    let mut acc = LagSums::new(lags, y.len());
    let mut z = f.rest(u.first().copied().unwrap_or(0.0));
    let mut x = [0.0; N];
    if let Some(x0) = x0 {
        x.copy_from_slice(x0);
    }
    let x00: f64 = x.iter().map(|v| v * v).sum::<f64>();
    let mut live = x00 > 0.0;
    for (k, (&uk, &yk)) in u.iter().zip(y).enumerate() {
        let mut e = yk - f.output(&z, uk);
        if live {
            e -= f.output(&x, 0.0);
            x = f.step(&x, 0.0);
            if k % 16 == 0 && x.iter().map(|v| v * v).sum::<f64>() < 1e-24 * x00 {
                live = false;
            }
        }
        acc.push(e);
        z = f.step(&z, uk);
    }
    acc.finish()
}

/// [`residual_lags_of`] for order N: the initial state from [`sse_fixed`]'s normal equations, then the error
/// less its free response, pushed into the lag sums; as [`simulation_error`] does, the error without the
/// initial state when that does not lower the sum of squares.
#[inline(always)]
fn lags_fixed<const N: usize>(
    m: &Sampled,
    u: &[f64],
    y: &[f64],
    initial: bool,
    lags: usize,
) -> ResidualLags {
    // The initial state's normal equations need only the samples where the free response lives.
    let (ee, ata, atb) = sse_fixed::<N>(m, u, y, initial, false);
    let x0 = (initial && ee.is_finite())
        .then(|| solve_initial(N, &ata, &atb))
        .flatten()
        // The state is kept where it lowers the sum of squares: by x0'(2 O'e - O'O x0), which the rest of
        // the record does not change.
        .filter(|x0| lowers_sse(x0, &ata, &atb));
    let f = Fixed::<N>::new(m);
    let pass = |x0: Option<&[f64]>| error_lags(f, u, y, x0, lags);
    match x0 {
        Some(x0) => {
            let r = pass(Some(&x0));
            if r.sums[0].is_finite() {
                r
            } else {
                pass(None)
            }
        }
        None => pass(None),
    }
}

/// The terms (x0'atb, x0'ata x0) by which the initial state `x0` changes a sum of squares whose normal
/// equations are (ata, atb) (n x n row-major, n = x0's length): |e - O x0|^2 = |e|^2 - 2 x0'atb + x0'ata x0.
fn initial_terms(x0: &[f64], ata: &[f64], atb: &[f64]) -> (f64, f64) {
    let n = x0.len();
    let mut quad = 0.0;
    let mut lin = 0.0;
    for i in 0..n {
        lin += x0[i] * atb[i];
        for j in 0..n {
            quad += x0[i] * ata[i * n + j] * x0[j];
        }
    }
    (lin, quad)
}

/// Whether the initial state `x0` lowers the sum of squares whose normal equations are (ata, atb).
fn lowers_sse(x0: &[f64], ata: &[f64], atb: &[f64]) -> bool {
    let (lin, quad) = initial_terms(x0, ata, atb);
    let drop = 2.0 * lin - quad;
    drop.is_finite() && drop > 0.0
}

/// (sum of squares, count) of the residual `r` describes through the FIR `filt`, over the samples with a full
/// history: f' S f with S_ij = sum_{k=p}^{N-1} e_{k-i} e_{k-j} (p = taps - 1), each the lag product less the
/// ends outside the window. An error when the filter has more taps than `r` holds lags for.
pub fn lags_sse(r: &ResidualLags, filt: &[f64]) -> Result<(f64, usize)> {
    check_finite("filt", filt)?;
    if filt.is_empty() {
        return invalid("filt must hold at least one coefficient");
    }
    // The shape `residual_lags` gives (checked: the lags may come from outside).
    if r.sums.is_empty()
        || r.head.len() + 1 != r.sums.len()
        || r.tail.len() != r.head.len()
        || r.sums.len() > r.n
    {
        return invalid(format!(
            "residual lags need lag sums 0..=L, L head and L tail samples and at least L + 1 samples; got {} sums, \
             {} head, {} tail, {} samples",
            r.sums.len(),
            r.head.len(),
            r.tail.len(),
            r.n
        ));
    }
    let p = filt.len() - 1;
    if p + 1 > r.sums.len() || p >= r.n {
        return invalid(format!(
            "filt has {} coefficients; the residual's lags allow {}",
            filt.len(),
            r.sums.len()
        ));
    }
    let n = r.n;
    let at = |m: usize| -> f64 {
        if m < r.head.len() {
            r.head[m]
        } else {
            r.tail[m + r.tail.len() - n]
        }
    };
    let mut ss = 0.0;
    for i in 0..=p {
        for j in i..=p {
            let lag = j - i;
            let mut s = r.sums[lag];
            for m in 0..p - j {
                s -= at(m) * at(m + lag);
            }
            for m in n - j..n - lag {
                s -= at(m) * at(m + lag);
            }
            ss += if i == j {
                filt[i] * filt[i] * s
            } else {
                2.0 * filt[i] * filt[j] * s
            };
        }
    }
    Ok((ss, n - p))
}

/// The fit percent 100 (1 - |y - y_hat| / |y - mean(y)|) of the model simulated on `u` against `y`, with the
/// initial state estimated by least squares when `opts.estimate_initial` (MATLAB `compare`'s default).
pub fn fit_percent(
    num: &[f64],
    den: &[f64],
    delay: f64,
    u: &[f64],
    y: &[f64],
    dt: f64,
    opts: &SimOptions,
) -> Result<f64> {
    let (m, ud) = checked_model(num, den, delay, u, y, dt, opts)?;
    if u.len() < 2 {
        return invalid("need at least 2 samples");
    }
    let den_norm = output_variation(y)?;
    let n = m.order();
    let initial = opts.estimate_initial && n > 0;
    let err2 = match n {
        0 => y
            .iter()
            .zip(ud.iter())
            .map(|(a, b)| (a - m.ss.feedthrough() * b).powi(2))
            .sum(),
        1 => sse_with_initial(n, sse_fixed::<1>(&m, &ud, y, initial, true), initial),
        2 => sse_with_initial(n, sse_fixed::<2>(&m, &ud, y, initial, true), initial),
        3 => sse_with_initial(n, sse_fixed::<3>(&m, &ud, y, initial, true), initial),
        4 => sse_with_initial(n, sse_fixed::<4>(&m, &ud, y, initial, true), initial),
        5 => sse_with_initial(n, sse_fixed::<5>(&m, &ud, y, initial, true), initial),
        6 => sse_with_initial(n, sse_fixed::<6>(&m, &ud, y, initial, true), initial),
        _ => simulation_error(&m, &ud, y, initial)
            .iter()
            .map(|v| v * v)
            .sum(),
    };
    percent_of(err2, den_norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whitened_sse_filters_each_models_residual_and_rejects_bad_filters() {
        let dt = 0.01;
        let u: Vec<f64> = (0..400).map(|k| (0.05 * k as f64).sin()).collect();
        let y0 = simulate_tf(&[3.0], &[1.0, 3.0], 0.02, &u, dt, Hold::Foh).unwrap();
        let y: Vec<f64> = y0
            .iter()
            .enumerate()
            .map(|(k, v)| v + 0.01 * (1.7 * k as f64).cos())
            .collect();
        let opts = SimOptions::default();
        let filt = [1.0, -0.5, 0.2];
        let models: Vec<(&[f64], &[f64], f64)> = vec![
            (&[3.0], &[1.0, 3.0], 0.02),
            (&[2.5], &[1.0, 2.0], 0.0),
            (&[1.0], &[1.0, 0.0, -4.0], f64::NAN), // a NaN delay fails alone
        ];
        let out = whitened_sse(&models, &u, &y, dt, &opts, &filt).unwrap();
        for (k, (num, den, delay)) in models.iter().take(2).enumerate() {
            let e = residual(num, den, *delay, &u, &y, dt, &opts).unwrap();
            let want: f64 = (2..e.len())
                .map(|j| (e[j] - 0.5 * e[j - 1] + 0.2 * e[j - 2]).powi(2))
                .sum();
            let (ss, count) = *out[k].as_ref().unwrap();
            assert_eq!(count, e.len() - 2);
            assert!((ss / want - 1.0).abs() < 1e-12, "{ss} vs {want}");
        }
        assert!(out[2].is_err());
        // a one-tap filter is the plain sum of squares
        let plain = whitened_sse(&models[..1], &u, &y, dt, &opts, &[1.0]).unwrap();
        let e = residual(&[3.0], &[1.0, 3.0], 0.02, &u, &y, dt, &opts).unwrap();
        let (ss, count) = *plain[0].as_ref().unwrap();
        assert_eq!(count, e.len());
        assert!((ss - e.iter().map(|v| v * v).sum::<f64>()).abs() < 1e-15);
        assert!(whitened_sse(&models, &u, &y, dt, &opts, &[]).is_err());
        assert!(whitened_sse(&models, &u, &y, dt, &opts, &[1.0, f64::NAN]).is_err());
        assert!(whitened_sse(&models, &u, &y, dt, &opts, &vec![1.0; 401]).is_err());
    }

    #[test]
    fn lag_products_give_every_filters_whitened_sum_of_squares() {
        // A coloured residual, filters of 1..=6 taps, a record long against the filter and one shorter than
        // twice the lags (head and tail overlap): the quadratic form equals the direct filtering.
        for n in [5000usize, 9] {
            let mut e = vec![0.0; n];
            let mut a = 0.3;
            for (k, v) in e.iter_mut().enumerate() {
                a = 0.8 * a + ((k * 7919 % 1013) as f64 / 1013.0 - 0.5);
                *v = a;
            }
            let lags = residual_lags(&e, 5);
            for taps in 1..=6usize.min(n) {
                let filt: Vec<f64> = (0..taps)
                    .map(|i| if i == 0 { 1.0 } else { -0.7 / i as f64 })
                    .collect();
                let p = taps - 1;
                let want: f64 = (p..n)
                    .map(|k| (0..taps).map(|i| filt[i] * e[k - i]).sum::<f64>().powi(2))
                    .sum();
                let (ss, count) = lags_sse(&lags, &filt).unwrap();
                assert_eq!(count, n - p);
                assert!(
                    (ss / want - 1.0).abs() < 1e-11,
                    "n {n} taps {taps}: {ss} vs {want}"
                );
            }
        }
        let lags = residual_lags(&[1.0, 2.0, 3.0, 4.0], 2);
        assert!(lags_sse(&lags, &[1.0, 0.5, 0.2, 0.1]).is_err());
        assert!(lags_sse(&lags, &[]).is_err());
        assert!(lags_sse(&lags, &[1.0, f64::NAN]).is_err());
        let mut bad = lags.clone();
        bad.head.pop();
        assert!(lags_sse(&bad, &[1.0]).is_err());
    }

    #[test]
    fn lag_products_without_the_error_kept_match_the_residuals() {
        // Orders 1-6 take the two-pass kernel, 7 the kept error; with and without the initial state (the
        // record starts off rest, so it matters), with a delay.
        let dt = 0.002;
        let u: Vec<f64> = (0..6000)
            .map(|k| (0.3 * k as f64 * dt * (1.0 + k as f64 * dt)).sin() + 0.2)
            .collect();
        for order in 1..=7usize {
            let den: Vec<f64> = (0..=order)
                .map(|i| binomial(order, i) * 8f64.powi(i as i32))
                .collect();
            let num = [den[order] * 1.1];
            let y: Vec<f64> = simulate_tf(&num, &den, 0.01, &u, dt, Hold::Foh)
                .unwrap()
                .iter()
                .enumerate()
                .map(|(k, v)| {
                    v + 0.3 * (-(k as f64) * dt * 2.0).exp()
                        + 0.01 * ((k * 37 % 101) as f64 - 50.0) / 50.0
                })
                .collect();
            for estimate_initial in [true, false] {
                let opts = SimOptions {
                    estimate_initial,
                    ..SimOptions::default()
                };
                let m = (&num[..], &den[..]);
                let e = residual(m.0, m.1, 0.012, &u, &y, dt, &opts).unwrap();
                let want = residual_lags(&e, 20);
                let got = residual_lags_of(m.0, m.1, 0.012, &u, &y, dt, &opts, 20).unwrap();
                assert_eq!(got.n, want.n);
                let scale = want.sums[0];
                for (l, (a, b)) in got.sums.iter().zip(&want.sums).enumerate() {
                    assert!(
                        (a - b).abs() < 1e-9 * scale,
                        "order {order} lag {l}: {a} vs {b}"
                    );
                }
                for (a, b) in got
                    .head
                    .iter()
                    .chain(&got.tail)
                    .zip(want.head.iter().chain(&want.tail))
                {
                    assert!((a - b).abs() < 1e-9 * (scale / e.len() as f64).sqrt());
                }
                // The direct lag products.
                for l in [0, 1, 7, 20] {
                    let direct: f64 = (l..e.len()).map(|k| e[k] * e[k - l]).sum();
                    assert!((want.sums[l] - direct).abs() < 1e-12 * scale);
                }
            }
        }
        // An unstable model overflows: a clear error, not infinite lag products.
        let bad = residual_lags_of(
            &[1.0],
            &[1.0, -80.0],
            0.0,
            &u,
            &u,
            dt,
            &SimOptions::default(),
            3,
        );
        assert!(bad.unwrap_err().to_string().contains("diverged"));
        assert!(residual_lags_of(
            &[1.0],
            &[1.0, 1.0],
            -1.0,
            &u,
            &u,
            dt,
            &SimOptions::default(),
            3
        )
        .is_err());
    }

    fn binomial(n: usize, k: usize) -> f64 {
        (0..k).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
    }

    #[test]
    fn first_order_step_is_exact_with_both_holds() {
        let dt = 0.01;
        let u = vec![1.0; 200];
        for hold in [Hold::Zoh, Hold::Foh] {
            let y = simulate_tf(&[2.0], &[0.5, 1.0], 0.0, &u, dt, hold).unwrap();
            for (k, v) in y.iter().enumerate() {
                let want = 2.0 * (1.0 - (-(k as f64) * dt / 0.5).exp());
                assert!((v - want).abs() < 1e-12, "{hold:?} k={k}");
            }
        }
    }

    #[test]
    fn delayed_derivative_is_the_one_sided_difference_of_delayed() {
        let dt = 0.04;
        let u: Vec<f64> = (0..60)
            .map(|k| (0.37 * k as f64).sin() + 0.01 * k as f64)
            .collect();
        for delay in [0.0, 0.3 * dt, 0.9 * dt, 2.0 * dt, 2.5 * dt] {
            let h = 1e-7;
            let (lo, hi) = (delayed(&u, dt, delay), delayed(&u, dt, delay + h * dt));
            let d = delayed_derivative(&u, dt, delay);
            for k in 0..u.len() {
                let fd = (hi[k] - lo[k]) / h;
                assert!(
                    (d[k] - fd).abs() < 1e-6,
                    "delay {delay} k {k}: {} vs {fd}",
                    d[k]
                );
            }
        }
    }

    #[test]
    fn foh_is_exact_on_a_ramp_and_delay_shifts() {
        // G = 1/s^2 on u = t gives y = t^3 / 6 exactly under FOH.
        let dt = 0.05;
        let u: Vec<f64> = (0..100).map(|k| k as f64 * dt).collect();
        let y = simulate_tf(&[1.0], &[1.0, 0.0, 0.0], 0.0, &u, dt, Hold::Foh).unwrap();
        for (k, v) in y.iter().enumerate() {
            let t = k as f64 * dt;
            assert!((v - t.powi(3) / 6.0).abs() < 1e-9, "k={k}");
        }
        let yd = simulate_tf(&[1.0], &[1.0, 0.0, 0.0], 0.5, &u, dt, Hold::Foh).unwrap();
        assert!((yd[99] - (99.0 * dt - 0.5f64).powi(3) / 6.0).abs() < 1e-9);
    }

    #[test]
    fn shifted_foh_state_starts_at_rest_and_estimates_the_physical_initial_state() {
        // a / (s + a) on the ramp u = u0 + r t (exact under FOH) from y(0) = x0 (the companion state is y
        // here): y = u0 - r / a + r t + (x0 - u0 + r / a) e^{-a t}. With u0 != 0 the shifted state at rest is
        // -gb u0, not zero, and the least-squares initial state is the physical x0.
        let (a, u0, r, x0, dt) = (5.0, 0.7, 2.0, 0.4, 0.01);
        let t: Vec<f64> = (0..300).map(|k| k as f64 * dt).collect();
        let u: Vec<f64> = t.iter().map(|t| u0 + r * t).collect();
        let exact = |x0: f64| -> Vec<f64> {
            let base = u0 - r / a;
            t.iter()
                .map(|t| base + r * t + (x0 - base) * (-a * t).exp())
                .collect()
        };
        let m = discretize(&[a], &[1.0, a], dt, Hold::Foh).unwrap();
        assert_eq!(m.ss.dt(), Some(dt));
        assert!(
            m.gb[0].abs() > 1e-3,
            "the FOH offset must matter in this test"
        );
        let rest = m.run(&u);
        for (k, (got, want)) in rest.iter().zip(exact(0.0)).enumerate() {
            assert!((got - want).abs() < 1e-12, "k={k}: {got} vs {want}");
        }
        let y = exact(x0);
        let e: Vec<f64> = y.iter().zip(&rest).map(|(a, b)| a - b).collect();
        let est = initial_state(&m, &e).unwrap();
        assert!((est[0] - x0).abs() < 1e-10, "{est:?}");
        assert!((m.state(&est, u0)[0] - (x0 - m.gb[0] * u0)).abs() < 1e-10);
        let f = fit_percent(&[a], &[1.0, a], 0.0, &u, &y, dt, &SimOptions::default()).unwrap();
        assert!(f > 100.0 - 1e-8, "{f}");
        // The double integrator on the same ramp from rest: y = u0 t^2 / 2 + r t^3 / 6.
        let y2 = simulate_tf(&[1.0], &[1.0, 0.0, 0.0], 0.0, &u, dt, Hold::Foh).unwrap();
        for (k, (v, t)) in y2.iter().zip(&t).enumerate() {
            let want = u0 * t * t / 2.0 + r * t.powi(3) / 6.0;
            assert!((v - want).abs() < 1e-11, "k={k}: {v} vs {want}");
        }
    }

    #[test]
    fn standard_form_is_the_zoh_model_for_the_zero_order_hold() {
        // ZOH has no offset: B is lti's zoh Gamma of the same realisation, D the continuous feed-through.
        let m = discretize(&[2.0, 3.0, 4.0], &[1.0, 5.0, 6.0], 0.01, Hold::Zoh).unwrap();
        assert!(m.gb.iter().all(|g| *g == 0.0));
        assert_eq!(m.ss.feedthrough(), 2.0);
        let mf = discretize(&[2.0, 3.0, 4.0], &[1.0, 5.0, 6.0], 0.01, Hold::Foh).unwrap();
        assert_eq!(mf.ss.a(), m.ss.a());
        assert!(discretize(&[1.0], &[1.0, 1.0], 0.0, Hold::Foh).is_err());
        let g = discretize(&[3.0], &[2.0], 0.1, Hold::Foh).unwrap();
        assert_eq!((g.order(), g.ss.feedthrough()), (0, 1.5));
        assert_eq!(g.run(&[1.0, 2.0]), vec![1.5, 3.0]);
    }

    #[test]
    fn fit_percent_is_100_for_the_true_model_even_from_a_nonzero_initial_state() {
        let dt = 0.002;
        let num = [1547.4];
        let den = [1.0, 15.493, 444.7756, 2097.6192];
        let u: Vec<f64> = (0..5000).map(|k| (k as f64 * dt * 3.0).sin()).collect();
        let m = discretize(&num, &den, dt, Hold::Foh).unwrap();
        let y0 = m.run(&u);
        // Add a free response from an arbitrary initial state.
        let free = m.free(&[0.3, -0.2, 0.1], y0.len());
        let y: Vec<f64> = y0.iter().zip(&free).map(|(a, b)| a + b).collect();
        let opts = SimOptions::default();
        let f = fit_percent(&num, &den, 0.0, &u, &y, dt, &opts).unwrap();
        assert!(f > 99.999, "{f}");
        let f0 = fit_percent(
            &num,
            &den,
            0.0,
            &u,
            &y,
            dt,
            &SimOptions {
                estimate_initial: false,
                ..opts
            },
        )
        .unwrap();
        assert!(f0 < f);
        // a delay that is not a finite non-negative number is refused, not shifted by a NaN or overflowing count
        for bad in [f64::NAN, f64::INFINITY, -0.01] {
            let e = fit_percent(&num, &den, bad, &u, &y, dt, &opts).unwrap_err();
            assert!(e.to_string().contains("delay must be"), "{e}");
        }
    }

    #[test]
    fn a_pole_far_above_the_band_leaves_the_fit_percent_with_initial_state_unchanged() {
        // The initial state of a model with poles spread over five decades: its slow modes' directions must
        // survive the least-squares solve (they did not without the Jacobi scaling: 0.0015 points lost).
        let dt = 0.002;
        let (num, den) = ([30.0, 60.0], [1.0, 8.0, 20.0, 12.0]);
        let u: Vec<f64> = (0..20000).map(|k| (k as f64 * dt * 1.3).sin()).collect();
        let y: Vec<f64> = simulate_tf(&num, &den, 0.0, &u, dt, Hold::Foh)
            .unwrap()
            .iter()
            .enumerate()
            .map(|(k, v)| {
                v + 0.5 * (-(k as f64) * dt * 0.6).exp() + 0.01 * ((k * 7919) % 13) as f64
            })
            .collect();
        let opts = SimOptions::default();
        let f0 = fit_percent(&num, &den, 0.0, &u, &y, dt, &opts).unwrap();
        let r = 1.5e5;
        let numr: Vec<f64> = num.iter().map(|v| v * r).collect();
        let denr: Vec<f64> = (0..=den.len())
            .map(|i| den.get(i).copied().unwrap_or(0.0) + if i > 0 { r * den[i - 1] } else { 0.0 })
            .collect();
        let f1 = fit_percent(&numr, &denr, 0.0, &u, &y, dt, &opts).unwrap();
        // one more free initial state can only lower the residual; the fast mode changes nothing else
        assert!(f1 >= f0 - 1e-9 && f1 - f0 < 1e-3, "{f0} vs {f1}");
    }

    #[test]
    fn one_pass_fit_percent_matches_the_explicit_simulation_and_free_response() {
        // A 4-pole/1-zero model, a noisy-ish output and a nonzero initial transient; both holds.
        let dt = 0.002;
        let num = [2400.0, 7200.0];
        let den = [1.0, 30.0, 913.0, 10692.0, 30000.0];
        let u: Vec<f64> = (0..6000)
            .map(|k| (k as f64 * dt * 2.0).sin() + 0.3 * (k as f64 * dt * 11.0).cos())
            .collect();
        for hold in [Hold::Zoh, Hold::Foh] {
            let m = discretize(&num, &den, dt, hold).unwrap();
            let mut y = m.run(&u);
            for (k, v) in y.iter_mut().enumerate() {
                *v = 1.05 * *v
                    + 0.2 * (-(k as f64) * dt * 3.0).exp()
                    + 0.01 * ((k * 7919) % 13) as f64;
            }
            let opts = SimOptions {
                hold,
                estimate_initial: true,
            };
            let got = fit_percent(&num, &den, 0.004, &u, &y, dt, &opts).unwrap();
            let yf = m.run(&delayed(&u, dt, 0.004));
            let e: Vec<f64> = y.iter().zip(&yf).map(|(a, b)| a - b).collect();
            let x0 = initial_state(&m, &e).unwrap();
            let e2: f64 = e
                .iter()
                .zip(m.free(&x0, e.len()))
                .map(|(a, b)| (a - b).powi(2))
                .sum();
            let ym = y.iter().sum::<f64>() / y.len() as f64;
            let dn: f64 = y.iter().map(|v| (v - ym).powi(2)).sum();
            let want = 100.0 * (1.0 - e2.sqrt() / dn.sqrt());
            assert!((got - want).abs() < 1e-8, "{hold:?}: {got} vs {want}");
        }
    }

    #[test]
    fn side_by_side_fit_percents_match_one_at_a_time() {
        let dt = 0.002;
        let u: Vec<f64> = (0..4000)
            .map(|k| (k as f64 * dt * 2.0).sin() + 0.3 * (k as f64 * dt * 11.0).cos())
            .collect();
        let truth = discretize(
            &[1547.4],
            &[1.0, 15.493, 444.7756, 2097.6192],
            dt,
            Hold::Foh,
        )
        .unwrap();
        let y: Vec<f64> = truth
            .run(&u)
            .iter()
            .enumerate()
            .map(|(k, v)| v + 0.01 * ((k * 7919) % 13) as f64 + 0.1 * (-(k as f64) * dt).exp())
            .collect();
        let models: Vec<(Vec<f64>, Vec<f64>, f64)> = vec![
            (vec![1500.0], vec![1.0, 15.0, 440.0, 2090.0], 0.0),
            (vec![380.0], vec![1.0, 18.0, 400.0], 0.0),
            (
                vec![10.0, 1547.4],
                vec![1.0, 15.493, 444.7756, 2097.6192],
                0.0,
            ),
            (vec![1547.4], vec![1.0, 15.493, 444.7756, 2097.6192], 0.004),
            (vec![1.0, 1500.0], vec![1.0, 16.0, 450.0, 2100.0], 0.0),
            (vec![1.0, 2.0, 1500.0], vec![1.0, 16.0, 450.0, 2100.0], 0.0),
            (vec![1.0, 1500.0], vec![1.0, 14.0, 430.0, 2000.0], 0.0),
            (vec![2.0], vec![1.0, 2.0], 0.0),
            (vec![], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], 0.0),
        ];
        let refs: Vec<(&[f64], &[f64], f64)> = models
            .iter()
            .map(|(n, d, t)| (n.as_slice(), d.as_slice(), *t))
            .collect();
        for hold in [Hold::Zoh, Hold::Foh] {
            let opts = SimOptions {
                hold,
                estimate_initial: true,
            };
            let got = fit_percents(&refs, &u, &y, dt, &opts);
            for ((n, d, t), g) in models.iter().zip(&got) {
                let want = fit_percent(n, d, *t, &u, &y, dt, &opts).unwrap();
                let g = *g.as_ref().unwrap();
                assert!((g - want).abs() < 1e-9, "{hold:?} {d:?}: {g} vs {want}");
            }
        }
    }
}
