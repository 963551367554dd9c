//! The D-G scaling upper bound of mixed mu (Fan, Tits & Doyle 1991; Young, Newlin & Doyle 1995).
//!
//! With `D = T^H T` (T block diagonal, commuting with the structure) and `G = T^H Gh T` (Gh Hermitian on the real
//! blocks, zero elsewhere), the LMI `M^H D M + j (G M - M^H G) - beta^2 D <= 0` is equivalent to
//! `lambda_max(A) <= beta^2` with
//!
//! ```text
//!     A(T, Gh) = N^H N + j (Gh N - N^H Gh),    N = T M T^-1,
//! ```
//!
//! so `sqrt(max(lambda_max(A), 0))` is an upper bound of mu for any `(T, Gh)`. It is minimised over the
//! parameters of `T` (a log-scale per full block; an upper-triangular factor with log diagonal for repeated
//! scalars) and `Gh` by BFGS on the smoothed maximum `lambda_max + tau ln sum exp((lambda_i - lambda_max) / tau)`,
//! with `tau` decreasing in stages (the largest eigenvalue is typically multiple at the optimum, where it is not
//! differentiable). The gradient of an eigenvalue with unit eigenvector `v` is `v^H dA v` in closed form.

use super::ssv::{BlockKind, Structure, C64};
use nalgebra::{DMatrix, DVector, SymmetricEigen};

/// Offsets of one block's parameters: its `T` factor and (real blocks) its `Gh`.
#[derive(Clone, Copy, Debug)]
struct Layout {
    t: usize,
    g: Option<usize>,
}

pub(crate) struct UpperProblem<'a> {
    m: &'a DMatrix<C64>,
    s: &'a Structure,
    layout: Vec<Layout>,
    n_params: usize,
}

const J: C64 = C64::new(0.0, 1.0);

/// Smoothing stages (relative to the current bound).
const TAUS: [f64; 7] = [3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6];
const TAUS_WARM: [f64; 5] = [3e-3, 1e-3, 1e-4, 1e-5, 1e-6];
const ITER_PER_STAGE: usize = 40;

impl<'a> UpperProblem<'a> {
    pub(crate) fn new(m: &'a DMatrix<C64>, s: &'a Structure) -> Self {
        let mut layout = Vec::with_capacity(s.blocks.len());
        let mut k = 0;
        for b in &s.blocks {
            let t = k;
            k += match b.kind {
                BlockKind::Full => 1,
                _ => b.size * b.size,
            };
            let g = if b.kind == BlockKind::Real {
                let g = k;
                k += b.size * b.size;
                Some(g)
            } else {
                None
            };
            layout.push(Layout { t, g });
        }
        UpperProblem {
            m,
            s,
            layout,
            n_params: k,
        }
    }

    /// Parameters of `T = I`, `Gh = 0` (the unscaled bound sigma_max(M)).
    pub(crate) fn identity_params(s: &Structure) -> Vec<f64> {
        let dummy = DMatrix::zeros(0, 0);
        vec![0.0; UpperProblem::new(&dummy, s).n_params]
    }

    /// `(T, T^-1, Gh)` as dense block-diagonal matrices.
    fn build(&self, x: &[f64]) -> (DMatrix<C64>, DMatrix<C64>, DMatrix<C64>) {
        let n = self.s.n;
        let mut t = DMatrix::zeros(n, n);
        let mut tinv = DMatrix::zeros(n, n);
        let mut gh = DMatrix::zeros(n, n);
        for ((o, b), lay) in self.s.iter().zip(&self.layout) {
            let k = b.size;
            if b.kind == BlockKind::Full {
                let v = x[lay.t].exp();
                for i in 0..k {
                    t[(o + i, o + i)] = C64::new(v, 0.0);
                    tinv[(o + i, o + i)] = C64::new(1.0 / v, 0.0);
                }
            } else {
                let tb = upper_factor(&x[lay.t..lay.t + k * k], k);
                let tib = upper_inverse(&tb);
                t.view_mut((o, o), (k, k)).copy_from(&tb);
                tinv.view_mut((o, o), (k, k)).copy_from(&tib);
            }
            if let Some(g) = lay.g {
                gh.view_mut((o, o), (k, k))
                    .copy_from(&hermitian(&x[g..g + k * k], k));
            }
        }
        (t, tinv, gh)
    }

    /// The scalings of the bound's LMI: `D = T^H T`, `G = T^H Gh T`.
    pub(crate) fn scalings(&self, x: &[f64]) -> (DMatrix<C64>, DMatrix<C64>) {
        let (t, _, gh) = self.build(x);
        let d = t.adjoint() * &t;
        let g = t.adjoint() * gh * &t;
        (d, g)
    }

    /// Smoothed largest eigenvalue `f`, its gradient, and the exact largest eigenvalue of `A` at `x`.
    fn eval(&self, x: &[f64], tau: f64, want_grad: bool) -> (f64, Vec<f64>, f64) {
        let (t, tinv, gh) = self.build(x);
        let nm = &t * self.m * &tinv;
        let nh = nm.adjoint();
        let ghn = &gh * &nm;
        let mut a = &nh * &nm + (&ghn - ghn.adjoint()) * J;
        // Exactly Hermitian for the eigensolver.
        a = (&a + a.adjoint()) * C64::new(0.5, 0.0);
        let eig = SymmetricEigen::new(a);
        let lam = &eig.eigenvalues;
        let lmax = lam.max();
        let mut sum = 0.0;
        let w: Vec<f64> = lam
            .iter()
            .map(|&l| {
                let e = ((l - lmax) / tau).exp();
                sum += e;
                e
            })
            .collect();
        let f = lmax + tau * sum.ln();
        let mut grad = vec![0.0; self.n_params];
        if !want_grad {
            return (f, grad, lmax);
        }
        for (i, wi) in w.iter().enumerate() {
            let wi = wi / sum;
            if wi < 1e-12 {
                continue;
            }
            let v: DVector<C64> = eig.eigenvectors.column(i).into_owned();
            self.add_eig_gradient(&nm, &nh, &tinv, &gh, &v, wi, &mut grad);
        }
        (f, grad, lmax)
    }

    /// `grad += weight * d lambda / d x` for the eigenvalue with unit eigenvector `v`.
    #[allow(clippy::too_many_arguments)]
    fn add_eig_gradient(
        &self,
        nm: &DMatrix<C64>,
        nh: &DMatrix<C64>,
        tinv: &DMatrix<C64>,
        gh: &DMatrix<C64>,
        v: &DVector<C64>,
        weight: f64,
        grad: &mut [f64],
    ) {
        // d lambda = 2 Re(p^H dN v), p = N v - j Gh v; with dN = E N - N E, E = dT T^-1:
        // d lambda = Re tr(E^H X), X = 2 (p u^H - r v^H), u = N v, r = N^H p. For Gh: d lambda = Re tr(dGh Z),
        // Z = 2 j u v^H.
        let u = nm * v;
        let p = &u - (gh * v) * J;
        let r = nh * &p;
        for ((o, b), lay) in self.s.iter().zip(&self.layout) {
            let k = b.size;
            let x_at = |i: usize, l: usize| {
                (p[o + i] * u[o + l].conj() - r[o + i] * v[o + l].conj()) * 2.0
            };
            if b.kind == BlockKind::Full {
                let tr: f64 = (0..k).map(|i| x_at(i, i).re).sum();
                grad[lay.t] += weight * tr;
            } else {
                // Gradient in the entries of T_b: X_b T_b^-H.
                let xb = DMatrix::from_fn(k, k, x_at);
                let tib = tinv.view((o, o), (k, k));
                let gm = xb * tib.adjoint();
                let mut idx = lay.t;
                for i in 0..k {
                    // T_ii = exp(x_i): d/dx_i = T_ii Re(gm_ii); T_ii = 1 / Tinv_ii.
                    let tii = 1.0 / tib[(i, i)].re;
                    grad[idx] += weight * tii * gm[(i, i)].re;
                    idx += 1;
                }
                for i in 0..k {
                    for l in i + 1..k {
                        grad[idx] += weight * gm[(i, l)].re;
                        grad[idx + 1] += weight * gm[(i, l)].im;
                        idx += 2;
                    }
                }
            }
            if let Some(g) = lay.g {
                let z = |i: usize, l: usize| J * u[o + i] * v[o + l].conj() * 2.0;
                let mut idx = g;
                for i in 0..k {
                    grad[idx] += weight * z(i, i).re;
                    idx += 1;
                }
                for i in 0..k {
                    for l in i + 1..k {
                        // Gh_il = a + j b, Gh_li = a - j b.
                        grad[idx] += weight * (z(l, i) + z(i, l)).re;
                        grad[idx + 1] += weight * (z(i, l).im - z(l, i).im);
                        idx += 2;
                    }
                }
            }
        }
    }

    /// Starting scalings: one scale per block balancing the Frobenius norms of its off-diagonal row and column
    /// blocks (Osborne's iteration), exact for rank-one matrices and a good start otherwise.
    fn osborne(&self) -> Vec<f64> {
        let s = self.s;
        let nb = s.blocks.len();
        let mut logt = vec![0.0f64; nb];
        let ranges: Vec<(usize, usize)> = s.iter().map(|(o, b)| (o, o + b.size)).collect();
        let of = |i: usize| {
            ranges
                .iter()
                .position(|&(a, b)| (a..b).contains(&i))
                .unwrap_or(0)
        };
        let owner: Vec<usize> = (0..s.n).map(of).collect();
        let mag: Vec<f64> = self.m.iter().map(|v| v.norm_sqr()).collect(); // column-major
        for _ in 0..20 {
            let mut moved = 0.0f64;
            for b in 0..nb {
                let (mut row, mut col) = (0.0, 0.0);
                for i in 0..s.n {
                    for j in 0..s.n {
                        let (bi, bj) = (owner[i], owner[j]);
                        if bi == bj {
                            continue;
                        }
                        let e = mag[i + j * s.n] * (2.0 * (logt[bi] - logt[bj])).exp();
                        if bi == b {
                            row += e;
                        } else if bj == b {
                            col += e;
                        }
                    }
                }
                if row > 0.0 && col > 0.0 {
                    let step = 0.25 * (col / row).ln();
                    logt[b] += step;
                    moved = moved.max(step.abs());
                }
            }
            if moved < 1e-3 {
                break;
            }
        }
        let mut x = vec![0.0; self.n_params];
        for ((_, b), (lay, lt)) in s.iter().zip(self.layout.iter().zip(&logt)) {
            let k = if b.kind == BlockKind::Full { 1 } else { b.size };
            for v in &mut x[lay.t..lay.t + k] {
                *v = *lt;
            }
        }
        x
    }

    /// Minimises the bound; returns the smallest `lambda_max(A)` met (the squared bound, possibly <= 0) and its
    /// parameters. Stops early once the bound is within 1e-7 of `floor` (the squared lower bound).
    pub(crate) fn minimise(&self, warm: Option<&[f64]>, floor: f64) -> (f64, Vec<f64>) {
        let mut x = self.osborne();
        let (_, _, mut best) = self.eval(&x, 1.0, false);
        let x_id = vec![0.0; self.n_params];
        let (_, _, l_id) = self.eval(&x_id, 1.0, false);
        if l_id < best {
            best = l_id;
            x = x_id;
        }
        let mut best_x = x.clone();
        let mut taus: &[f64] = &TAUS;
        if let Some(w) = warm {
            if w.len() == self.n_params {
                let (_, _, lw) = self.eval(w, 1.0, false);
                if lw < best {
                    best = lw;
                    x = w.to_vec();
                    best_x = x.clone();
                    taus = &TAUS_WARM;
                }
            }
        }
        let done = |best: f64| best <= 0.0 || best <= floor * (1.0 + 2e-7);
        if self.n_params == 0 || done(best) {
            return (best, best_x);
        }
        for &rel in taus {
            let tau = rel * best.max(1e-12);
            let mut rec = |x: &[f64], want_grad: bool| {
                let (f, g, l) = self.eval(x, tau, want_grad);
                if l < best {
                    best = l;
                    best_x = x.to_vec();
                }
                (f, g)
            };
            bfgs(&mut rec, &x, ITER_PER_STAGE, 1e-3 * tau);
            // The next stage starts from the best point met (the smoothed minimiser is near it).
            x = best_x.clone();
            if done(best) {
                break;
            }
        }
        (best, best_x)
    }
}

/// Upper-triangular `k x k` factor with diagonal `exp(x[0..k])` and strict upper part from (re, im) pairs.
fn upper_factor(x: &[f64], k: usize) -> DMatrix<C64> {
    let mut t = DMatrix::zeros(k, k);
    for i in 0..k {
        t[(i, i)] = C64::new(x[i].exp(), 0.0);
    }
    let mut idx = k;
    for i in 0..k {
        for l in i + 1..k {
            t[(i, l)] = C64::new(x[idx], x[idx + 1]);
            idx += 2;
        }
    }
    t
}

/// Inverse of an upper-triangular matrix with nonzero diagonal, by back substitution.
fn upper_inverse(t: &DMatrix<C64>) -> DMatrix<C64> {
    let k = t.nrows();
    let mut inv = DMatrix::zeros(k, k);
    for col in 0..k {
        for i in (0..=col).rev() {
            let mut acc = if i == col {
                C64::new(1.0, 0.0)
            } else {
                C64::new(0.0, 0.0)
            };
            for l in i + 1..=col {
                acc -= t[(i, l)] * inv[(l, col)];
            }
            inv[(i, col)] = acc / t[(i, i)];
        }
    }
    inv
}

/// Hermitian `k x k` matrix with real diagonal `x[0..k]` and strict upper part from (re, im) pairs.
fn hermitian(x: &[f64], k: usize) -> DMatrix<C64> {
    let mut g = DMatrix::zeros(k, k);
    for i in 0..k {
        g[(i, i)] = C64::new(x[i], 0.0);
    }
    let mut idx = k;
    for i in 0..k {
        for l in i + 1..k {
            g[(i, l)] = C64::new(x[idx], x[idx + 1]);
            g[(l, i)] = C64::new(x[idx], -x[idx + 1]);
            idx += 2;
        }
    }
    g
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// BFGS with an Armijo backtracking line search (doubling the first step while it keeps decreasing, for the
/// unbounded directions of a real block on a non-real entry). `f(x, want_grad) -> (value, gradient)`; stops
/// when an iteration decreases `f` by less than `ftol`.
fn bfgs(
    f: &mut impl FnMut(&[f64], bool) -> (f64, Vec<f64>),
    x0: &[f64],
    iters: usize,
    ftol: f64,
) -> Vec<f64> {
    let n = x0.len();
    let mut x = x0.to_vec();
    let (mut fx, mut g) = f(&x, true);
    let mut h = DMatrix::<f64>::identity(n, n);
    let mut first = true;
    for _ in 0..iters {
        let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
        if gn < 1e-13 || !fx.is_finite() {
            break;
        }
        let gv = DVector::from_column_slice(&g);
        let mut d: Vec<f64> = (-(&h * &gv)).iter().copied().collect();
        let mut slope = dot(&g, &d);
        if slope >= 0.0 {
            h = DMatrix::identity(n, n);
            d = g.iter().map(|v| -v).collect();
            slope = -gn * gn;
        }
        let step_at =
            |alpha: f64| -> Vec<f64> { x.iter().zip(&d).map(|(a, b)| a + alpha * b).collect() };
        let mut alpha = 1.0;
        let mut xn = step_at(alpha);
        let (mut fnew, _) = f(&xn, false);
        let mut ok = fnew <= fx + 1e-4 * alpha * slope;
        if ok {
            for _ in 0..8 {
                let x2 = step_at(2.0 * alpha);
                let (f2, _) = f(&x2, false);
                if f2 < fnew && f2.is_finite() {
                    alpha *= 2.0;
                    xn = x2;
                    fnew = f2;
                } else {
                    break;
                }
            }
        } else {
            for _ in 0..40 {
                alpha *= 0.5;
                xn = step_at(alpha);
                fnew = f(&xn, false).0;
                if fnew <= fx + 1e-4 * alpha * slope {
                    ok = true;
                    break;
                }
            }
        }
        if !ok || !fnew.is_finite() {
            break;
        }
        let (fn2, gnew) = f(&xn, true);
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        let decrease = fx - fn2;
        x = xn;
        g = gnew;
        fx = fn2;
        if sy > 1e-14 * dot(&s, &s).sqrt() * dot(&y, &y).sqrt() {
            let sv = DVector::from_column_slice(&s);
            let yv = DVector::from_column_slice(&y);
            if first {
                h = DMatrix::identity(n, n) * (sy / dot(&y, &y));
                first = false;
            }
            let rho = 1.0 / sy;
            let hy = &h * &yv;
            let yhy = yv.dot(&hy);
            // H += (1 + rho y'Hy) rho s s' - rho (H y s' + s y' H)
            h += (&sv * sv.transpose()) * ((1.0 + rho * yhy) * rho)
                - (&hy * sv.transpose() + &sv * hy.transpose()) * rho;
        }
        if decrease < ftol {
            break;
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::ssv::Block;
    use crate::sim::rng::Rng;

    #[test]
    fn gradient_matches_finite_differences() {
        let s = Structure::new(&[
            Block {
                kind: BlockKind::Real,
                size: 2,
            },
            Block {
                kind: BlockKind::RepeatedComplex,
                size: 2,
            },
            Block {
                kind: BlockKind::Full,
                size: 1,
            },
            Block {
                kind: BlockKind::Real,
                size: 1,
            },
        ])
        .unwrap();
        let mut rng = Rng::new(7);
        let m = DMatrix::from_fn(6, 6, |_, _| C64::new(rng.normal(), rng.normal()));
        let p = UpperProblem::new(&m, &s);
        let x: Vec<f64> = (0..p.n_params).map(|_| 0.3 * rng.normal()).collect();
        let tau = 0.5;
        let (_, g, _) = p.eval(&x, tau, true);
        for i in 0..p.n_params {
            let h = 1e-6;
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            let fd = (p.eval(&xp, tau, false).0 - p.eval(&xm, tau, false).0) / (2.0 * h);
            assert!(
                (fd - g[i]).abs() <= 1e-5 * (1.0 + fd.abs()),
                "param {i}: fd {fd} vs {}",
                g[i]
            );
        }
    }

    #[test]
    fn triangular_inverse() {
        let t = upper_factor(&[0.1, -0.3, 0.5, 2.0, 1.0, -1.0, 0.3, 0.2, 0.7], 3);
        let i = &t * upper_inverse(&t);
        assert!((i - DMatrix::<C64>::identity(3, 3)).norm() < 1e-12);
    }
}
