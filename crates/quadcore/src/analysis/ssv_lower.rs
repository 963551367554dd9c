//! Certified lower bound of mixed mu: the mixed power iteration (Young & Doyle 1990, 1997) proposes a
//! structured `Delta_0` (real scalars `q_i` in `[-1, 1]`, unit-norm complex blocks), and the bound is certified by
//! an exact singularity: a real eigenvalue `lambda` of `M diag(q, e^{j theta} Delta_c)` gives
//! `det(I - M Delta) = 0` for `Delta = diag(q, e^{j theta} Delta_c) / lambda` (real blocks stay real), hence
//! `mu >= |lambda| / sigma_max(Delta_0)`. The common phase `theta` of the complex blocks is found by a scan and
//! bisection on `Im lambda(theta) = 0`; without real blocks any eigenvalue can be rotated onto the real axis.

use super::ssv::{BlockKind, Structure, C64};
use crate::linalg::ratio_or_zero;
use crate::sim::rng::Rng;
use nalgebra::{DMatrix, DVector, Schur};
use std::f64::consts::PI;

const ZERO: C64 = C64::new(0.0, 0.0);
const ONE: C64 = C64::new(1.0, 0.0);

/// The power iteration's state at its end: real scalars per block and the vectors `a` (M's output side) and `b`
/// (its input side), with `M b = beta a` at a fixed point.
struct Candidate {
    beta: f64,
    q: Vec<f64>,
    a: DVector<C64>,
    b: DVector<C64>,
}

fn unit_phase(z: C64) -> C64 {
    let r = z.norm();
    if r > 0.0 {
        z / r
    } else {
        ONE
    }
}

fn seg(v: &DVector<C64>, o: usize, k: usize) -> nalgebra::DVectorView<'_, C64> {
    v.rows(o, k)
}

fn power_iteration(m: &DMatrix<C64>, s: &Structure, b0: DVector<C64>) -> Option<Candidate> {
    let mh = m.adjoint();
    let nb = s.blocks.len();
    let mut b = b0;
    let mut w = b.clone();
    let mut q = vec![0.0; nb];
    let mut a = DVector::zeros(s.n);
    let mut prev = -1.0;
    let mut beta = 0.0;
    // Step of the projected update of the real scalars (Young & Doyle scale it with the size).
    let step = (s.n as f64 / 4.0).max(0.5);
    for it in 0..200 {
        a = m * &b;
        beta = a.norm();
        if beta < 1e-13 {
            return None;
        }
        a /= C64::new(beta, 0.0);
        if it == 0 {
            for (i, (o, blk)) in s.iter().enumerate() {
                if blk.kind == BlockKind::Real {
                    let (bi, ai) = (seg(&b, o, blk.size), seg(&a, o, blk.size));
                    q[i] = ratio_or_zero(bi.dotc(&ai).re, bi.norm() * ai.norm()).clamp(-1.0, 1.0);
                }
            }
        }
        let mut z = DVector::zeros(s.n);
        for (i, (o, blk)) in s.iter().enumerate() {
            let k = blk.size;
            let (ai, wi) = (seg(&a, o, k), seg(&w, o, k));
            let zi: DVector<C64> = match blk.kind {
                BlockKind::Real => {
                    let qz = (q[i] + step * ai.dotc(&wi).re).clamp(-1.0, 1.0);
                    q[i] = qz;
                    wi * C64::new(qz, 0.0)
                }
                BlockKind::RepeatedComplex => wi * unit_phase(wi.dotc(&ai)),
                BlockKind::Full => ai * C64::new(ratio_or_zero(wi.norm(), ai.norm()), 0.0),
            };
            z.rows_mut(o, k).copy_from(&zi);
        }
        w = &mh * z;
        let bw = w.norm();
        if bw < 1e-13 {
            return None;
        }
        w /= C64::new(bw, 0.0);
        for (i, (o, blk)) in s.iter().enumerate() {
            let k = blk.size;
            let (ai, wi) = (seg(&a, o, k), seg(&w, o, k));
            let bi: DVector<C64> = match blk.kind {
                BlockKind::Real => {
                    q[i] = (q[i] + step * ai.dotc(&wi).re).clamp(-1.0, 1.0);
                    ai * C64::new(q[i], 0.0)
                }
                BlockKind::RepeatedComplex => ai * unit_phase(ai.dotc(&wi)),
                BlockKind::Full => wi * C64::new(ratio_or_zero(ai.norm(), wi.norm()), 0.0),
            };
            b.rows_mut(o, k).copy_from(&bi);
        }
        if (beta - prev).abs() <= 1e-11 * beta {
            break;
        }
        prev = beta;
    }
    Some(Candidate { beta, q, a, b })
}

/// The structured `Delta_0` of a candidate: `q_i I` on real blocks, `phase(a_i^H b_i) I` on repeated complex,
/// `b_i a_i^H / (|b_i| |a_i|)` on full blocks. Returns `(real part, complex part)` as separate block-diagonal
/// matrices, so the complex part can be rotated.
fn structured_delta(s: &Structure, c: &Candidate) -> (DMatrix<C64>, DMatrix<C64>) {
    let n = s.n;
    let mut dr = DMatrix::zeros(n, n);
    let mut dc = DMatrix::zeros(n, n);
    for (i, (o, blk)) in s.iter().enumerate() {
        let k = blk.size;
        let (ai, bi) = (seg(&c.a, o, k), seg(&c.b, o, k));
        match blk.kind {
            BlockKind::Real => {
                for j in 0..k {
                    dr[(o + j, o + j)] = C64::new(c.q[i], 0.0);
                }
            }
            BlockKind::RepeatedComplex => {
                let ph = unit_phase(ai.dotc(&bi));
                for j in 0..k {
                    dc[(o + j, o + j)] = ph;
                }
            }
            BlockKind::Full => {
                let den = ai.norm() * bi.norm();
                if den > 0.0 {
                    let blk_m = (bi * ai.adjoint()) / C64::new(den, 0.0);
                    dc.view_mut((o, o), (k, k)).copy_from(&blk_m);
                }
            }
        }
    }
    (dr, dc)
}

fn eigenvalues(a: DMatrix<C64>) -> Vec<C64> {
    Schur::try_new(a, f64::EPSILON, 10_000)
        .and_then(|s| s.eigenvalues())
        .map(|v| v.iter().copied().collect())
        .unwrap_or_default()
}

/// sigma_max of a block-diagonal perturbation: the largest block norm.
fn delta_norm(s: &Structure, d: &DMatrix<C64>) -> f64 {
    s.iter()
        .map(|(o, b)| {
            d.view((o, o), (b.size, b.size))
                .clone_owned()
                .svd(false, false)
                .singular_values
                .max()
        })
        .fold(0.0, f64::max)
}

fn is_real(l: C64) -> bool {
    l.im.abs() <= 1e-9 * l.norm()
}

/// Certified bound from `Delta_0 = dr + dc` (`beta`: the power iteration's value): `(lower bound, Delta)` with
/// `det(I - M Delta) = 0`.
fn certify(
    m: &DMatrix<C64>,
    s: &Structure,
    dr: &DMatrix<C64>,
    dc: &DMatrix<C64>,
    beta: f64,
) -> (f64, DMatrix<C64>) {
    let n = s.n;
    let none = (0.0, DMatrix::zeros(n, n));
    let sig = delta_norm(s, &(dr + dc));
    if sig == 0.0 {
        return none;
    }
    let with_phase = |th: f64| dr + dc * C64::from_polar(1.0, th);
    let eig_at = |th: f64| eigenvalues(m * with_phase(th));
    let real_free = dr.iter().all(|v| *v == ZERO);
    let complex_free = dc.iter().all(|v| *v == ZERO);
    if real_free {
        // All complex: rotate the largest eigenvalue onto the positive real axis.
        let l = eig_at(0.0)
            .into_iter()
            .fold(ZERO, |acc, l| if l.norm() > acc.norm() { l } else { acc });
        if l.norm() == 0.0 {
            return none;
        }
        let d = dc * (l.conj() / (l.norm() * l.norm()));
        return (l.norm() / sig, d);
    }
    if complex_free {
        let l = eig_at(0.0)
            .into_iter()
            .filter(|&l| is_real(l))
            .fold(
                0.0f64,
                |acc, l| if l.re.abs() > acc.abs() { l.re } else { acc },
            );
        if l == 0.0 {
            return none;
        }
        return (l.abs() / sig, dr / C64::new(l, 0.0));
    }
    // Mixed: find theta with a real eigenvalue. At a converged fixed point of the power iteration theta = 0 and
    // the eigenvalue is `beta`: refine from there first, scan the circle only when that fails.
    let nearest = |th: f64, target: C64| -> Option<C64> {
        eig_at(th)
            .into_iter()
            .min_by(|x, y| (*x - target).norm().total_cmp(&(*y - target).norm()))
    };
    let accept = |th: f64, l: C64, best: &mut (f64, DMatrix<C64>)| {
        if is_real(l) && l.re.abs() / sig > best.0 {
            *best = (l.re.abs() / sig, with_phase(th) / C64::new(l.re, 0.0));
        }
    };
    let mut best = none;
    if let Some(l0) = nearest(0.0, C64::new(beta, 0.0)) {
        if is_real(l0) {
            accept(0.0, l0, &mut best);
            return best;
        }
        let step = 0.05;
        if let (Some(th), Some(l)) = secant_root(&nearest, 0.0, -step, step, l0) {
            accept(th, l, &mut best);
        }
        if best.0 > 0.0 {
            return best;
        }
    }
    const N_THETA: usize = 24;
    let thetas: Vec<f64> = (0..=N_THETA)
        .map(|j| 2.0 * PI * j as f64 / N_THETA as f64)
        .collect();
    let grid: Vec<Vec<C64>> = thetas.iter().map(|&t| eig_at(t)).collect();
    let mut crossings: Vec<(f64, usize, C64)> = Vec::new();
    for j in 0..N_THETA {
        for &l in &grid[j] {
            if l.norm() == 0.0 {
                continue;
            }
            let Some(&l2) = grid[j + 1]
                .iter()
                .min_by(|x, y| (*x - l).norm().total_cmp(&(*y - l).norm()))
            else {
                continue;
            };
            if l.im * l2.im <= 0.0 && l.re * l2.re > 0.0 {
                crossings.push((l.norm(), j, l));
            }
        }
    }
    crossings.sort_by(|x, y| y.0.total_cmp(&x.0));
    for &(mag, j, l0) in crossings.iter().take(3) {
        if mag / sig <= best.0 {
            break;
        }
        if let (Some(th), Some(l)) = bracket_root(&nearest, thetas[j], thetas[j + 1], l0) {
            accept(th, l, &mut best);
        }
    }
    best
}

/// Root of `Im lambda(theta)` along the eigenvalue branch through `l0` at `th0`, by the secant method from
/// `th0` and `th0 + step` (falling back to `th0 - step2`... the other side). Returns the theta and eigenvalue.
fn secant_root(
    nearest: &impl Fn(f64, C64) -> Option<C64>,
    th0: f64,
    step_neg: f64,
    step_pos: f64,
    l0: C64,
) -> (Option<f64>, Option<C64>) {
    let (mut t0, mut f0, mut cur) = (th0, l0.im, l0);
    let Some(l1) = nearest(th0 + step_pos, l0) else {
        return (None, None);
    };
    let (mut t1, mut f1) = (th0 + step_pos, l1.im);
    cur = if (l1 - l0).norm() < l0.norm() {
        l1
    } else {
        cur
    };
    // A bracket on either side: use it (safer than a free secant).
    if f0 * f1 <= 0.0 {
        return bracket_root(nearest, t0, t1, l0);
    }
    if let Some(lm) = nearest(th0 + step_neg, l0) {
        if lm.im * f0 <= 0.0 {
            return bracket_root(nearest, th0 + step_neg, th0, lm);
        }
    }
    for _ in 0..20 {
        if f1 == f0 {
            break;
        }
        let t2 = t1 - f1 * (t1 - t0) / (f1 - f0);
        if !t2.is_finite() || (t2 - th0).abs() > 1.0 {
            break;
        }
        let Some(l2) = nearest(t2, cur) else { break };
        cur = l2;
        if l2.im.abs() <= 1e-13 * l2.norm() {
            return (Some(t2), Some(l2));
        }
        (t0, f0, t1, f1) = (t1, f1, t2, l2.im);
    }
    if is_real(cur) {
        (Some(t1), Some(cur))
    } else {
        (None, None)
    }
}

/// Root of `Im lambda(theta)` in `[lo, hi]` (a sign change), by the Illinois variant of regula falsi along
/// the eigenvalue branch starting at `l_lo` (the eigenvalue at `lo`).
fn bracket_root(
    nearest: &impl Fn(f64, C64) -> Option<C64>,
    lo: f64,
    hi: f64,
    l_lo: C64,
) -> (Option<f64>, Option<C64>) {
    let Some(l_hi) = nearest(hi, l_lo) else {
        return (None, None);
    };
    let (mut a, mut fa, mut b, mut fb) = (lo, l_lo.im, hi, l_hi.im);
    let mut cur = l_lo;
    let mut side = 0;
    for _ in 0..40 {
        let t = if fb != fa {
            (a * fb - b * fa) / (fb - fa)
        } else {
            0.5 * (a + b)
        };
        let Some(l) = nearest(t, cur) else { break };
        cur = l;
        if l.im.abs() <= 1e-13 * l.norm() || (b - a).abs() < 1e-15 {
            return (Some(t), Some(l));
        }
        if l.im * fa > 0.0 {
            (a, fa) = (t, l.im);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb) = (t, l.im);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    if is_real(cur) {
        (Some(0.5 * (a + b)), Some(cur))
    } else {
        (None, None)
    }
}

/// Best certified lower bound over a few starts of the power iteration; `(bound, destabilising Delta)`.
pub(crate) fn lower_bound(m: &DMatrix<C64>, s: &Structure) -> (f64, DMatrix<C64>) {
    let n = s.n;
    let mut starts: Vec<DVector<C64>> = Vec::new();
    let svd = m.clone().svd(false, true);
    if let Some(vt) = svd.v_t.as_ref() {
        // The first right singular vector: the start of the complex power iteration.
        let imax = svd.singular_values.imax();
        starts.push(vt.row(imax).adjoint());
    }
    starts.push(DVector::from_element(
        n,
        C64::new(1.0 / (n as f64).sqrt(), 0.0),
    ));
    let mut rng = Rng::new(0x5eed);
    for _ in 0..4 {
        let v = DVector::from_fn(n, |_, _| C64::new(rng.normal(), rng.normal()));
        let nv = v.norm();
        starts.push(v / C64::new(nv, 0.0));
    }
    // Certify the three candidates with the largest power-iteration value (certification costs eigenvalue
    // problems; the iteration itself is cheap).
    let mut cands: Vec<Candidate> = starts
        .into_iter()
        .filter_map(|b0| power_iteration(m, s, b0))
        .collect();
    cands.sort_by(|x, y| y.beta.total_cmp(&x.beta));
    let mut best = (0.0, DMatrix::zeros(n, n));
    for c in cands.iter().take(3) {
        if c.beta <= best.0 {
            break;
        }
        let (dr, dc) = structured_delta(s, c);
        let r = certify(m, s, &dr, &dc, c.beta);
        if r.0 > best.0 {
            best = r;
        }
    }
    best
}
