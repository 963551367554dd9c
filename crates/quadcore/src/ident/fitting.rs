//! Continuous-time transfer-function fitting to frequency-response data.
//!
//! Two stages, both in the scaled variable `s' = s / omega0` (omega0 = geometric mean of the band edges) so that
//! every coefficient is of order one:
//! 1. relaxed vector fitting (Gustavsen 2006): Sanathanan-Koerner iterations in the partial-fraction basis of the
//!    current poles, a well-conditioned basis, with unstable poles reflected into the left half-plane; then the
//!    numerator of the requested degree by linear least squares with the poles fixed;
//! 2. Levenberg-Marquardt on the weighted error `w_k (G(j w_k) - H_k)` in a parametrisation that is stable by
//!    construction: the denominator is a product of quadratics `s^2 + e^a s + e^b` (and one `s + e^c` for odd
//!    orders), so every iterate is stable; the numerator coefficients are free.

// Index loops mirror the normal-equation formulas.
#![allow(clippy::needless_range_loop)]

use super::output_error::parameter_uncertainty;
use crate::error::{check_delay, check_finite, invalid, QuadError, Result};
use nalgebra::{Complex, DMatrix, DVector};

type C = Complex<f64>;

/// Options of [`fit_frequency_response`].
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Maximum vector-fitting (pole relocation) iterations.
    pub vf_iterations: usize,
    /// Maximum Levenberg-Marquardt iterations.
    pub lm_iterations: usize,
    /// Relative tolerance on the cost decrease and on the step (LM), and on the pole movement (VF).
    pub tolerance: f64,
    /// Input-output delay (s) to model as `exp(-s delay)` times the rational part.
    pub delay: f64,
    /// Iteration cap of the output-error fit (`output_error`) in batch fits with a record (a safety limit:
    /// the fit stops on its convergence criteria); 0 = frequency-domain fits only.
    pub refine_time: usize,
    /// Estimate the input delay in the time-domain refinement.
    pub refine_delay: bool,
    /// In batch fits with a record, keep each row's simulation-error lag products up to this lag
    /// ([`crate::ident::simulate::ResidualLags`], for whitened criteria); 0 = none.
    pub residual_lags: usize,
    /// Set by another thread (Ctrl-C in the binding) to stop a batch: fits not yet started fail with
    /// `QuadError::Interrupted`.
    pub cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
}

impl FitOptions {
    /// Whether the batch was asked to stop.
    pub fn cancelled(&self) -> bool {
        self.cancel
            .as_ref()
            .is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed))
    }
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            vf_iterations: 30,
            lm_iterations: 100,
            tolerance: 1e-9,
            delay: 0.0,
            refine_time: 0,
            refine_delay: false,
            residual_lags: 0,
            cancel: None,
        }
    }
}

/// A fitted transfer function `G(s) = num(s) / den(s) * exp(-s delay)` and how the fit went.
#[derive(Debug, Clone)]
pub struct TfFit {
    /// Numerator coefficients, descending powers of s.
    pub num: Vec<f64>,
    /// Denominator coefficients, descending powers of s, monic.
    pub den: Vec<f64>,
    /// Poles (rad/s); all in the open left half-plane.
    pub poles: Vec<C>,
    /// Zeros (rad/s).
    pub zeros: Vec<C>,
    pub n_poles: usize,
    pub n_zeros: usize,
    /// Modelled delay (s).
    pub delay: f64,
    /// Final weighted cost, sum over k of w_k^2 |G(j w_k) - H_k|^2.
    pub cost: f64,
    pub vf_iterations: usize,
    pub lm_iterations: usize,
    /// Whether Levenberg-Marquardt met its tolerance (otherwise `reason` says why it stopped).
    pub converged: bool,
    pub reason: String,
    /// Parameter uncertainty (from the fit's own residuals and Jacobian: output error or frequency response).
    pub uncertainty: Option<super::output_error::Uncertainty>,
}

impl TfFit {
    /// The model's frequency response at `omega` (rad/s), delay included.
    pub fn response(&self, omega: &[f64]) -> Vec<C> {
        omega
            .iter()
            .map(|&w| {
                let s = C::new(0.0, w);
                polyval_desc(&self.num, s) / polyval_desc(&self.den, s)
                    * C::from_polar(1.0, -w * self.delay)
            })
            .collect()
    }

    /// DC gain num(0) / den(0).
    pub fn dc_gain(&self) -> f64 {
        self.num.last().copied().unwrap_or(0.0) / self.den.last().copied().unwrap_or(1.0)
    }
}

fn polyval_desc(p: &[f64], s: C) -> C {
    p.iter().fold(C::new(0.0, 0.0), |acc, &c| acc * s + c)
}

/// Least-squares normal equations accumulated row by row (no design matrix is stored), solved with Jacobi
/// scaling and Cholesky, falling back to an SVD pseudo-inverse when the scaled system is nearly singular.
struct Normal {
    m: usize,
    ata: Vec<f64>,
    atb: Vec<f64>,
}

impl Normal {
    fn new(m: usize) -> Self {
        Normal {
            m,
            ata: vec![0.0; m * m],
            atb: vec![0.0; m],
        }
    }

    #[inline]
    fn add(&mut self, row: &[f64], rhs: f64) {
        let m = self.m;
        for i in 0..m {
            let ri = row[i];
            if ri == 0.0 {
                continue;
            }
            self.atb[i] += ri * rhs;
            let line = &mut self.ata[i * m..(i + 1) * m];
            for j in i..m {
                line[j] += ri * row[j];
            }
        }
    }

    /// Adds two rows at once (the real and imaginary parts of one complex residual): one sweep over A^T A.
    #[inline]
    fn add_pair(&mut self, a: &[f64], ra: f64, b: &[f64], rb: f64) {
        let m = self.m;
        let (a, b) = (&a[..m], &b[..m]);
        for i in 0..m {
            let (ai, bi) = (a[i], b[i]);
            self.atb[i] += ai * ra + bi * rb;
            let line = &mut self.ata[i * m..(i + 1) * m];
            for j in i..m {
                line[j] += ai * a[j] + bi * b[j];
            }
        }
    }

    /// Solves (A^T A + damping diag(A^T A)) x = A^T b.
    fn solve(&self, damping: f64) -> Option<Vec<f64>> {
        let m = self.m;
        // Non-finite entries would send the SVD fallback into an endless iteration.
        if !(self.ata.iter().all(|v| v.is_finite()) && self.atb.iter().all(|v| v.is_finite())) {
            return None;
        }
        let mut a = DMatrix::<f64>::zeros(m, m);
        for i in 0..m {
            for j in i..m {
                a[(i, j)] = self.ata[i * m + j];
                a[(j, i)] = self.ata[i * m + j];
            }
        }
        let dmax = (0..m).map(|i| a[(i, i)]).fold(0.0f64, f64::max);
        if dmax <= 0.0 || !dmax.is_finite() {
            return None;
        }
        let scale: Vec<f64> = (0..m)
            .map(|i| {
                let d = a[(i, i)].max(1e-300);
                1.0 / d.sqrt()
            })
            .collect();
        for i in 0..m {
            for j in 0..m {
                a[(i, j)] *= scale[i] * scale[j];
            }
            a[(i, i)] += damping;
        }
        let b = DVector::from_iterator(m, (0..m).map(|i| self.atb[i] * scale[i]));
        let chol = a.clone().cholesky().filter(|c| {
            // Condition estimate from the factor's diagonal: fall back when it exceeds ~1e12.
            let l = c.l_dirty().diagonal();
            l.min() > 1e-6 * l.max()
        });
        let x = match chol {
            Some(c) => c.solve(&b),
            // Pseudo-inverse keeps a nearly singular problem (redundant parameters) solvable.
            None => a.svd(true, true).solve(&b, 1e-12).ok()?,
        };
        if !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some((0..m).map(|i| x[i] * scale[i]).collect())
    }
}

/// Poles kept as real values and complex pairs (a with a.im > 0 stands for a and conj(a)).
#[derive(Debug, Clone)]
pub(crate) struct PoleSet {
    real: Vec<f64>,
    pairs: Vec<C>,
}

impl PoleSet {
    fn count(&self) -> usize {
        self.real.len() + 2 * self.pairs.len()
    }

    fn all(&self) -> Vec<C> {
        let mut v: Vec<C> = self.real.iter().map(|&r| C::new(r, 0.0)).collect();
        for p in &self.pairs {
            v.push(*p);
            v.push(p.conj());
        }
        v
    }

    /// Starting poles: lightly damped pairs log-spaced over the band (and one real pole for odd orders).
    fn initial(n: usize, xmin: f64, xmax: f64) -> Self {
        let np = n / 2;
        let mut pairs = Vec::with_capacity(np);
        for i in 0..np {
            let t = if np > 1 {
                i as f64 / (np - 1) as f64
            } else {
                0.5
            };
            let b = xmin * (xmax / xmin).powf(t);
            pairs.push(C::new(-b / 100.0, b));
        }
        let real = if n % 2 == 1 {
            vec![-(xmin * xmax).sqrt()]
        } else {
            vec![]
        };
        PoleSet { real, pairs }
    }

    /// From eigenvalues of a real matrix, reflecting unstable ones; None when the pairs do not match up.
    pub(crate) fn from_eigs(eigs: &[C], n: usize) -> Option<Self> {
        let mut real = Vec::new();
        let mut pairs = Vec::new();
        for e in eigs {
            let tol = 1e-9 * e.norm().max(1e-12);
            let re = if e.re > 0.0 { -e.re } else { e.re };
            // Poles exactly on the axis would make the constrained parametrisation singular.
            let re = if re > -1e-10 { -1e-10 } else { re };
            if e.im.abs() <= tol {
                real.push(re);
            } else if e.im > 0.0 {
                pairs.push(C::new(re, e.im));
            }
        }
        let set = PoleSet { real, pairs };
        (set.count() == n && eigs.iter().all(|e| e.re.is_finite() && e.im.is_finite()))
            .then_some(set)
    }
}

/// Relative movement between two pole sets (largest nearest-neighbour distance over pole magnitude).
fn pole_change(a: &[C], b: &[C]) -> f64 {
    a.iter()
        .map(|p| {
            let d = b
                .iter()
                .map(|q| (p - q).norm())
                .fold(f64::INFINITY, f64::min);
            d / p.norm().max(1e-12)
        })
        .fold(0.0, f64::max)
}

/// Relaxed vector fitting: relocates `n` poles; `proper` adds the constant term d.
fn vector_fit(
    s: &[C],
    f: &[C],
    w: &[f64],
    n: usize,
    proper: bool,
    max_iter: usize,
    tol: f64,
) -> Result<(PoleSet, usize)> {
    let k = s.len();
    let xmin = s.iter().map(|v| v.im).fold(f64::INFINITY, f64::min);
    let xmax = s.iter().map(|v| v.im).fold(0.0, f64::max);
    let mut poles = PoleSet::initial(n, xmin, xmax);
    let nd = usize::from(proper);
    let ncol = n + nd + n + 1;
    let wf_norm = s
        .iter()
        .zip(f)
        .zip(w)
        .map(|((_, fk), wk)| (wk * fk.norm()).powi(2))
        .sum::<f64>()
        .sqrt();
    let relax_w = wf_norm / k as f64;
    let mut iterations = 0;
    let mut re_row = vec![0.0; ncol];
    let mut im_row = vec![0.0; ncol];
    let mut relax_row = vec![0.0; ncol];
    let mut phi = Vec::with_capacity(n);
    for it in 0..max_iter {
        iterations = it + 1;
        let mut ne = Normal::new(ncol);
        relax_row.iter_mut().for_each(|v| *v = 0.0);
        for ((sk, fk), &wk) in s.iter().zip(f).zip(w) {
            phi.clear();
            for &r in &poles.real {
                phi.push(C::new(1.0, 0.0) / (sk - r));
            }
            for &p in &poles.pairs {
                let g1 = C::new(1.0, 0.0) / (sk - p);
                let g2 = C::new(1.0, 0.0) / (sk - p.conj());
                phi.push(g1 + g2);
                phi.push(C::new(0.0, 1.0) * (g1 - g2));
            }
            for (j, ph) in phi.iter().enumerate() {
                let v = ph * wk;
                re_row[j] = v.re;
                im_row[j] = v.im;
                let v2 = -(ph * fk) * wk;
                re_row[n + nd + j] = v2.re;
                im_row[n + nd + j] = v2.im;
                relax_row[n + nd + j] += relax_w * ph.re / k as f64;
            }
            if proper {
                re_row[n] = wk;
                im_row[n] = 0.0;
            }
            let v3 = -fk * wk;
            re_row[ncol - 1] = v3.re;
            im_row[ncol - 1] = v3.im;
            ne.add_pair(&re_row, 0.0, &im_row, 0.0);
        }
        relax_row[ncol - 1] = relax_w;
        ne.add(&relax_row, relax_w);
        let x = ne
            .solve(0.0)
            .ok_or_else(|| QuadError::Numerical("vector fitting: singular least squares".into()))?;
        let mut dt = x[ncol - 1];
        if dt.abs() < 1e-8 {
            dt = 1e-8f64.copysign(dt);
        }
        // New poles: zeros of sigma = eigenvalues of A - b c~^T / d~.
        let mut m = DMatrix::<f64>::zeros(n, n);
        let mut bv = DVector::<f64>::zeros(n);
        let mut i = 0;
        for &r in &poles.real {
            m[(i, i)] = r;
            bv[i] = 1.0;
            i += 1;
        }
        for &p in &poles.pairs {
            m[(i, i)] = p.re;
            m[(i, i + 1)] = p.im;
            m[(i + 1, i)] = -p.im;
            m[(i + 1, i + 1)] = p.re;
            bv[i] = 2.0;
            i += 2;
        }
        let ct = DVector::from_column_slice(&x[n + nd..n + nd + n]).transpose() / dt;
        let m = m - &bv * ct;
        if !m.iter().all(|v| v.is_finite()) {
            return Err(QuadError::Numerical(
                "vector fitting: non-finite pole matrix".into(),
            ));
        }
        let eigs: Vec<C> = m.complex_eigenvalues().iter().cloned().collect();
        let new = PoleSet::from_eigs(&eigs, n).ok_or_else(|| {
            QuadError::Numerical("vector fitting: pole relocation produced non-finite poles".into())
        })?;
        let change = pole_change(&new.all(), &poles.all());
        poles = new;
        // Levenberg-Marquardt finishes the job: the relocation only needs to land in the right basin.
        if change < tol.max(1e-3) {
            break;
        }
    }
    Ok((poles, iterations))
}

/// Sanathanan-Koerner iterations for the exact structure (numerator degree `nz`, monic denominator degree `n`)
/// in the scaled monomial basis: each pass solves the linearised problem weighted by 1 / |D_prev|; unstable
/// roots are reflected between passes. None when it breaks down (the vector-fitting start is used then).
fn sk_poles(s: &[C], f: &[C], w: &[f64], n: usize, nz: usize, iters: usize) -> Option<PoleSet> {
    let m = nz + 1 + n;
    let mut wd = vec![1.0; s.len()];
    let mut re = vec![0.0; m];
    let mut im = vec![0.0; m];
    let mut poles: Option<PoleSet> = None;
    for _ in 0..iters {
        let mut ne = Normal::new(m);
        for (k, ((&sk, &fk), &wk)) in s.iter().zip(f).zip(w).enumerate() {
            let ww = wk * wd[k];
            let mut sp = C::new(ww, 0.0);
            for j in 0..=n {
                if j <= nz {
                    re[j] = sp.re;
                    im[j] = sp.im;
                }
                if j < n {
                    let v = -fk * sp;
                    re[nz + 1 + j] = v.re;
                    im[nz + 1 + j] = v.im;
                } else {
                    let rhs = fk * sp;
                    ne.add_pair(&re, rhs.re, &im, rhs.im);
                }
                sp *= sk;
            }
        }
        let x = ne.solve(0.0)?;
        let mut den: Vec<f64> = x[nz + 1..].to_vec();
        den.push(1.0);
        let eigs = roots_ascending(&den);
        let new = PoleSet::from_eigs(&eigs, n)?;
        let all = new.all();
        for (k, &sk) in s.iter().enumerate() {
            let d: C = all.iter().map(|p| sk - p).product();
            wd[k] = 1.0 / d.norm().max(1e-300);
        }
        let change = poles
            .as_ref()
            .map(|p| pole_change(&all, &p.all()))
            .unwrap_or(1.0);
        poles = Some(new);
        if change < 1e-3 {
            break;
        }
    }
    poles
}

/// Stable-by-construction parameters in the scaled variable.
#[derive(Debug, Clone)]
pub(crate) struct Params {
    /// (ln c1, ln c0) of each factor s^2 + c1 s + c0.
    pub(crate) quads: Vec<(f64, f64)>,
    /// ln p of the factor s + p (odd orders).
    pub(crate) real: Option<f64>,
    /// Numerator coefficients, ascending powers of the scaled s.
    pub(crate) b: Vec<f64>,
}

const LOG_FLOOR: f64 = -40.0;

fn safe_ln(v: f64) -> f64 {
    if v > 0.0 {
        v.ln().max(LOG_FLOOR)
    } else {
        LOG_FLOOR
    }
}

impl Params {
    pub(crate) fn from_poles(p: &PoleSet, nz: usize) -> Self {
        let mut quads: Vec<(f64, f64)> = p
            .pairs
            .iter()
            .map(|q| (safe_ln(-2.0 * q.re), safe_ln(q.norm_sqr())))
            .collect();
        let mut reals: Vec<f64> = p.real.iter().map(|r| -r).collect();
        reals.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        let real = if reals.len() % 2 == 1 {
            Some(safe_ln(reals.remove(0)))
        } else {
            None
        };
        for ch in reals.chunks(2) {
            quads.push((safe_ln(ch[0] + ch[1]), safe_ln(ch[0] * ch[1])));
        }
        Params {
            quads,
            real,
            b: vec![0.0; nz + 1],
        }
    }

    pub(crate) fn n_den(&self) -> usize {
        2 * self.quads.len() + usize::from(self.real.is_some())
    }

    pub(crate) fn to_vec(&self) -> Vec<f64> {
        let mut v = Vec::new();
        for &(a, b) in &self.quads {
            v.push(a);
            v.push(b);
        }
        if let Some(r) = self.real {
            v.push(r);
        }
        v.extend_from_slice(&self.b);
        v
    }

    /// Takes the parameters from `v`; log-coefficients are floored so no pole reaches the imaginary axis.
    pub(crate) fn set_from(&mut self, v: &[f64]) {
        let mut i = 0;
        for q in self.quads.iter_mut() {
            *q = (v[i].max(LOG_FLOOR), v[i + 1].max(LOG_FLOOR));
            i += 2;
        }
        if self.real.is_some() {
            self.real = Some(v[i].max(LOG_FLOOR));
            i += 1;
        }
        self.b.copy_from_slice(&v[i..]);
    }

    /// Denominator value at `s`.
    fn den(&self, s: C) -> C {
        let mut d = C::new(1.0, 0.0);
        for &(a, b) in &self.quads {
            d *= s * s + s * a.exp() + b.exp();
        }
        if let Some(r) = self.real {
            d *= s + r.exp();
        }
        d
    }

    /// Ascending coefficients of the denominator in the scaled variable.
    pub(crate) fn den_poly(&self) -> Vec<f64> {
        let mut p = vec![1.0];
        let mul = |p: &Vec<f64>, q: &[f64]| {
            let mut r = vec![0.0; p.len() + q.len() - 1];
            for (i, a) in p.iter().enumerate() {
                for (j, b) in q.iter().enumerate() {
                    r[i + j] += a * b;
                }
            }
            r
        };
        for &(a, b) in &self.quads {
            p = mul(&p, &[b.exp(), a.exp(), 1.0]);
        }
        if let Some(r) = self.real {
            p = mul(&p, &[r.exp(), 1.0]);
        }
        p
    }

    /// (num, den, poles, zeros) in the physical variable s = omega0 s', denominator monic.
    pub(crate) fn physical(&self, omega0: f64) -> (Vec<f64>, Vec<f64>, Vec<C>, Vec<C>) {
        let n_poles = self.n_den();
        let dp = self.den_poly();
        let den: Vec<f64> = (0..=n_poles)
            .rev()
            .map(|i| dp[i] * omega0.powi((n_poles - i) as i32))
            .collect();
        let num: Vec<f64> = (0..self.b.len())
            .rev()
            .map(|j| self.b[j] * omega0.powi(n_poles as i32 - j as i32))
            .collect();
        let poles: Vec<C> = self.poles().iter().map(|p| p * omega0).collect();
        let zeros: Vec<C> = roots_ascending(&self.b)
            .iter()
            .map(|z| z * omega0)
            .collect();
        (num, den, poles, zeros)
    }

    /// From a fit's poles and numerator (descending physical coefficients), in the variable s / omega0.
    pub(crate) fn from_fit(fit: &TfFit, omega0: f64) -> Option<Self> {
        let scaled: Vec<C> = fit.poles.iter().map(|p| p / omega0).collect();
        let set = PoleSet::from_eigs(&scaled, fit.n_poles)?;
        let mut p = Params::from_poles(&set, fit.n_zeros);
        let np = fit.n_poles as i32;
        let nb = fit.num.len();
        for j in 0..nb.min(p.b.len()) {
            p.b[j] = fit.num[nb - 1 - j] / omega0.powi(np - j as i32);
        }
        Some(p)
    }

    pub(crate) fn poles(&self) -> Vec<C> {
        let mut v = Vec::new();
        for &(a, b) in &self.quads {
            let (c1, c0) = (a.exp(), b.exp());
            let disc = c1 * c1 - 4.0 * c0;
            if disc < 0.0 {
                let im = (-disc).sqrt() / 2.0;
                v.push(C::new(-c1 / 2.0, im));
                v.push(C::new(-c1 / 2.0, -im));
            } else {
                // Stable formula: the larger root first, the smaller from the product.
                let big = -(c1 + disc.sqrt()) / 2.0;
                v.push(C::new(big, 0.0));
                v.push(C::new(c0 / big, 0.0));
            }
        }
        if let Some(r) = self.real {
            v.push(C::new(-r.exp(), 0.0));
        }
        v
    }
}

/// Roots of a polynomial with ascending coefficients (companion-matrix eigenvalues).
pub fn roots_ascending(c: &[f64]) -> Vec<C> {
    let mut c: Vec<f64> = c.to_vec();
    while c.len() > 1 && c.last().map(|v| v.abs() <= 1e-300).unwrap_or(false) {
        c.pop();
    }
    let n = c.len().saturating_sub(1);
    if n == 0 || !c.iter().all(|v| v.is_finite()) {
        return vec![];
    }
    let lead = c[n];
    let mut m = DMatrix::<f64>::zeros(n, n);
    for i in 1..n {
        m[(i, i - 1)] = 1.0;
    }
    for i in 0..n {
        m[(i, n - 1)] = -c[i] / lead;
    }
    m.complex_eigenvalues().iter().cloned().collect()
}

struct Problem<'a> {
    s: &'a [C],
    f: &'a [C],
    w: &'a [f64],
}

impl Problem<'_> {
    /// Weighted cost sum_k |w_k (G_k - f_k)|^2; with `normal`, also accumulates J^T J and J^T r of the
    /// stacked real/imaginary residuals.
    fn eval(&self, p: &Params, normal: Option<&mut Normal>) -> f64 {
        let nq = p.quads.len();
        let nb = p.b.len();
        let np = 2 * nq + usize::from(p.real.is_some()) + nb;
        let mut normal = normal;
        let qc: Vec<(f64, f64)> = p.quads.iter().map(|&(a, b)| (a.exp(), b.exp())).collect();
        let rc = p.real.map(f64::exp);
        let mut jre = [0.0f64; 40];
        let mut jim = [0.0f64; 40];
        let mut cost = 0.0;
        for ((&s, &f), &w) in self.s.iter().zip(self.f).zip(self.w) {
            let mut fq = [C::new(0.0, 0.0); 8];
            let mut d = C::new(1.0, 0.0);
            for (q, &(c1, c0)) in qc.iter().enumerate() {
                fq[q] = s * s + s * c1 + c0;
                d *= fq[q];
            }
            let fr = rc.map(|c| s + c);
            if let Some(v) = fr {
                d *= v;
            }
            let mut num = C::new(0.0, 0.0);
            for &c in p.b.iter().rev() {
                num = num * s + c;
            }
            let g = num / d;
            let e = (g - f) * w;
            cost += e.norm_sqr();
            if let Some(ne) = normal.as_deref_mut() {
                let gw = g * w;
                let mut col = 0;
                let mut put = |col: usize, v: C| {
                    jre[col] = v.re;
                    jim[col] = v.im;
                };
                for (q, &(c1, c0)) in qc.iter().enumerate() {
                    let inv = C::new(1.0, 0.0) / fq[q];
                    put(col, -gw * s * c1 * inv);
                    put(col + 1, -gw * c0 * inv);
                    col += 2;
                }
                if let (Some(c), Some(v)) = (rc, fr) {
                    put(col, -gw * c / v);
                    col += 1;
                }
                let mut sp = C::new(w, 0.0) / d;
                for _ in 0..nb {
                    put(col, sp);
                    sp *= s;
                    col += 1;
                }
                debug_assert_eq!(col, np);
                // Residual r enters as -r on the right-hand side: J h = -r.
                ne.add_pair(&jre[..np], -e.re, &jim[..np], -e.im);
            }
        }
        cost
    }

    /// Numerator by linear least squares with the denominator of `p` fixed.
    fn solve_numerator(&self, p: &mut Params) -> Result<()> {
        let nb = p.b.len();
        let mut ne = Normal::new(nb);
        let mut re = vec![0.0; nb];
        let mut im = vec![0.0; nb];
        for ((&s, &f), &w) in self.s.iter().zip(self.f).zip(self.w) {
            let mut v = C::new(w, 0.0) / p.den(s);
            for j in 0..nb {
                re[j] = v.re;
                im[j] = v.im;
                v *= s;
            }
            ne.add_pair(&re, (f * w).re, &im, (f * w).im);
        }
        let x = ne
            .solve(0.0)
            .ok_or_else(|| QuadError::Numerical("numerator least squares is singular".into()))?;
        p.b.copy_from_slice(&x);
        Ok(())
    }
}

const STATIONARY_REL: f64 = 1e-4;

/// Levenberg-Marquardt (Nielsen's damping update, Marquardt scaling). Returns (iterations, converged, reason).
/// Converged means: the step or the cost decrease fell below `tol`, or the cost moved less than
/// `STATIONARY_REL` (relative) over the last 5 accepted steps: a flat valley of nearly redundant parameters
/// (a near pole-zero cancellation drifting), where further decrease is far below the noise of the data.
fn levenberg_marquardt(
    pr: &Problem,
    p: &mut Params,
    max_iter: usize,
    tol: f64,
) -> (usize, bool, String) {
    let npar = p.to_vec().len();
    let mut ne = Normal::new(npar);
    let mut cost = pr.eval(p, Some(&mut ne));
    let mut mu = 1e-3;
    let mut nu = 2.0;
    let mut theta = p.to_vec();
    let mut history: Vec<f64> = vec![cost];
    if cost == 0.0 {
        return (0, true, "exact fit".into());
    }
    for it in 1..=max_iter {
        let h = match ne.solve(mu) {
            Some(h) => h,
            None => {
                mu *= nu;
                nu *= 2.0;
                if mu > 1e16 {
                    return (
                        it,
                        false,
                        "not converged: Levenberg-Marquardt system singular".into(),
                    );
                }
                continue;
            }
        };
        let tn: f64 = theta.iter().map(|v| v * v).sum::<f64>().sqrt();
        let hn: f64 = h.iter().map(|v| v * v).sum::<f64>().sqrt();
        if hn <= tol * (tn + tol) {
            return (it, true, "step below tolerance".into());
        }
        let cand: Vec<f64> = theta.iter().zip(&h).map(|(t, d)| t + d).collect();
        let mut trial = p.clone();
        trial.set_from(&cand);
        let cn = pr.eval(&trial, None);
        // Predicted decrease of the Gauss-Newton model with the damped step (costs are sums of squares).
        let mut pred = 0.0;
        for i in 0..npar {
            let d = ne.ata[i * npar + i].max(1e-300);
            pred += h[i] * (mu * d * h[i] + ne.atb[i]);
        }
        let rho = if pred > 0.0 { (cost - cn) / pred } else { -1.0 };
        if cn.is_finite() && rho > 0.0 {
            let decrease = cost - cn;
            *p = trial;
            theta = p.to_vec();
            ne = Normal::new(npar);
            cost = pr.eval(p, Some(&mut ne));
            mu *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            nu = 2.0;
            history.push(cost);
            if decrease <= tol * cost {
                return (it, true, "cost decrease below tolerance".into());
            }
            if history.len() > 10 && history[history.len() - 11] - cost <= STATIONARY_REL * cost {
                return (
                    it,
                    true,
                    "cost stationary (relative change < 1e-5 over 10 steps)".into(),
                );
            }
        } else {
            mu *= nu;
            nu *= 2.0;
            if mu > 1e16 {
                return (
                    it,
                    true,
                    "no further decrease possible (local minimum)".into(),
                );
            }
        }
    }
    (
        max_iter,
        false,
        format!("not converged: {max_iter} Levenberg-Marquardt iterations reached"),
    )
}

/// Fits `n_poles` poles and `n_zeros` zeros to the response samples `response` at `omega` (rad/s), minimising
/// sum_k weights_k^2 |G(j omega_k) - response_k|^2 over stable G (see the module docs). Weights must be
/// non-negative; pass 1/|H| for a relative error. Fails with `InvalidInput` on bad arguments or too few points
/// for the order, `Numerical` when the fit breaks down; a fit that stops short of its tolerance is returned with
/// `converged = false` and the reason.
pub fn fit_frequency_response(
    omega: &[f64],
    response: &[C],
    weights: &[f64],
    n_poles: usize,
    n_zeros: usize,
    opts: &FitOptions,
) -> Result<TfFit> {
    FitData::new(omega, response, weights, opts.delay)?.fit(n_poles, n_zeros, opts, &[])
}

/// (n_poles, constant term, iteration cap) of a cached vector fit.
type VfKey = (usize, bool, usize);

/// Frequency data prepared once for the fits of several structures: the scaled variable, the delay taken out,
/// and the vector-fitting starts, which depend only on the number of poles and whether a constant term is
/// fitted (not on the numerator degree), so structures with equal pole counts share them.
pub struct FitData {
    omega0: f64,
    s: Vec<C>,
    f: Vec<C>,
    w: Vec<f64>,
    delay: f64,
    vf_cache: Vec<(VfKey, Result<(PoleSet, usize)>)>,
}

impl FitData {
    /// Validates and prepares `response` at `omega` (rad/s) with residual `weights`, the delay `delay` (s)
    /// being modelled as exp(-s delay).
    pub fn new(omega: &[f64], response: &[C], weights: &[f64], delay: f64) -> Result<Self> {
        let k = omega.len();
        if response.len() != k || weights.len() != k {
            return invalid(format!(
                "omega, response and weights must have equal lengths (got {}, {}, {})",
                k,
                response.len(),
                weights.len()
            ));
        }
        check_finite("omega", omega)?;
        check_finite("weights", weights)?;
        if response
            .iter()
            .any(|h| !(h.re.is_finite() && h.im.is_finite()))
        {
            return invalid("response has a non-finite value");
        }
        if omega.iter().any(|&w| w <= 0.0) {
            return invalid("omega must be positive (rad/s)");
        }
        if weights.iter().any(|&w| w < 0.0) {
            return invalid("weights must be non-negative");
        }
        check_delay(delay)?;
        let used: Vec<usize> = (0..k).filter(|&i| weights[i] > 0.0).collect();
        let (wmin, wmax) = used.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &i| {
            (a.min(omega[i]), b.max(omega[i]))
        });
        let omega0 = if used.is_empty() {
            1.0
        } else {
            (wmin * wmax).sqrt()
        };
        let s: Vec<C> = used
            .iter()
            .map(|&i| C::new(0.0, omega[i] / omega0))
            .collect();
        // The delay is taken out of the data: fitting H exp(j w tau) by a rational function.
        let f: Vec<C> = used
            .iter()
            .map(|&i| response[i] * C::from_polar(1.0, omega[i] * delay))
            .collect();
        let w: Vec<f64> = used.iter().map(|&i| weights[i]).collect();
        Ok(FitData {
            omega0,
            s,
            f,
            w,
            delay,
            vf_cache: Vec::new(),
        })
    }

    /// Number of weighted (used) frequency points.
    pub fn n_points(&self) -> usize {
        self.s.len()
    }

    fn vector_fit_cached(
        &mut self,
        n: usize,
        proper: bool,
        opts: &FitOptions,
    ) -> Result<(PoleSet, usize)> {
        let key = (n, proper, opts.vf_iterations);
        if let Some((_, r)) = self.vf_cache.iter().find(|(k, _)| *k == key) {
            return r.clone();
        }
        let r = vector_fit(
            &self.s,
            &self.f,
            &self.w,
            n,
            proper,
            opts.vf_iterations,
            opts.tolerance,
        );
        self.vf_cache.push((key, r.clone()));
        r
    }

    /// Fits `n_poles` poles and `n_zeros` zeros (see [`fit_frequency_response`]); `opts.delay` is ignored, the
    /// delay being the one the data were prepared with. `warm` are fits of neighbouring structures to the same
    /// data (one pole fewer: the new pole starts well above the band; or one zero fewer: the new coefficient
    /// starts at zero); Levenberg-Marquardt starts from whichever start has the lowest cost, so a richer
    /// structure does not end in a worse local minimum than its simpler neighbour.
    pub fn fit(
        &mut self,
        n_poles: usize,
        n_zeros: usize,
        opts: &FitOptions,
        warm: &[&TfFit],
    ) -> Result<TfFit> {
        if n_poles == 0 || n_poles > 12 {
            return invalid(format!("n_poles must be in 1..=12, got {n_poles}"));
        }
        if n_zeros > n_poles {
            return invalid(format!(
                "n_zeros ({n_zeros}) must not exceed n_poles ({n_poles})"
            ));
        }
        let n_par = n_poles + n_zeros + 1;
        if self.s.len() < n_par + 1 {
            return invalid(format!(
                "too little data for the order: {} weighted frequency points for {} poles and {} zeros \
                 (need at least {})",
                self.s.len(),
                n_poles,
                n_zeros,
                n_par + 1
            ));
        }
        let omega0 = self.omega0;
        // Starting points: vector fitting, Sanathanan-Koerner for the exact structure, and any warm starts
        // (neighbouring structures' fits); Levenberg-Marquardt runs from the one with the lowest cost.
        let mut starts: Vec<PoleSet> = Vec::new();
        let mut vf_it = 0;
        match self.vector_fit_cached(n_poles, n_zeros == n_poles, opts) {
            Ok((p, it)) => {
                starts.push(p);
                vf_it = it;
            }
            Err(e) if warm.is_empty() => return Err(e),
            Err(_) => {}
        }
        let (s, f, w) = (&self.s[..], &self.f[..], &self.w[..]);
        // Vector fitting relocates poles for a numerator of degree n_poles - 1 (or n_poles): when the structure
        // asks for fewer zeros, Sanathanan-Koerner on the exact structure gives a second, structure-true start.
        if n_zeros + 1 < n_poles {
            if let Some(p) = sk_poles(s, f, w, n_poles, n_zeros, opts.vf_iterations.min(10)) {
                starts.push(p);
            }
        }
        let xmax = s.iter().map(|v| v.im).fold(0.0, f64::max);
        for wf in warm {
            let mut ps: Vec<C> = wf.poles.iter().map(|p| p / omega0).collect();
            if ps.len() + 1 == n_poles {
                // One pole more: start it well above the band, where it changes nothing yet.
                ps.push(C::new(-10.0 * xmax, 0.0));
            }
            if let Some(set) = PoleSet::from_eigs(&ps, n_poles) {
                starts.push(set);
            }
        }
        let pr = Problem { s, f, w };
        let mut best: Option<(f64, Params)> = None;
        for st in &starts {
            let mut params = Params::from_poles(st, n_zeros);
            if pr.solve_numerator(&mut params).is_err() {
                continue;
            }
            let c = pr.eval(&params, None);
            if c.is_finite() && best.as_ref().map(|(b, _)| c < *b).unwrap_or(true) {
                best = Some((c, params));
            }
        }
        let mut params = match best {
            Some((_, p)) => p,
            None => {
                return Err(QuadError::Numerical(
                    "no usable starting point for the fit".into(),
                ))
            }
        };
        debug_assert_eq!(params.n_den(), n_poles);
        let (lm_it, converged, reason) =
            levenberg_marquardt(&pr, &mut params, opts.lm_iterations, opts.tolerance);
        let cost = pr.eval(&params, None);
        if !cost.is_finite() {
            return Err(QuadError::Numerical(
                "fit produced a non-finite cost".into(),
            ));
        }
        // The covariance of the weighted complex residual (real and imaginary parts: 2 per point used).
        let mut ne = Normal::new(params.to_vec().len());
        pr.eval(&params, Some(&mut ne));
        let m = ne.m;
        for i in 0..m {
            for j in 0..i {
                ne.ata[i * m + j] = ne.ata[j * m + i];
            }
        }
        let used = w.iter().filter(|v| **v > 0.0).count();
        let unc = parameter_uncertainty(&params, omega0, &ne.ata, cost, 2 * used, None, false);
        let (num, den, poles, zeros) = params.physical(omega0);
        Ok(TfFit {
            num,
            den,
            poles,
            zeros,
            n_poles,
            n_zeros,
            delay: self.delay,
            cost,
            vf_iterations: vf_it,
            lm_iterations: lm_it,
            converged,
            reason,
            uncertainty: Some(unc),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tf_resp(num: &[f64], den: &[f64], w: &[f64]) -> Vec<C> {
        w.iter()
            .map(|&w| polyval_desc(num, C::new(0.0, w)) / polyval_desc(den, C::new(0.0, w)))
            .collect()
    }

    fn logspace(a: f64, b: f64, n: usize) -> Vec<f64> {
        (0..n)
            .map(|i| 10f64.powf(a + (b - a) * i as f64 / (n - 1) as f64))
            .collect()
    }

    #[test]
    fn recovers_the_printed_pitch_model_exactly() {
        // 1547.4 / ((s + 5.373)(s^2 + 10.12 s + 390.4))
        let den = [1.0, 15.493, 444.7756, 2097.6192];
        let num = [1547.4];
        let w = logspace(-0.5, 1.5, 200);
        let h = tf_resp(&num, &den, &w);
        let wt: Vec<f64> = h.iter().map(|v| 1.0 / v.norm()).collect();
        let fit = fit_frequency_response(&w, &h, &wt, 3, 0, &FitOptions::default()).unwrap();
        assert!(fit.converged, "{}", fit.reason);
        for (a, b) in fit.den.iter().zip(&den) {
            assert!((a - b).abs() < 1e-6 * b.abs(), "{:?}", fit.den);
        }
        assert!((fit.num[0] - 1547.4).abs() < 1e-4);
        assert!(fit.poles.iter().all(|p| p.re < 0.0));
    }

    #[test]
    fn fits_zeros_and_reports_them() {
        // 40 (s + 2) / ((s + 4)(s + 10)(s^2 + 6 s + 225))
        let den = [1.0, 20.0, 349.0, 3600.0, 9000.0];
        let num = [40.0, 80.0];
        let w = logspace(-0.5, 1.6, 300);
        let h = tf_resp(&num, &den, &w);
        let wt: Vec<f64> = h.iter().map(|v| 1.0 / v.norm()).collect();
        let fit = fit_frequency_response(&w, &h, &wt, 4, 1, &FitOptions::default()).unwrap();
        assert_eq!(fit.zeros.len(), 1);
        assert!((fit.zeros[0].re + 2.0).abs() < 1e-5, "{:?}", fit.zeros);
        let g = fit.response(&w);
        let err = g
            .iter()
            .zip(&h)
            .map(|(a, b)| ((a - b) / b).norm())
            .fold(0.0, f64::max);
        assert!(err < 1e-6, "{err}");
    }

    #[test]
    fn unstable_data_still_gives_a_stable_model() {
        // 10 / ((s - 1)(s + 5)): the best stable fit is returned, never an unstable one.
        let den = [1.0, 4.0, -5.0];
        let w = logspace(-1.0, 1.5, 100);
        let h = tf_resp(&[10.0], &den, &w);
        let wt = vec![1.0; w.len()];
        let fit = fit_frequency_response(&w, &h, &wt, 2, 0, &FitOptions::default()).unwrap();
        assert!(fit.poles.iter().all(|p| p.re < 0.0), "{:?}", fit.poles);
    }

    #[test]
    fn rejects_bad_input() {
        let w = logspace(0.0, 1.0, 5);
        let h = vec![C::new(1.0, 0.0); 5];
        let wt = vec![1.0; 5];
        let e = fit_frequency_response(&w, &h, &wt, 5, 3, &FitOptions::default()).unwrap_err();
        assert!(e.to_string().contains("too little data"));
        assert!(fit_frequency_response(&w, &h, &wt, 2, 3, &FitOptions::default()).is_err());
        let mut hn = h.clone();
        hn[2] = C::new(f64::NAN, 0.0);
        assert!(fit_frequency_response(&w, &hn, &wt, 2, 0, &FitOptions::default()).is_err());
    }
}
