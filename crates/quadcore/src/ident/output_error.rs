//! Output-error fit of a continuous transfer function to a sampled record: Levenberg-Marquardt on the
//! simulation error y - y_hat with the initial condition estimated (variable projection), what MATLAB's `tfest`
//! minimises on time-domain data and the maximum-likelihood estimate under white output noise.
//!
//! The model G = B(s)/A(s) lives in the scaled variable s' = s / omega0 and the fitter's stable parametrisation
//! (A a product of s^2 + e^a s + e^b and s + e^c). Its response to the record is
//! y_hat = B/A [u] + P/A [delta]: the numerator B and the initial condition (the polynomial P, degree < n) enter
//! y_hat linearly, so every evaluation takes their least-squares values and the steps move only the poles and
//! the delay (variable projection, Golub and Pereyra, with Kaufman's reduced Jacobian). A superfluous fast pole
//! then no longer drags the numerator along a curved valley: the fits converge in about half the iterations
//! of the joint parametrisation. The Jacobian comes from the sensitivity equations, simulated
//! together with the model by one exact (zero/first-order-hold) discretisation of the augmented system:
//! d y_hat / d b_j = s^j/A [u], d y_hat / d a_i = -s^i/A [y_hat], d y_hat / d p_k = s^k/A [delta], so the
//! augmented state is [x (B/A's controllable form), h (free responses), z (1/A driven by y_hat)]. No finite
//! differences: the gradient is exact, and the Gauss-Newton matrix at the optimum, scaled by the residual
//! variance, is the parameter covariance.

// Index loops mirror the matrix formulas.
#![allow(clippy::needless_range_loop)]

use super::fitting::{roots_ascending, Params, TfFit};
use super::simulate::{discretize_matrices, DelayedView, Hold, SimOptions};
use crate::error::{check_record, invalid, QuadError, Result};
use crate::linalg::dot4;
use nalgebra::{Complex, DMatrix};

type C = Complex<f64>;

/// `body` with `$k` bound to the model order `n`, as a literal for the orders the campaigns fit (1..=6), so
/// an `#[inline(always)]` kernel called in `body` is compiled once per order with its loops unrolled.
macro_rules! by_order {
    ($n:expr, |$k:ident| $body:expr) => {
        match $n {
            1 => {
                let $k = 1;
                $body
            }
            2 => {
                let $k = 2;
                $body
            }
            3 => {
                let $k = 3;
                $body
            }
            4 => {
                let $k = 4;
                $body
            }
            5 => {
                let $k = 5;
                $body
            }
            6 => {
                let $k = 6;
                $body
            }
            other => {
                let $k = other;
                $body
            }
        }
    };
}

/// Largest delay (s) the fit may estimate.
pub const MAX_DELAY: f64 = 0.5;

/// Options of [`fit_output_error`].
#[derive(Debug, Clone, Copy)]
pub struct OeOptions {
    /// Safety cap on Levenberg-Marquardt iterations (a fit that reaches it is reported as not converged).
    pub max_iter: usize,
    /// Gradient criterion: converged when the Gauss-Newton predicted decrease g' (J'J)^-1 g is below this
    /// fraction of the residual variance cost / N (a decrease of one residual variance is what a one-standard-
    /// deviation parameter change costs, so the parameters are then within sqrt(grad_tol) standard deviations
    /// of the optimum: 0.32 with the default 0.1, the decrease the relative-cost criterion also neglects).
    pub grad_tol: f64,
    /// Relative-cost criterion: converged when the last two accepted steps together lowered the cost by less
    /// than this fraction of the residual variance (progress far below what the data can resolve: a parameter
    /// drifting along a direction the data do not determine, such as a superfluous pole moving off to
    /// infinity).
    pub cost_tol: f64,
    /// Accepted steps the relative-cost criterion sums over (2; 1 for the whole record after the coarse stage,
    /// which has walked the path to the optimum already: there the whole record only refines it).
    pub cost_steps: usize,
    /// Stall criterion: converged when the last `STALL_STEPS` (3) accepted steps together lowered the cost by less
    /// than this fraction of the residual variance (a slow crawl along a valley the data hardly determine, e.g.
    /// a superfluous fast pole trading places with the delay: a change of the log-likelihood below one half).
    pub stall_tol: f64,
    /// Estimate the input delay too (within 0..=`MAX_DELAY` s).
    pub fit_delay: bool,
    /// Coarse-to-fine: with `decimate` > 1 the fit first converges on the record's means over blocks of
    /// `decimate` samples (the same output-error problem on a record `decimate` times shorter; only the
    /// first-order hold's interpolation between the block means differs) and then continues on the whole
    /// record from there, to the whole record's optimum and convergence criteria. Chosen so the block rate
    /// still resolves the excited band.
    pub decimate: usize,
}

impl Default for OeOptions {
    fn default() -> Self {
        OeOptions {
            max_iter: 100,
            grad_tol: 0.1,
            cost_tol: 0.1,
            cost_steps: 2,
            stall_tol: 1.0,
            fit_delay: false,
            decimate: 1,
        }
    }
}

/// Uncertainty of an output-error estimate: covariance of the parameters = noise variance x (J'J)^-1 at the
/// optimum (initial condition projected out), propagated to DC gain, poles and zeros to first order.
#[derive(Debug, Clone)]
pub struct Uncertainty {
    /// Whether the residuals are the time-domain simulation error (an output-error fit) rather than the
    /// weighted frequency-response error (a frequency-domain fit).
    pub time_domain: bool,
    /// Samples N and the residual sum of squares at the optimum.
    pub n_samples: usize,
    pub sse: f64,
    /// Free parameters d (n_poles + n_zeros + 1, + 1 with the delay).
    pub n_params: usize,
    /// Residual variance sse / (N - d).
    pub noise_variance: f64,
    /// Standard deviation of the DC gain.
    pub dc_gain_std: f64,
    /// (std of Re, std of Im) of each pole, in the order of the fit's `poles` (rad/s).
    pub pole_std: Vec<C>,
    /// (std of Re, std of Im) of each zero, in the order of the fit's `zeros` (rad/s).
    pub zero_std: Vec<C>,
    /// Standard deviation of the delay (s; NaN when it was not estimated).
    pub delay_std: f64,
}

/// The scaled model's companion data: A = s^n + a_{n-1} s^{n-1} + .. + a_0, B = b_0 + .. + b_nz s^nz, and the
/// output map y = c x + d u of B/A's controllable form (x_j = s^j/A [u]).
struct Companion {
    n: usize,
    a: Vec<f64>,
    c: Vec<f64>,
    d: f64,
}

impl Companion {
    fn new(p: &Params) -> Self {
        let dp = p.den_poly();
        let n = dp.len() - 1;
        let a = dp[..n].to_vec();
        let b = &p.b;
        let (c, d) = if b.len() == n + 1 {
            let bn = b[n];
            ((0..n).map(|j| b[j] - bn * a[j]).collect(), bn)
        } else {
            let mut c = vec![0.0; n];
            c[..b.len()].copy_from_slice(b);
            (c, 0.0)
        };
        Companion { n, a, c, d }
    }
}

/// [`discretize_matrices`], None where it fails (the fit treats such a point as infeasible).
fn discretize_ss(
    a: &[f64],
    bvec: &[f64],
    dt: f64,
    hold: Hold,
) -> Option<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    discretize_matrices(a, bvec, dt, hold).ok()
}

/// Companion matrix of A (row-major n x n) written into `out` at block offset (r0, c0) of an m-wide matrix.
fn put_companion(out: &mut [f64], m: usize, r0: usize, c0: usize, a: &[f64]) {
    let n = a.len();
    for i in 0..n.saturating_sub(1) {
        out[(r0 + i) * m + c0 + i + 1] = 1.0;
    }
    for j in 0..n {
        out[(r0 + n - 1) * m + c0 + j] = -a[j];
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Solves the symmetric positive (semi)definite system g x = r (m x m row-major) with Jacobi scaling and
/// Cholesky, or a pseudo-inverse when it is singular.
pub(crate) fn solve_spd(g: &[f64], r: &[f64], m: usize) -> Option<Vec<f64>> {
    // Non-finite input would send the SVD fallback into an endless iteration.
    if !g.iter().chain(r).all(|v| v.is_finite()) {
        return None;
    }
    let sc: Vec<f64> = (0..m)
        .map(|i| {
            let d = g[i * m + i];
            if d > 0.0 && d.is_finite() {
                1.0 / d.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let a = DMatrix::from_fn(m, m, |i, j| g[i * m + j] * sc[i] * sc[j]);
    let b = nalgebra::DVector::from_fn(m, |i, _| r[i] * sc[i]);
    let x = match a.clone().cholesky() {
        Some(c) => c.solve(&b),
        None => a.svd(true, true).solve(&b, 1e-13).ok()?,
    };
    let out: Vec<f64> = (0..m).map(|i| x[i] * sc[i]).collect();
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// The normal equations (g x = r, m x m row-major) reduced to the unknowns `keep` by eliminating the others
/// (Schur complement: G_kk - G_ke G_ee^-1 G_ek, r_k - G_ke G_ee^-1 r_e): the system of the kept parameters
/// with the eliminated ones at their least-squares values.
fn eliminate(g: &[f64], r: &[f64], m: usize, keep: &[usize]) -> Option<(Vec<f64>, Vec<f64>)> {
    let drop: Vec<usize> = (0..m).filter(|i| !keep.contains(i)).collect();
    let (mk, me) = (keep.len(), drop.len());
    let mut gk: Vec<f64> = (0..mk * mk)
        .map(|q| g[keep[q / mk] * m + keep[q % mk]])
        .collect();
    let mut rk: Vec<f64> = keep.iter().map(|&i| r[i]).collect();
    if me == 0 {
        return Some((gk, rk));
    }
    let gee: Vec<f64> = (0..me * me)
        .map(|q| g[drop[q / me] * m + drop[q % me]])
        .collect();
    for j in 0..=mk {
        // column j of G_ek (j == mk: r_e)
        let rhs: Vec<f64> = drop
            .iter()
            .map(|&q| if j < mk { g[q * m + keep[j]] } else { r[q] })
            .collect();
        let sol = solve_spd(&gee, &rhs, me)?;
        for i in 0..mk {
            let v: f64 = (0..me).map(|q| g[keep[i] * m + drop[q]] * sol[q]).sum();
            if j < mk {
                gk[i * mk + j] -= v;
            } else {
                rk[i] -= v;
            }
        }
    }
    Some((gk, rk))
}

/// Most simulations one cost evaluation repeats to settle its numerator ([`Problem::evaluate`]).
const REFINE_PASSES: usize = 4;

/// The record and what stays fixed during one fit.
struct Problem<'a> {
    u: &'a [f64],
    y: &'a [f64],
    dt: f64,
    omega0: f64,
    hold: Hold,
    initial: bool,
    fit_delay: bool,
    nz: usize,
}

/// One evaluation point: parameters, delay, and the cost with the initial condition `p` that minimises it.
#[derive(Clone)]
struct Point {
    params: Params,
    delay: f64,
    cost: f64,
    p: Vec<f64>,
}

impl Problem<'_> {
    /// The input delayed by `delay` (s), read a sample at a time by the passes.
    fn input(&self, delay: f64) -> DelayedView<'_> {
        DelayedView::new(self.u, self.dt, delay)
    }

    /// The cost at (params, delay) with the numerator and the initial condition at their least-squares values
    /// (the point's `params` carry that numerator): simulate B/A and the free responses, project the error on
    /// the numerator's regressors and the free responses. None outside the feasible set (see [`feasible`]).
    fn evaluate(&self, params: Params, delay: f64) -> Option<Point> {
        let nyquist = std::f64::consts::PI / (self.dt * self.omega0);
        if !params.poles().iter().all(|p| feasible(*p, nyquist)) {
            return None;
        }
        let n = params.n_den();
        let dts = self.dt * self.omega0;
        let mut ac = vec![0.0; n * n];
        put_companion(&mut ac, n, 0, 0, &params.den_poly()[..n]);
        let mut bv = vec![0.0; n];
        bv[n - 1] = 1.0;
        let (phi, ga, gb) = discretize_ss(&ac, &bv, dts, self.hold)?;
        let u = self.input(delay);
        let nb = self.nz + 1;
        let nl = nb + if self.initial { n } else { 0 };
        // Variable projection: the numerator and the initial condition enter y_hat linearly, so each point
        // takes their least-squares values, as a correction of the numerator it was given. The cost comes by
        // subtraction (|e|^2 - correction), which loses precision when the correction is not small against
        // it: then the pass repeats from the corrected numerator (iterative refinement), and a point whose
        // correction does not settle is rejected.
        let mut params = params;
        let mut p = vec![0.0; n];
        let mut solved = None;
        for _ in 0..REFINE_PASSES {
            let m = Companion::new(&params);
            let (ee, mut gll, gle) = crate::linalg::vectorised(
                #[inline(always)]
                || {
                    by_order!(n, |nc| simulation_pass(
                        nc,
                        &m,
                        &phi,
                        &ga,
                        &gb,
                        &u,
                        self.y,
                        nb,
                        self.initial,
                        &p
                    ))
                },
            );
            if !ee.is_finite() {
                return None;
            }
            for i in 0..nl {
                for j in 0..i {
                    gll[i * nl + j] = gll[j * nl + i];
                }
            }
            let sol = solve_spd(&gll, &gle, nl)?;
            let cost = (ee - dot(&sol, &gle)).max(0.0);
            for (b, d) in params.b.iter_mut().zip(&sol[..nb]) {
                *b += d;
            }
            for (q, d) in p.iter_mut().zip(&sol[nb..]) {
                *q += d;
            }
            if ee <= 2.0 * cost {
                solved = Some(cost);
                break;
            }
        }
        let cost = solved?;
        cost.is_finite().then_some(Point {
            params,
            delay,
            cost,
            p,
        })
    }

    /// Number of parameters in the optimisation: denominator, numerator, delay.
    fn n_theta(&self, n: usize) -> usize {
        n + self.nz + 1 + usize::from(self.fit_delay)
    }

    /// Gauss-Newton matrix and gradient at `pt` in the optimisation parameters (initial condition projected
    /// out): (G = J'(I - P_H)J, g = J'r, cost) with J = d y_hat / d theta and r = y - y_hat.
    fn normal(&self, pt: &Point) -> Option<(Vec<f64>, Vec<f64>, f64)> {
        let m = Companion::new(&pt.params);
        let n = m.n;
        let nb = self.nz + 1;
        let nd = usize::from(self.fit_delay);
        let nh = if self.initial { n } else { 0 };
        let mt = n + nb + nd;
        let mm = mt + nh;
        // Augmented continuous system [x; h; z] (3n states), input u.
        let s = 3 * n;
        let mut a = vec![0.0; s * s];
        put_companion(&mut a, s, 0, 0, &m.a);
        put_companion(&mut a, s, n, n, &m.a);
        put_companion(&mut a, s, 2 * n, 2 * n, &m.a);
        // The free responses enter scaled by ps (their initial state is ps instead of 1) so the coupling
        // p / ps stays of order one: a large initial condition must not look like a fast system to expm.
        let ps = pt.p.iter().fold(1.0f64, |acc, v| acc.max(v.abs()));
        for j in 0..n {
            a[(3 * n - 1) * s + j] += m.c[j];
            a[(3 * n - 1) * s + n + j] += pt.p[j] / ps;
        }
        let mut bv = vec![0.0; s];
        bv[n - 1] = 1.0;
        bv[3 * n - 1] = m.d;
        let dts = self.dt * self.omega0;
        let (phi, ga, gb) = discretize_ss(&a, &bv, dts, self.hold)?;
        // Blocks of phi: x and h evolve alone, z takes x, h and itself.
        let blk = |r: usize, c: usize| -> Vec<f64> {
            let mut v = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    v[i * n + j] = phi[(r + i) * s + c + j];
                }
            }
            v
        };
        let (pxx, pzx, pzh, pzz) = (blk(0, 0), blk(2 * n, 0), blk(2 * n, n), blk(2 * n, 2 * n));
        let (gax, gbx) = (&ga[..n], &gb[..n]);
        let (gaz, gbz) = (&ga[2 * n..], &gb[2 * n..]);
        let u = self.input(pt.delay);
        let blocks = SensBlocks {
            pxx: &pxx,
            pzx: &pzx,
            pzh: &pzh,
            pzz: &pzz,
            gax,
            gbx,
            gaz,
            gbz,
        };
        // Inside the vectorised frame each arm inlines the kernel with a constant order (unrolled state loops).
        let (mut gram, grad, cost) = crate::linalg::vectorised(
            #[inline(always)]
            || {
                by_order!(n, |nc| sensitivity_pass(
                    nc, &m, &pt.p, ps, &blocks, &u, self.y, nb, nd, nh
                ))
            },
        );
        for i in 0..mm {
            for j in 0..i {
                gram[i * mm + j] = gram[j * mm + i];
            }
        }
        if !cost.is_finite() || !gram.iter().all(|v| v.is_finite()) {
            return None;
        }
        // Project the initial condition out: G_TT - G_TH G_HH^-1 G_HT, g_T - G_TH G_HH^-1 g_H.
        let keep: Vec<usize> = (0..mt).collect();
        let (gr, gg) = eliminate(&gram, &grad, mm, &keep)?;
        // Chain rule from the polynomial coefficients a to the stable parameters.
        let ta = den_jacobian(&pt.params);
        let mut tfull = vec![0.0; mt * mt];
        for i in 0..n {
            for j in 0..n {
                tfull[i * mt + j] = ta[i * n + j];
            }
        }
        for i in n..mt {
            tfull[i * mt + i] = 1.0;
        }
        let mut tmp = vec![0.0; mt * mt];
        for i in 0..mt {
            for j in 0..mt {
                tmp[i * mt + j] = (0..mt).map(|q| gr[i * mt + q] * tfull[q * mt + j]).sum();
            }
        }
        let mut g_theta = vec![0.0; mt * mt];
        for i in 0..mt {
            for j in 0..mt {
                g_theta[i * mt + j] = (0..mt).map(|q| tfull[q * mt + i] * tmp[q * mt + j]).sum();
            }
        }
        let grad_theta: Vec<f64> = (0..mt)
            .map(|j| (0..mt).map(|q| tfull[q * mt + j] * gg[q]).sum())
            .collect();
        Some((g_theta, grad_theta, cost))
    }
}

/// One simulation of the model (x+ = phi x + ga u_k + gb u_{k+1}, y_hat = c x + d u) on the record:
/// (|e|^2, upper triangle of L'L, L'e) with e = y - y_hat - H p0 and L the columns of the linear parameters:
/// the numerator's regressors s^j/A [u] (`nb` of them: the companion states, and u - a.x for a proper model),
/// then, while `initial` and until they decay to rounding level, the free responses H of the companion form
/// from the unit initial states (`p0` the initial condition the error is taken with). `n` is a constant after
/// inlining.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn simulation_pass(
    n: usize,
    m: &Companion,
    phi: &[f64],
    ga: &[f64],
    gb: &[f64],
    u: &DelayedView,
    y: &[f64],
    nb: usize,
    initial: bool,
    p0: &[f64],
) -> (f64, Vec<f64>, Vec<f64>) {
    let nn = y.len().min(u.n_samples());
    let nh = if initial { n } else { 0 };
    let nl = nb + nh;
    if n > MAX_STATES || nb > n + 1 {
        return (f64::NAN, vec![0.0; nl * nl], vec![0.0; nl]);
    }
    // States on the stack (with a constant order: in registers), not on the heap.
    let mut x = [0.0; MAX_STATES];
    let mut xn = [0.0; MAX_STATES];
    let mut h = [0.0; MAX_STATES];
    h[n - 1] = 1.0;
    let mut hn = [0.0; MAX_STATES];
    // The model on the stack too: nothing the loop stores can alias it, so it stays in registers.
    let (phi, ga, gb, c, ma, p0) = (
        on_stack::<{ MAX_STATES * MAX_STATES }>(phi),
        on_stack::<MAX_STATES>(ga),
        on_stack::<MAX_STATES>(gb),
        on_stack::<MAX_STATES>(&m.c),
        on_stack::<MAX_STATES>(&m.a),
        on_stack::<MAX_STATES>(&p0[..p0.len().min(n)]),
    );
    let mut acc = GramBlocks::new(nl, nl);
    let mut ee = 0.0;
    let mut h_live = initial;
    let mut uk = if nn > 0 { u.at(0) } else { 0.0 };
    for k in 0..nn {
        let free = if h_live { dot_n(&p0, &h, n) } else { 0.0 };
        let e = y[k] - dot_n(&c, &x, n) - m.d * uk - free;
        ee += e * e;
        for j in 0..nb {
            acc.set(j, if j < n { x[j] } else { uk - dot_n(&ma, &x, n) });
        }
        // The free responses' columns, while this block counts them.
        if acc.counts(nb) {
            for i in 0..nh {
                acc.set(nb + i, if h_live { h[i] } else { 0.0 });
            }
        }
        acc.end_sample(e, k + 1 == nn, if h_live { nl } else { nb });
        if h_live {
            matvec_n(&phi, &h, &mut hn, n);
            std::mem::swap(&mut h, &mut hn);
            // A free response that has decayed to rounding level contributes nothing more.
            if k % 32 == 0 && h.iter().map(|v| v.abs()).sum::<f64>() < 1e-17 {
                h_live = false;
            }
        }
        if k + 1 < nn {
            matvec_n(&phi, &x, &mut xn, n);
            let u1 = u.at(k + 1);
            for i in 0..n {
                xn[i] += ga[i] * uk + gb[i] * u1;
            }
            std::mem::swap(&mut x, &mut xn);
            uk = u1;
        }
    }
    let (gll, gle) = acc.finish();
    (ee, gll, gle)
}

/// `v` copied into a zero-padded stack array of `M` entries (`v` holds at most `M`).
#[inline(always)]
fn on_stack<const M: usize>(v: &[f64]) -> [f64; M] {
    let mut a = [0.0; M];
    a[..v.len()].copy_from_slice(v);
    a
}

/// The blocks of the augmented discretisation the sensitivity pass needs (n x n row-major): x and h evolve
/// by `pxx`, z takes x (`pzx`), h (`pzh`) and itself (`pzz`); `ga*`/`gb*` are the hold's input vectors.
struct SensBlocks<'a> {
    pxx: &'a [f64],
    pzx: &'a [f64],
    pzh: &'a [f64],
    pzz: &'a [f64],
    gax: &'a [f64],
    gbx: &'a [f64],
    gaz: &'a [f64],
    gbz: &'a [f64],
}

/// Samples per block of the Gram accumulation ([`GramBlocks`]): the columns of a block are stored and their dot
/// products formed over contiguous samples (vectorised), instead of a rank-one update per sample.
const GRAM_BLOCK: usize = 64;

/// Most model states the passes hold (the frequency-domain fits admit up to 12 poles).
const MAX_STATES: usize = 12;

#[inline(always)]
fn dot_n(a: &[f64], b: &[f64], n: usize) -> f64 {
    let mut acc = 0.0;
    for i in 0..n {
        acc += a[i] * b[i];
    }
    acc
}

/// y <- phi x for the n x n row-major `phi` (n a constant after inlining).
#[inline(always)]
fn matvec_n(phi: &[f64], x: &[f64], y: &mut [f64], n: usize) {
    for i in 0..n {
        y[i] = dot_n(&phi[i * n..i * n + n], x, n);
    }
}

/// Upper triangle of the Gram matrix and the gradient from one block of `len` samples of the `live`
/// Jacobian columns (`cols` holds column i at i * GRAM_BLOCK).
#[inline(always)]
fn flush_block(
    cols: &[f64],
    r: &[f64],
    len: usize,
    live: usize,
    mm: usize,
    gram: &mut [f64],
    grad: &mut [f64],
) {
    let rb = &r[..len];
    for i in 0..live {
        let ci = &cols[i * GRAM_BLOCK..i * GRAM_BLOCK + len];
        grad[i] += dot4(ci, rb);
        for j in i..live {
            gram[i * mm + j] += dot4(ci, &cols[j * GRAM_BLOCK..j * GRAM_BLOCK + len]);
        }
    }
}

/// The Gram matrix (upper triangle) and gradient of a pass's `width` columns against its residual, accumulated
/// by blocks ([`flush_block`]): the pass sets each column's value and ends each sample with its residual. The
/// first `live` columns of a block count (the free responses' columns stop once they have decayed).
struct GramBlocks {
    width: usize,
    cols: Vec<f64>,
    r: Vec<f64>,
    kb: usize,
    live: usize,
    gram: Vec<f64>,
    grad: Vec<f64>,
}

impl GramBlocks {
    fn new(width: usize, live: usize) -> Self {
        GramBlocks {
            width,
            cols: vec![0.0; width * GRAM_BLOCK],
            r: vec![0.0; GRAM_BLOCK],
            kb: 0,
            live,
            gram: vec![0.0; width * width],
            grad: vec![0.0; width],
        }
    }

    /// Whether the current block counts column `col` (a column it does not count need not be set).
    #[inline(always)]
    fn counts(&self, col: usize) -> bool {
        col < self.live
    }

    #[inline(always)]
    fn set(&mut self, col: usize, v: f64) {
        self.cols[col * GRAM_BLOCK + self.kb] = v;
    }

    /// Ends a sample with residual `r`: a full block (or the `last` sample) is flushed, and the next block
    /// counts `live_next` columns.
    #[inline(always)]
    fn end_sample(&mut self, r: f64, last: bool, live_next: usize) {
        self.r[self.kb] = r;
        self.kb += 1;
        if self.kb == GRAM_BLOCK || last {
            let (len, live, w) = (self.kb, self.live, self.width);
            flush_block(
                &self.cols,
                &self.r,
                len,
                live,
                w,
                &mut self.gram,
                &mut self.grad,
            );
            self.kb = 0;
            self.live = live_next;
        }
    }

    fn finish(self) -> (Vec<f64>, Vec<f64>) {
        (self.gram, self.grad)
    }
}

/// One pass over the record with the sensitivity equations: (upper-triangular Gram matrix J'J of the model
/// and nuisance columns, J'r, cost), columns [-z (n), x_j for the nb numerator coefficients, the delay (nd),
/// the free responses (nh)]. `n` is the model order; the caller passes it as a constant. The delay column is
/// B/A [du], du the derivative of the delayed input `u` with respect to the delay in samples
/// ([`DelayedView::derivative_at`]), simulated by its own copy `w` of the model states.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sensitivity_pass(
    n: usize,
    m: &Companion,
    p: &[f64],
    ps: f64,
    bl: &SensBlocks,
    u: &DelayedView,
    y: &[f64],
    nb: usize,
    nd: usize,
    nh: usize,
) -> (Vec<f64>, Vec<f64>, f64) {
    let mt = n + nb + nd;
    let mm = mt + nh;
    let nn = y.len().min(u.n_samples());
    if n > MAX_STATES {
        return (vec![f64::NAN; mm * mm], vec![f64::NAN; mm], f64::NAN);
    }
    let mut pc = [0.0; MAX_STATES];
    for (q, v) in pc.iter_mut().zip(p) {
        *q = v / ps;
    }
    // States on the stack (with a constant order: in registers), not on the heap.
    let mut x = [0.0; MAX_STATES];
    let mut h = [0.0; MAX_STATES];
    h[n - 1] = ps;
    let mut z = [0.0; MAX_STATES];
    let mut w = [0.0; MAX_STATES];
    let (mut t1, mut t2, mut t3) = ([0.0; MAX_STATES], [0.0; MAX_STATES], [0.0; MAX_STATES]);
    // The model on the stack too: nothing the loop stores can alias it.
    const MM: usize = MAX_STATES * MAX_STATES;
    let (pxx, pzx, pzh, pzz) = (
        on_stack::<MM>(bl.pxx),
        on_stack::<MM>(bl.pzx),
        on_stack::<MM>(bl.pzh),
        on_stack::<MM>(bl.pzz),
    );
    let (gax, gbx, gaz, gbz) = (
        on_stack::<MAX_STATES>(bl.gax),
        on_stack::<MAX_STATES>(bl.gbx),
        on_stack::<MAX_STATES>(bl.gaz),
        on_stack::<MAX_STATES>(bl.gbz),
    );
    let (ma, mc) = (on_stack::<MAX_STATES>(&m.a), on_stack::<MAX_STATES>(&m.c));
    let mut cost = 0.0;
    let mut h_live = nh > 0;
    let mut acc = GramBlocks::new(mm, if h_live { mm } else { mt });
    // The input and, with the delay estimated, its delay derivative, each read once per sample.
    let (mut uk, mut duk) = if nn > 0 {
        (u.at(0), u.derivative_at(0))
    } else {
        (0.0, 0.0)
    };
    for k in 0..nn {
        let yf = dot_n(&mc, &x, n) + m.d * uk;
        let yh = if h_live { dot_n(&pc, &h, n) } else { 0.0 };
        let r = y[k] - yf - yh;
        cost += r * r;
        // s^n/A [u] = u - a.x (the last companion derivative).
        let xn_top = uk - dot_n(&ma, &x, n);
        for i in 0..n {
            acc.set(i, -z[i]);
        }
        for j in 0..nb {
            acc.set(n + j, if j < n { x[j] } else { xn_top });
        }
        if nd == 1 {
            acc.set(mt - 1, dot_n(&mc, &w, n) + m.d * duk);
        }
        if acc.counts(mt) {
            for i in 0..nh {
                acc.set(mt + i, if h_live { h[i] } else { 0.0 });
            }
        }
        acc.end_sample(r, k + 1 == nn, if h_live { mm } else { mt });
        if k + 1 < nn {
            let u1 = u.at(k + 1);
            // z first: it reads the old x and h.
            matvec_n(&pzz, &z, &mut t1, n);
            matvec_n(&pzx, &x, &mut t2, n);
            for i in 0..n {
                t1[i] += t2[i] + gaz[i] * uk + gbz[i] * u1;
            }
            if h_live {
                matvec_n(&pzh, &h, &mut t2, n);
                for i in 0..n {
                    t1[i] += t2[i];
                }
            }
            std::mem::swap(&mut z, &mut t1);
            matvec_n(&pxx, &x, &mut t3, n);
            for i in 0..n {
                t3[i] += gax[i] * uk + gbx[i] * u1;
            }
            std::mem::swap(&mut x, &mut t3);
            if nd == 1 {
                matvec_n(&pxx, &w, &mut t3, n);
                let du1 = u.derivative_at(k + 1);
                for i in 0..n {
                    t3[i] += gax[i] * duk + gbx[i] * du1;
                }
                std::mem::swap(&mut w, &mut t3);
                duk = du1;
            }
            if h_live {
                matvec_n(&pxx, &h, &mut t2, n);
                std::mem::swap(&mut h, &mut t2);
                // A free response that has decayed to rounding level contributes nothing more.
                if k % 32 == 0 && h.iter().map(|v| v.abs()).sum::<f64>() < 1e-17 * ps {
                    h_live = false;
                }
            }
            uk = u1;
        }
    }
    let (gram, grad) = acc.finish();
    (gram, grad, cost)
}

/// A pole the fit may use: an oscillation faster than the Nyquist frequency `nyquist` aliases onto the band
/// (the fit would spend it on noise), so complex poles keep |Im p| below it; a real pole only needs to stay
/// within what the discretisation resolves (100 x Nyquist: beyond, it is a plain gain).
fn feasible(p: C, nyquist: f64) -> bool {
    if p.im != 0.0 {
        p.im.abs() < nyquist
    } else {
        -p.re < 100.0 * nyquist
    }
}

/// `fit` with poles outside the feasible set pulled inside it (a start, not an estimate).
fn pulled_inside(fit: &TfFit, nyquist: f64) -> TfFit {
    let mut f = fit.clone();
    for p in f.poles.iter_mut() {
        if !feasible(*p, nyquist) {
            *p = if p.im != 0.0 {
                C::new(p.re.max(-0.9 * nyquist), 0.9 * nyquist * p.im.signum())
            } else {
                C::new(-90.0 * nyquist, 0.0)
            };
        }
    }
    f
}

/// d a_i / d theta_j (n x n row-major): the denominator's ascending coefficients (monic term dropped) against
/// the stable parameters in `Params::to_vec` order.
fn den_jacobian(p: &Params) -> Vec<f64> {
    let mut factors: Vec<Vec<f64>> = p
        .quads
        .iter()
        .map(|&(a, b)| vec![b.exp(), a.exp(), 1.0])
        .collect();
    if let Some(r) = p.real {
        factors.push(vec![r.exp(), 1.0]);
    }
    let n = p.n_den();
    let mul = |x: &[f64], y: &[f64]| {
        let mut r = vec![0.0; x.len() + y.len() - 1];
        for (i, a) in x.iter().enumerate() {
            for (j, b) in y.iter().enumerate() {
                r[i + j] += a * b;
            }
        }
        r
    };
    let others = |f: usize| {
        let mut q = vec![1.0];
        for (g, fac) in factors.iter().enumerate() {
            if g != f {
                q = mul(&q, fac);
            }
        }
        q
    };
    let mut out = vec![0.0; n * n];
    let mut col = 0;
    for (f, fac) in factors.iter().enumerate() {
        let rest = others(f);
        // Derivative polynomials of this factor: e^a s and e^b for a quadratic, e^c for a real factor.
        let derivs: Vec<Vec<f64>> = if fac.len() == 3 {
            vec![vec![0.0, fac[1]], vec![fac[0]]]
        } else {
            vec![vec![fac[0]]]
        };
        for d in derivs {
            let poly = mul(&rest, &d);
            for (i, v) in poly.iter().enumerate().take(n) {
                out[i * n + col] = *v;
            }
            col += 1;
        }
    }
    out
}

/// Poles (scaled) and their derivatives against the denominator parameters, in `Params::poles` order.
fn pole_gradients(p: &Params) -> Vec<(C, Vec<C>)> {
    let n = p.n_den();
    let poles = p.poles();
    let mut out = Vec::with_capacity(n);
    let mut k = 0;
    for (q, &(a, b)) in p.quads.iter().enumerate() {
        let (c1, c0) = (a.exp(), b.exp());
        for _ in 0..2 {
            let r = poles[k];
            let den = r * 2.0 + c1;
            let mut g = vec![C::new(0.0, 0.0); n];
            // r^2 + c1 r + c0 = 0  =>  dr = -(r dc1 + dc0) / (2 r + c1), with dc = c dtheta.
            g[2 * q] = -(r * c1) / den;
            g[2 * q + 1] = -C::new(c0, 0.0) / den;
            out.push((r, g));
            k += 1;
        }
    }
    if p.real.is_some() {
        let r = poles[k];
        let mut g = vec![C::new(0.0, 0.0); n];
        g[n - 1] = r;
        out.push((r, g));
    }
    out
}

/// Standard deviations of the real and imaginary part of a complex quantity with gradient `g` against
/// parameters of covariance `cov` (m x m row-major).
fn complex_std(g: &[(usize, C)], cov: &[f64], m: usize) -> C {
    let (mut vr, mut vi) = (0.0, 0.0);
    for &(i, gi) in g {
        for &(j, gj) in g {
            vr += gi.re * cov[i * m + j] * gj.re;
            vi += gi.im * cov[i * m + j] * gj.im;
        }
    }
    C::new(vr.max(0.0).sqrt(), vi.max(0.0).sqrt())
}

/// The uncertainty of a least-squares estimate in the stable parametrisation `params` (scaled by `omega0`):
/// covariance = sse / (N - d) x G^-1 with G = J'J (`n_theta` x `n_theta`, the model parameters in
/// `Params::to_vec` order, then the delay in samples of `delay_dt` s when it was estimated), propagated to the
/// DC gain, poles and zeros to first order. Output-error fits pass their simulation-error Jacobian (N samples),
/// frequency-domain fits their weighted-response Jacobian (N = 2 x frequencies: real and imaginary parts).
pub(crate) fn parameter_uncertainty(
    params: &Params,
    omega0: f64,
    g_theta: &[f64],
    sse: f64,
    n_samples: usize,
    delay_dt: Option<f64>,
    time_domain: bool,
) -> Uncertainty {
    let n = params.n_den();
    let mt = params.b.len() + n + usize::from(delay_dt.is_some());
    let dof = n_samples.saturating_sub(mt).max(1);
    let s2 = sse / dof as f64;
    // Covariance = s2 (J'J)^-1, column by column.
    let mut cov = vec![f64::NAN; mt * mt];
    for j in 0..mt {
        let mut e = vec![0.0; mt];
        e[j] = 1.0;
        if let Some(c) = solve_spd(g_theta, &e, mt) {
            for i in 0..mt {
                cov[i * mt + j] = s2 * c[i];
            }
        }
    }
    let w0 = omega0;
    let pole_std: Vec<C> = pole_gradients(params)
        .iter()
        .map(|(_, g)| {
            let gi: Vec<(usize, C)> = g.iter().enumerate().map(|(i, v)| (i, v * w0)).collect();
            complex_std(&gi, &cov, mt)
        })
        .collect();
    let b = &params.b;
    let zero_std: Vec<C> = roots_ascending(b)
        .iter()
        .map(|&zr| {
            // B(z) = 0  =>  dz/db_j = -z^j / B'(z).
            let dbz: C = (1..b.len())
                .map(|j| zr.powi(j as i32 - 1) * (j as f64 * b[j]))
                .sum();
            let gi: Vec<(usize, C)> = (0..b.len())
                .map(|j| (n + j, -(zr.powi(j as i32)) / dbz * w0))
                .collect();
            complex_std(&gi, &cov, mt)
        })
        .collect();
    // DC gain b_0 / a_0: a_0 is the product of the constant terms e^b (and e^c).
    let a0 = params.den_poly()[0];
    let dc = b[0] / a0;
    let mut gdc: Vec<(usize, C)> = vec![(n, C::new(1.0 / a0, 0.0))];
    for q in 0..params.quads.len() {
        gdc.push((2 * q + 1, C::new(-dc, 0.0)));
    }
    if params.real.is_some() {
        gdc.push((n - 1, C::new(-dc, 0.0)));
    }
    let dc_gain_std = complex_std(&gdc, &cov, mt).re;
    let delay_std = match delay_dt {
        Some(dt) => cov[(mt - 1) * mt + mt - 1].max(0.0).sqrt() * dt,
        None => f64::NAN,
    };
    Uncertainty {
        time_domain,
        n_samples,
        sse,
        n_params: mt,
        noise_variance: s2,
        dc_gain_std,
        pole_std,
        zero_std,
        delay_std,
    }
}

fn geometric_mean_magnitude(poles: &[C]) -> f64 {
    if poles.is_empty() {
        return 1.0;
    }
    let s: f64 = poles.iter().map(|p| p.norm().max(1e-9).ln()).sum();
    (s / poles.len() as f64).exp()
}

/// Fits the structure of `starts[0]` to the record `u` -> `y` (sample time `dt`, s) by output error from
/// the best of `starts` (fits of this structure, e.g. the frequency-domain fit and neighbouring structures'
/// optima extended to it); returns the fit with its `uncertainty`, `cost` the residual sum of squares.
/// With `opts.decimate` > 1 the optimum of the decimated record is one more start (see [`OeOptions`]); the
/// result is always the whole record's optimum, `lm_iterations` counting both stages.
pub fn fit_output_error(
    starts: &[TfFit],
    u: &[f64],
    y: &[f64],
    dt: f64,
    sim: &SimOptions,
    opts: &OeOptions,
) -> Result<TfFit> {
    let d = opts.decimate.max(1);
    // The coarse stage only pays when the decimated record still holds many samples per parameter.
    if d == 1 || y.len() / d < COARSE_MIN_SAMPLES || u.len() != y.len() {
        if y.len() > SHORT_RECORD || starts.len() < 2 {
            return lm_fit(starts, u, y, dt, sim, opts);
        }
        // A short record costs little per start, and its starts' basins are ranked by their optima, not by
        // where they begin: every start (of the first one's structure, as `lm_fit` takes them) converges and
        // the best optimum wins.
        let (np, nz) = (starts[0].n_poles, starts[0].n_zeros);
        let mut best: Option<Result<TfFit>> = None;
        for st in starts.iter().filter(|s| s.n_poles == np && s.n_zeros == nz) {
            let f = lm_fit(std::slice::from_ref(st), u, y, dt, sim, opts);
            let better = match (&f, &best) {
                // Any success over a failure; among failures the last one reports.
                (_, None) | (_, Some(Err(_))) => true,
                (Ok(f), Some(Ok(b))) => f.cost < b.cost,
                (Err(_), Some(Ok(_))) => false,
            };
            if better {
                best = Some(f);
            }
        }
        return best.unwrap_or_else(|| lm_fit(starts, u, y, dt, sim, opts));
    }
    // Block means of `d` samples: the same averaging of input and output commutes with the model, keeps the
    // band's information (the mean of white noise over a block is white, with 1/d of the variance) and
    // smooths the input the first-order hold interpolates.
    let means = |v: &[f64]| -> Vec<f64> {
        v.chunks_exact(d)
            .map(|c| c.iter().sum::<f64>() / d as f64)
            .collect()
    };
    let (ud, yd) = (means(u), means(y));
    let ud = hold_corrected(&ud, d).unwrap_or(ud);
    let coarse = OeOptions {
        decimate: 1,
        max_iter: opts.max_iter.min(COARSE_MAX_ITER),
        ..*opts
    };
    // The starts compete on the block means; the whole record continues from the winner's optimum (all
    // the starts again only if the coarse stage failed).
    let (mut f, coarse_it) = match lm_fit(starts, &ud, &yd, dt * d as f64, sim, &coarse) {
        // Converged or not, the coarse optimum is the start (the whole record's criteria decide).
        Ok(c) => {
            let it = c.lm_iterations;
            let refine = OeOptions {
                cost_steps: 1,
                ..*opts
            };
            (
                lm_fit(std::slice::from_ref(&c), u, y, dt, sim, &refine)?,
                it,
            )
        }
        Err(_) => (lm_fit(starts, u, y, dt, sim, opts)?, 0),
    };
    f.lm_iterations += coarse_it;
    Ok(f)
}

/// The block means `v` (blocks of `d` samples) corrected for the coarser hold: the first-order hold of the
/// block means passes sinc^2(f T) of the band (T = d dt) where the whole record's hold passes sinc^2(f dt), so
/// the symmetric five-tap filter matching sinc^2(f dt) / sinc^2(f T) to O(f^6) makes the decimated problem's
/// optimum the whole record's to that order. None when `v` is too short to filter.
fn hold_corrected(v: &[f64], d: usize) -> Option<Vec<f64>> {
    if v.len() < 5 {
        return None;
    }
    let q = 1.0 / (d * d) as f64;
    // The ratio's Taylor coefficients in (pi f T)^2 (r2, r4), then the taps whose response matches them.
    let r2 = (1.0 - q) / 3.0;
    let r4 = 1.0 / 15.0 - q / 9.0 + 2.0 * q * q / 45.0;
    let c2 = (3.0 * r4 + r2) / 48.0;
    let c1 = -(r2 + 16.0 * c2) / 4.0;
    let c0 = 1.0 - 2.0 * c1 - 2.0 * c2;
    let mut out = v.to_vec();
    for k in 2..v.len() - 2 {
        out[k] = c0 * v[k] + c1 * (v[k - 1] + v[k + 1]) + c2 * (v[k - 2] + v[k + 2]);
    }
    Some(out)
}

/// Margin of the retry rule of [`lm_fit`]: a retry is evaluated once its step differs from the rejected one by
/// a tenth of what could turn the rejection into a decrease.
const SKIP_SAFETY: f64 = 10.0;

/// |a - b| / |b| in the metric of the Gauss-Newton matrix's diagonal (`g`, m x m row-major).
fn scaled_change(a: &[f64], b: &[f64], g: &[f64], m: usize) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..m {
        let d = g[i * m + i].max(1e-12);
        num += d * (a[i] - b[i]).powi(2);
        den += d * b[i] * b[i];
    }
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        f64::INFINITY
    }
}

/// Accepted steps the stall criterion of [`OeOptions`] sums over.
const STALL_STEPS: usize = 3;

/// Iteration cap of the coarse stage (a start for the whole record, not an estimate).
const COARSE_MAX_ITER: usize = 40;

/// Longest record on which [`fit_output_error`] converges every start (samples).
const SHORT_RECORD: usize = 8000;

/// Fewest samples of a decimated record for the coarse stage of [`fit_output_error`].
const COARSE_MIN_SAMPLES: usize = 2000;

/// The best of `starts` (those of the first one's structure) on the record, with its problem: each start in
/// its own scaled variable (the geometric mean of its pole magnitudes keeps its coefficients of order one).
fn best_start<'a>(
    starts: &[TfFit],
    u: &'a [f64],
    y: &'a [f64],
    dt: f64,
    sim: &SimOptions,
    opts: &OeOptions,
) -> Option<(Problem<'a>, Point)> {
    let (np, nz) = (starts.first()?.n_poles, starts.first()?.n_zeros);
    let nyquist = std::f64::consts::PI / dt;
    let mut best: Option<(Problem, Point)> = None;
    for st in starts.iter().filter(|s| s.n_poles == np && s.n_zeros == nz) {
        let st = pulled_inside(st, nyquist);
        let prob = Problem {
            u,
            y,
            dt,
            omega0: geometric_mean_magnitude(&st.poles),
            hold: sim.hold,
            initial: sim.estimate_initial,
            fit_delay: opts.fit_delay,
            nz,
        };
        let Some(params) = Params::from_fit(&st, prob.omega0) else {
            continue;
        };
        let delay = st.delay.clamp(0.0, MAX_DELAY);
        if let Some(pt) = prob.evaluate(params, delay) {
            if best.as_ref().map(|(_, b)| pt.cost < b.cost).unwrap_or(true) {
                best = Some((prob, pt));
            }
        }
    }
    best
}

fn lm_fit(
    starts: &[TfFit],
    u: &[f64],
    y: &[f64],
    dt: f64,
    sim: &SimOptions,
    opts: &OeOptions,
) -> Result<TfFit> {
    check_record(("u", "y"), u, y)?;
    let Some(first) = starts.first() else {
        return invalid("output-error fit needs a starting fit");
    };
    if !(dt.is_finite() && dt > 0.0) {
        return invalid(format!("dt must be positive and finite, got {dt}"));
    }
    let (np, nz) = (first.n_poles, first.n_zeros);
    if np == 0 {
        return invalid("output-error fit needs at least one pole");
    }
    if np > MAX_STATES {
        return invalid(format!(
            "output-error fit supports at most {MAX_STATES} poles, got {np}"
        ));
    }
    let need =
        np + nz + 1 + usize::from(opts.fit_delay) + if sim.estimate_initial { np } else { 0 };
    if y.len() <= need {
        return invalid(format!(
            "too few samples ({}) for {np} poles and {nz} zeros",
            y.len()
        ));
    }
    let best = best_start(starts, u, y, dt, sim, opts);
    let Some((prob, mut pt)) = best else {
        return Err(QuadError::Numerical(
            "output-error fit: no start could be simulated".into(),
        ));
    };
    let mt = prob.n_theta(np);
    // The steps move the poles and the delay only (variable projection: every point carries its numerator's
    // least-squares value); the full system serves the covariance.
    let keep: Vec<usize> = (0..np).chain(prob.fit_delay.then_some(mt - 1)).collect();
    let mr = keep.len();
    let mut mu = 1e-4;
    // Nielsen's damping update: mu follows the gain ratio of each accepted step, grows by nu (doubling) on
    // each rejection.
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut converged = false;
    let mut reason = format!("not converged: {} iterations reached", opts.max_iter);
    let mut last: Option<Vec<f64>> = None;
    let mut gains: Vec<f64> = Vec::new();
    'outer: for it in 0..=opts.max_iter {
        let Some((g_full, grad_full, _)) = prob.normal(&pt) else {
            reason = "output-error fit: the sensitivity simulation failed".into();
            break;
        };
        let Some((mut g, mut grad)) = eliminate(&g_full, &grad_full, mt, &keep) else {
            reason = "output-error fit: the numerator is not determined by the record".into();
            break;
        };
        // Kept for the covariance; the steps read it there.
        let g_full: &[f64] = last.insert(g_full);
        let theta0 = {
            let mut v = pt.params.to_vec();
            v.truncate(np);
            if prob.fit_delay {
                v.push(pt.delay / dt);
            }
            v
        };
        if prob.fit_delay {
            // Projected step: a delay at a bound whose descent direction points outward is held there.
            let k = mr - 1;
            let d = pt.delay;
            if (d <= 0.0 && grad[k] < 0.0) || (d >= MAX_DELAY && grad[k] > 0.0) {
                for j in 0..mr {
                    g[k * mr + j] = 0.0;
                    g[j * mr + k] = 0.0;
                }
                g[k * mr + k] = 1.0;
                grad[k] = 0.0;
            }
        }
        // Gradient criterion: the Gauss-Newton decrease still available, relative to the cost.
        let decrement = solve_spd(&g, &grad, mr)
            .map(|d| dot(&d, &grad))
            .unwrap_or(f64::INFINITY);
        let variance = pt.cost.max(1e-300) / y.len() as f64;
        if decrement <= opts.grad_tol * variance {
            converged = true;
            reason = "converged (gradient criterion)".into();
            break;
        }
        if it == opts.max_iter {
            break;
        }
        iterations = it + 1;
        // The last evaluated rejected step of this iteration: the step, how far (scaled) a retry must differ
        // from it to be worth evaluating, and the sample boundary it was clamped at.
        let mut rejected: Option<(Vec<f64>, f64, Option<f64>)> = None;
        loop {
            let mut lhs = g.clone();
            for i in 0..mr {
                lhs[i * mr + i] += mu * g[i * mr + i].max(1e-12);
            }
            let Some(step) = solve_spd(&lhs, &grad, mr) else {
                mu *= 10.0;
                if mu > 1e10 {
                    break 'outer;
                }
                continue;
            };
            let mut step = step;
            let mut clamped_at = None;
            if prob.fit_delay {
                // The delayed input interpolates linearly between samples, so the cost is smooth in the delay
                // only within one sample; the Jacobian is that sample's. A step that would cross a whole-sample
                // boundary stops at it (going up: at it, where the next Jacobian is the next sample's; going
                // down: just past it), so the Gauss-Newton model holds for every step taken.
                let (s0, ds) = (theta0[mr - 1], step[mr - 1]);
                let s1 = s0 + ds;
                let target = if ds > 0.0 && s1 > s0.floor() + 1.0 {
                    Some(s0.floor() + 1.0)
                } else if ds < 0.0 && s0.fract() > 0.0 && s1 < s0.floor() {
                    Some(s0.floor() - 1e-6)
                } else {
                    None
                };
                clamped_at = target;
                if let Some(t) = target {
                    let scale = (t - s0) / ds;
                    step.iter_mut().for_each(|v| *v *= scale);
                    step[mr - 1] = t - s0;
                }
            }
            // Decrease the Gauss-Newton model predicts for this damped step: h'g + mu h'Dh.
            let pred: f64 = (0..mr)
                .map(|i| step[i] * (grad[i] + mu * g[i * mr + i].max(1e-12) * step[i]))
                .sum();
            // A step too like the one just rejected to fare differently is not evaluated (only the damping
            // grows): one within its scaled distance `tau`, or one the sample boundary clamps where it clamped
            // the rejected one (the clamp holds the delay's move, which the rise of such a step mostly is;
            // retries then wait until the damped step stays within the sample).
            let similar = rejected.as_ref().is_some_and(|(sr, tau, at)| {
                scaled_change(&step, sr, &g, mr) < *tau
                    || (clamped_at.is_some() && clamped_at == *at)
            });
            if !similar {
                let cand: Vec<f64> = theta0.iter().zip(&step).map(|(t, d)| t + d).collect();
                let mut q = pt.params.clone();
                // The numerator the step implies, the candidate's least-squares one to first order: its
                // evaluation then settles in one simulation.
                let b = implied_numerator(g_full, &grad_full, mt, &keep, &step, np, &pt.params.b);
                let full: Vec<f64> = cand[..np].iter().chain(&b).copied().collect();
                q.set_from(&full);
                let delay = if prob.fit_delay {
                    (cand[mr - 1] * dt).clamp(0.0, MAX_DELAY)
                } else {
                    pt.delay
                };
                if let Some(c) = prob.evaluate(q, delay) {
                    if c.cost < pt.cost {
                        let rho = if pred > 0.0 {
                            (pt.cost - c.cost) / pred
                        } else {
                            1.0
                        };
                        let gain = (pt.cost - c.cost) / variance;
                        pt = c;
                        mu = (mu * (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))).max(1e-9);
                        nu = 2.0;
                        gains.push(gain);
                        let span = opts.cost_steps.max(1);
                        if gains.len() >= span
                            && gains[gains.len() - span..].iter().sum::<f64>() < opts.cost_tol
                        {
                            // The covariance keeps the Gauss-Newton matrix of the previous iterate: the last
                            // step moved the cost by a small fraction of one residual variance.
                            converged = true;
                            reason = "converged (relative cost criterion)".into();
                            break 'outer;
                        }
                        if gains.len() >= STALL_STEPS
                            && gains[gains.len() - STALL_STEPS..].iter().sum::<f64>()
                                < opts.stall_tol
                        {
                            converged = true;
                            reason =
                                "converged (stalled: progress below the stall tolerance)".into();
                            break 'outer;
                        }
                        break;
                    }
                    // A retry whose step differs from this one by a scaled fraction d changes the cost by about
                    // (rise + pred) d; it can only be kept where that exceeds the rise, so a retry nearer than
                    // SKIP_SAFETY times that is not evaluated (the damping grows until the step has changed).
                    let rise = c.cost - pt.cost;
                    rejected = Some((
                        step,
                        rise / (SKIP_SAFETY * (rise + pred.max(0.0))).max(1e-300),
                        clamped_at,
                    ));
                } else {
                    rejected = None;
                }
            }
            mu *= nu;
            nu *= 2.0;
            if mu > 1e10 {
                // No step lowers the cost: a minimum to rounding level even though the decrement is not tiny.
                converged = true;
                reason = "converged (no further decrease possible)".into();
                break 'outer;
            }
        }
    }
    let g_final = match last {
        Some(g) => g,
        None => match prob.normal(&pt) {
            Some((g, _, _)) => g,
            None => vec![f64::NAN; mt * mt],
        },
    };
    let unc = parameter_uncertainty(
        &pt.params,
        prob.omega0,
        &g_final,
        pt.cost,
        y.len(),
        prob.fit_delay.then_some(dt),
        true,
    );
    let (num, den, poles, zeros) = pt.params.physical(prob.omega0);
    Ok(TfFit {
        num,
        den,
        poles,
        zeros,
        n_poles: np,
        n_zeros: nz,
        delay: pt.delay,
        cost: pt.cost,
        vf_iterations: first.vf_iterations,
        lm_iterations: iterations,
        converged,
        reason: if converged {
            format!("output error: {reason}")
        } else {
            reason
        },
        uncertainty: Some(unc),
    })
}

/// `b` (the numerator, unknowns np..np + b.len() of the m x m Gauss-Newton system g x = grad) plus the
/// change the system gives it when the unknowns `keep` move by `step`: G_bb^-1 (grad_b - G_bk step). What
/// the least-squares numerator becomes at the step, to first order (`b` unchanged where G_bb is singular).
fn implied_numerator(
    g: &[f64],
    grad: &[f64],
    m: usize,
    keep: &[usize],
    step: &[f64],
    np: usize,
    b: &[f64],
) -> Vec<f64> {
    let nb = b.len();
    let gbb: Vec<f64> = (0..nb * nb)
        .map(|q| g[(np + q / nb) * m + np + q % nb])
        .collect();
    let rhs: Vec<f64> = (0..nb)
        .map(|j| {
            let row = (np + j) * m;
            grad[np + j]
                - keep
                    .iter()
                    .zip(step)
                    .map(|(&k, s)| g[row + k] * s)
                    .sum::<f64>()
        })
        .collect();
    match solve_spd(&gbb, &rhs, nb) {
        Some(db) => b.iter().zip(&db).map(|(v, d)| v + d).collect(),
        None => b.to_vec(),
    }
}

/// Starts for the structure one real pole smaller than `fit` (n_poles = fit's - 1, same zeros): each real pole
/// r of `fit` in turn replaced by the lag it adds at low frequency, 1/|r| more delay (DC gain kept). A smaller
/// structure's delay has several basins (a slow pole and the delay trade lag), and the larger structure's optimum
/// points to the one its extra pole stands for.
pub fn reduce(fit: &TfFit, n_poles: usize, n_zeros: usize) -> Vec<TfFit> {
    if n_poles + 1 != fit.n_poles || n_zeros != fit.n_zeros || n_poles == 0 {
        return Vec::new();
    }
    let mut out = Vec::new();
    for (i, r) in fit.poles.iter().enumerate() {
        if r.im != 0.0 || r.re >= 0.0 {
            continue;
        }
        let delay = fit.delay + 1.0 / -r.re;
        if delay > MAX_DELAY {
            continue;
        }
        let mut f = fit.clone();
        f.poles.remove(i);
        f.num = fit.num.iter().map(|v| v / -r.re).collect();
        f.n_poles = n_poles;
        f.delay = delay;
        f.uncertainty = None;
        out.push(f);
    }
    out
}

/// The cost (residual sum of squares, numerator and initial condition at their least-squares values) of the
/// best of `starts` on the record, without a step: what a refit from them starts at.
pub fn start_cost(
    starts: &[TfFit],
    u: &[f64],
    y: &[f64],
    dt: f64,
    sim: &SimOptions,
    opts: &OeOptions,
) -> Option<f64> {
    best_start(starts, u, y, dt, sim, opts).map(|(_, pt)| pt.cost)
}

/// The fit of one structure more (one zero or one pole) that reproduces `fit` exactly (a zero at infinity:
/// numerator coefficient 0) or nearly (a real pole far above the others, gain kept): a start for the larger
/// structure that is as good as the smaller one's optimum.
/// `nyquist` is pi / dt of the record (rad/s). The new pole sits a decade above the others (below the Nyquist
/// frequency), or with `nested` at the fastest real pole the output-error fit admits (see `feasible`), where
/// the extended model reproduces the smaller one to within a sub-sample delay.
pub fn extend(
    fit: &TfFit,
    n_poles: usize,
    n_zeros: usize,
    nyquist: f64,
    nested: bool,
) -> Option<TfFit> {
    let mut f = fit.clone();
    if n_poles == fit.n_poles && n_zeros == fit.n_zeros + 1 {
        f.num.insert(0, 0.0);
        f.n_zeros = n_zeros;
    } else if n_poles == fit.n_poles + 1 && n_zeros == fit.n_zeros {
        let top = fit.poles.iter().map(|p| p.norm()).fold(1e-3, f64::max);
        let r = if nested {
            0.99 * 100.0 * nyquist
        } else {
            (10.0 * top).min(50.0 * nyquist).max(top * 1.01)
        };
        f.poles.push(C::new(-r, 0.0));
        f.num = f.num.iter().map(|v| v * r).collect();
        f.n_poles = n_poles;
    } else {
        return None;
    }
    f.uncertainty = None;
    Some(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ident::fitting::fit_frequency_response;
    use crate::ident::simulate::simulate_tf;

    fn chirp(n: usize, dt: f64) -> Vec<f64> {
        let t_end = n as f64 * dt;
        let k = (100.0f64).ln() / t_end;
        (0..n)
            .map(|i| {
                let t = i as f64 * dt;
                (2.0 * std::f64::consts::PI * 0.05 * ((k * t).exp() - 1.0) / k).sin()
            })
            .collect()
    }

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                // splitmix64 + Box-Muller-free sum of uniforms (an approximate normal is enough here)
                let mut acc = 0.0;
                for _ in 0..12 {
                    s = s.wrapping_add(0x9E3779B97F4A7C15);
                    let mut z = s;
                    z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
                    z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
                    z ^= z >> 31;
                    acc += (z >> 11) as f64 / (1u64 << 53) as f64;
                }
                acc - 6.0
            })
            .collect()
    }

    fn start(num: &[f64], den: &[f64], np: usize, nz: usize) -> TfFit {
        let w: Vec<f64> = (0..60).map(|i| 0.3 * 1.08f64.powi(i)).collect();
        let h: Vec<C> = w
            .iter()
            .map(|&wk| {
                let s = C::new(0.0, wk);
                let pv = |p: &[f64]| p.iter().fold(C::new(0.0, 0.0), |a, &c| a * s + c);
                // a 5 % gain error so the refinement has something to do
                pv(num) / pv(den) * 1.05
            })
            .collect();
        let wt: Vec<f64> = h.iter().map(|v| 1.0 / v.norm()).collect();
        fit_frequency_response(&w, &h, &wt, np, nz, &Default::default()).unwrap()
    }

    #[test]
    fn rejects_more_poles_than_the_passes_hold() {
        let dt = 0.01;
        let u = chirp(3000, dt);
        let y = u.clone();
        let mut st = start(&[1.0], &[1.0, 1.0], 1, 0);
        st.n_poles = MAX_STATES + 1;
        st.poles = vec![C::new(-1.0, 0.0); MAX_STATES + 1];
        let e = fit_output_error(
            std::slice::from_ref(&st),
            &u,
            &y,
            dt,
            &SimOptions::default(),
            &OeOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("at most 12 poles"), "{e}");
    }

    #[test]
    fn reaches_the_truth_from_a_biased_start_and_its_gradient_is_exact() {
        let dt = 0.002;
        let u = chirp(20000, dt);
        let (num, den) = ([380.0], [1.0, 18.0, 400.0]);
        let y0 = simulate_tf(&num, &den, 0.0, &u, dt, Hold::Foh).unwrap();
        let sd = 0.02 * (y0.iter().map(|v| v * v).sum::<f64>() / y0.len() as f64).sqrt();
        let y: Vec<f64> = y0
            .iter()
            .zip(noise(y0.len(), 1))
            .map(|(a, e)| a + sd * e)
            .collect();
        let st = start(&num, &den, 2, 0);
        let f = fit_output_error(
            std::slice::from_ref(&st),
            &u,
            &y,
            dt,
            &SimOptions::default(),
            &OeOptions::default(),
        )
        .unwrap();
        assert!(f.converged, "{}", f.reason);
        assert!((f.dc_gain() / 0.95 - 1.0).abs() < 0.01, "{}", f.dc_gain());
        let unc = f.uncertainty.as_ref().unwrap();
        assert!((unc.noise_variance / (sd * sd) - 1.0).abs() < 0.1);
        assert!(unc.dc_gain_std > 0.0 && unc.dc_gain_std < 0.01);
        // The analytic gradient against central differences of the cost at the start.
        let prob = Problem {
            u: &u,
            y: &y,
            dt,
            omega0: geometric_mean_magnitude(&st.poles),
            hold: Hold::Foh,
            initial: true,
            fit_delay: false,
            nz: 0,
        };
        // The point carries its numerator's least-squares value: along the numerator the gradient vanishes,
        // along the poles it is that of the projected cost (each evaluation re-solving the numerator).
        let p0 = Params::from_fit(&st, prob.omega0).unwrap();
        let pt = prob.evaluate(p0, 0.0).unwrap();
        let p0 = pt.params.clone();
        let (_, grad, cost) = prob.normal(&pt).unwrap();
        assert!((cost / pt.cost - 1.0).abs() < 1e-9);
        let th = p0.to_vec();
        for i in 2..th.len() {
            assert!(grad[i].abs() < 1e-9 * cost, "{i}: {}", grad[i]);
        }
        for i in 0..2 {
            let h = 1e-6;
            let c = |d: f64| {
                let mut v = th.clone();
                v[i] += d;
                let mut q = p0.clone();
                q.set_from(&v);
                prob.evaluate(q, 0.0).unwrap().cost
            };
            let fd = -(c(h) - c(-h)) / (2.0 * h) / 2.0;
            assert!(
                (fd - grad[i]).abs() < 1e-4 * grad[i].abs().max(1e-6 * cost),
                "{i}: {fd} vs {}",
                grad[i]
            );
        }
    }
    /// 3 poles, 1 zero (num, den), seen through a 13.4 ms delay on a 40 s chirp at 500 Hz.
    const DELAYED_TRUTH: ([f64; 2], [f64; 4]) = ([40.0, 380.0], [1.0, 28.0, 580.0, 4000.0]);

    /// The output-error problem of `st`'s structure (one zero) on (u, y) of [`delayed_truth_record`], with the
    /// initial condition and the delay estimated.
    fn delay_problem<'a>(u: &'a [f64], y: &'a [f64], st: &TfFit) -> Problem<'a> {
        Problem {
            u,
            y,
            dt: 0.002,
            omega0: geometric_mean_magnitude(&st.poles),
            hold: Hold::Foh,
            initial: true,
            fit_delay: true,
            nz: st.n_zeros,
        }
    }

    /// (u, y) of [`DELAYED_TRUTH`] with 1 % noise of seed `seed`.
    fn delayed_truth_record(seed: u64) -> (Vec<f64>, Vec<f64>) {
        let dt = 0.002;
        let u = chirp(20000, dt);
        let (num, den) = DELAYED_TRUTH;
        let ud = crate::ident::simulate::delayed(&u, dt, 0.0134);
        let y0 = simulate_tf(&num, &den, 0.0, &ud, dt, Hold::Foh).unwrap();
        let y = y0
            .iter()
            .zip(noise(y0.len(), seed))
            .map(|(a, e)| a + 0.01 * e)
            .collect();
        (u, y)
    }

    #[test]
    fn projected_gradient_with_a_zero_and_the_delay_matches_central_differences() {
        // 3 poles, 1 zero, 13.4 ms delay; the point is off the optimum in poles and delay, and the numerator
        // and initial condition are re-solved at every evaluation (variable projection).
        let dt = 0.002;
        let (num, den) = DELAYED_TRUTH;
        let (u, y) = delayed_truth_record(3);
        let mut st = start(&num, &den, 3, 1);
        st.delay = 0.0117;
        let prob = delay_problem(&u, &y, &st);
        let pt = prob
            .evaluate(Params::from_fit(&st, prob.omega0).unwrap(), st.delay)
            .unwrap();
        let (g, grad, _) = prob.normal(&pt).unwrap();
        let mt = prob.n_theta(3);
        let keep = [0, 1, 2, mt - 1];
        let (_, gr) = eliminate(&g, &grad, mt, &keep).unwrap();
        let th = pt.params.to_vec();
        let c = |i: usize, d: f64| {
            let mut q = pt.params.clone();
            let mut v = th.clone();
            let mut delay = pt.delay;
            if i < 3 {
                v[i] += d;
            } else {
                delay += d * dt;
            }
            q.set_from(&v);
            prob.evaluate(q, delay).unwrap().cost
        };
        for (k, &i) in keep.iter().enumerate() {
            let h = 1e-5;
            let fd = -(c(k.min(3), h) - c(k.min(3), -h)) / (2.0 * h) / 2.0;
            assert!(
                (fd - gr[k]).abs() < 1e-3 * gr[k].abs().max(1e-9),
                "{i}: {fd} vs {}",
                gr[k]
            );
        }
    }
    #[test]
    fn the_numerator_a_step_implies_is_the_least_squares_one_to_first_order() {
        // 3 poles, 1 zero, 13.4 ms delay, noisy: the Gauss-Newton system at a point whose numerator is off its
        // least-squares value gives that value exactly when nothing else moves (the model is linear in the
        // numerator), and after a step of the poles and the delay it lands much nearer the candidate's
        // least-squares numerator than the unchanged one.
        let dt = 0.002;
        let (num, _) = DELAYED_TRUTH;
        let (u, y) = delayed_truth_record(5);
        let mut st = start(&num, &[1.0, 25.0, 520.0, 3600.0], 3, 1);
        st.delay = 0.0117;
        let prob = delay_problem(&u, &y, &st);
        let ls = prob
            .evaluate(Params::from_fit(&st, prob.omega0).unwrap(), st.delay)
            .unwrap();
        let mut off = ls.clone();
        off.params.b.iter_mut().for_each(|v| *v *= 1.3);
        let (g, grad, _) = prob.normal(&off).unwrap();
        let mt = prob.n_theta(3);
        let keep = [0, 1, 2, mt - 1];
        let b0 = implied_numerator(&g, &grad, mt, &keep, &[0.0; 4], 3, &off.params.b);
        for (a, b) in b0.iter().zip(&ls.params.b) {
            assert!(
                (a - b).abs() < 1e-7 * b.abs(),
                "{b0:?} vs {:?}",
                ls.params.b
            );
        }
        // A tenth of the Gauss-Newton step of the poles and the delay from the least-squares point (the
        // implied numerator's error is second order in the step, the unchanged one's first order).
        let (g, grad, _) = prob.normal(&ls).unwrap();
        let (gr, rr) = eliminate(&g, &grad, mt, &keep).unwrap();
        let step: Vec<f64> = solve_spd(&gr, &rr, 4)
            .unwrap()
            .iter()
            .map(|v| 0.1 * v)
            .collect();
        let b1 = implied_numerator(&g, &grad, mt, &keep, &step, 3, &ls.params.b);
        let mut th = ls.params.to_vec();
        for i in 0..3 {
            th[i] += step[i];
        }
        let mut q = ls.params.clone();
        q.set_from(&th);
        let cand = prob.evaluate(q, ls.delay + step[3] * dt).unwrap();
        let dist = |b: &[f64]| -> f64 {
            b.iter()
                .zip(&cand.params.b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        assert!(
            dist(&b1) < 0.2 * dist(&ls.params.b),
            "implied {} vs unchanged {}",
            dist(&b1),
            dist(&ls.params.b)
        );
    }

    #[test]
    fn scaled_change_weighs_each_component_by_the_gauss_newton_diagonal() {
        // diag(G) = (4, 1): a change of 1 in the first component counts twice one in the second.
        let g = [4.0, 0.5, 0.5, 1.0];
        let b = [1.0, 0.0];
        assert!((scaled_change(&[2.0, 0.0], &b, &g, 2) - 1.0).abs() < 1e-15);
        assert!((scaled_change(&[1.0, 1.0], &b, &g, 2) - 0.5).abs() < 1e-15);
        assert_eq!(scaled_change(&b, &b, &g, 2), 0.0);
        assert!(scaled_change(&b, &[0.0, 0.0], &g, 2).is_infinite());
    }

    #[test]
    fn reduce_turns_each_real_pole_into_delay_with_the_dc_gain_kept() {
        // 2.5 / ((s + 2.5)(s + 50)) with 10 ms of delay.
        let fit = TfFit {
            num: vec![2.5],
            den: vec![1.0, 52.5, 125.0],
            poles: vec![C::new(-2.5, 0.0), C::new(-50.0, 0.0)],
            zeros: vec![],
            n_poles: 2,
            n_zeros: 0,
            delay: 0.01,
            cost: 1.0,
            vf_iterations: 0,
            lm_iterations: 0,
            converged: true,
            reason: String::new(),
            uncertainty: None,
        };
        let r = reduce(&fit, 1, 0);
        assert_eq!(r.len(), 2);
        // The fast pole dropped: 2.5 / (50 (s + 2.5)) and 10 + 20 ms; the slow one: 2.5 / (2.5 (s + 50)), 410 ms.
        for (f, pole, delay) in [(&r[0], -50.0, 0.41), (&r[1], -2.5, 0.03)] {
            assert_eq!((f.n_poles, f.poles.len()), (1, 1));
            assert_eq!(f.poles[0], C::new(pole, 0.0));
            assert!((f.delay - delay).abs() < 1e-12, "{}", f.delay);
            // The DC gain num / (-pole) stays the full model's 2.5 / 125.
            assert!((f.num[0] / -pole - 0.02).abs() < 1e-12);
        }
        // Neither another structure nor a delay beyond the bound.
        assert!(reduce(&fit, 1, 1).is_empty() && reduce(&fit, 0, 0).is_empty());
        let slow = TfFit {
            poles: vec![C::new(-1.0, 0.0), C::new(-50.0, 0.0)],
            ..fit.clone()
        };
        assert_eq!(reduce(&slow, 1, 0).len(), 1);
    }
}
